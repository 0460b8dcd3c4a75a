//! Symmetric normal-equation systems: assembly, damped factorisation, solve.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::{Mat, MatMut, Par};

use crate::covariance::{Covariance, CovarianceError};
use crate::layout::ParameterLayout;
use crate::solver::workspace::Workspace;

/// The linear algebra behind one Newton iteration: a symmetric `L × L`
/// matrix `A` (a Hessian, a Gauss–Newton matrix or an information matrix)
/// assembled from local contributions, factored as `S A S + μ I` with a
/// diagonal scaling `S`, and solved.
pub(crate) trait NormalSystem: Sized {
    /// A zero system for the given layout (storage from `ws` where it has
    /// some; not necessarily zero: every pass clears or writes what it
    /// reads).
    fn for_layout(layout: &ParameterLayout, ws: &mut Workspace) -> Self;

    /// A system of the same structure (sharing what it can).
    fn like(&self, ws: &mut Workspace) -> Self;

    /// Gives the system's storage back to `ws` for a later system.
    fn recycle(self, ws: &mut Workspace) {
        let _ = ws;
    }

    /// The order `L`.
    fn dim(&self) -> usize;

    /// Sets `A = 0`.
    fn clear(&mut self);

    /// `A[vars, vars] += h` for a symmetric `n × n` column-major `h`,
    /// `n = vars.len()`, of which only the lower triangle (`j ≥ k`) is
    /// read; the indices of `vars` must touch one local block at most.
    fn add_local(&mut self, vars: &[usize], h: &[f64]);

    /// [`add_local`](Self::add_local) for a row of exactly `N` unknowns,
    /// `h[k][j]` holding entry `(j, k)`, `j ≥ k` (the same column-major
    /// layout, flattened): fixed-size, so that a system can unroll its
    /// assembly for the row's size.
    #[inline(always)]
    fn add_local_array<const N: usize>(&mut self, vars: &[usize; N], h: &[[f64; N]; N]) {
        self.add_local(vars, h.as_flattened());
    }

    /// A local block's whole share, accumulated over its rows by the
    /// caller: `D_b += d` (`n_b × n_b` column-major, lower triangle read)
    /// and `C_b += c` (`n_b × s` row-major: the couplings of the block's
    /// unknown `j` to the shared unknowns are `c[j·s..(j + 1)·s]`).
    fn add_block(&mut self, place: BlockPlace, d: &[f64], c: &[f64]);

    /// `S += h` for the shared unknowns (`s × s` column-major, lower
    /// triangle read).
    fn add_shared(&mut self, h: &[f64]);

    /// The storage of block `b`'s `D_b` and `C_b` (the layouts of
    /// [`add_block`](Self::add_block)) and of `S`, for a system that keeps
    /// them contiguous: a block pass then sums its rows in place, and a
    /// pass that writes every block and `S` once needs no
    /// [`clear`](Self::clear). `None`: accumulate elsewhere and add.
    fn block_parts(&mut self, _b: usize) -> Option<BlockParts<'_>> {
        None
    }

    /// Adds a dense symmetric `L × L` matrix (general dense problems only).
    fn add_dense(&mut self, h: &Mat<f64>);

    /// Factors `S A S + μ I` with `S = diag(scale)`; `false` if it is not
    /// positive definite.
    fn factor(&mut self, scale: &[f64], mu: f64) -> bool;

    /// `rhs ← S (S A S + μ I)⁻¹ S rhs` with the last successful factor.
    fn solve_in_place(&mut self, scale: &[f64], rhs: &mut [f64]);

    /// `y = A x`.
    fn product(&self, x: &[f64], y: &mut [f64]);

    /// The covariance `A⁻¹` (or the sandwich `A⁻¹ M A⁻¹`) with its
    /// conditioning; `A` is an information matrix.
    fn into_covariance(self, middle: Option<Self>) -> Result<Covariance, CovarianceError>;
}

/// One block's `D_b`, `C_b` and the shared `S`, in a system's storage.
pub(crate) struct BlockParts<'a> {
    pub d: &'a mut [f64],
    pub c: &'a mut [f64],
    pub sh: &'a mut [f64],
}

/// Where a local block sits: its index, its first unknown and its size.
#[derive(Debug, Clone, Copy)]
pub(crate) struct BlockPlace {
    pub block: usize,
    pub start: usize,
    pub size: usize,
}

/// A dense system, `O(L²)` memory and `O(L³)` per factorisation.
pub(crate) struct DenseSystem {
    n: usize,
    /// `A`, column-major; only the lower triangle is kept.
    a: Vec<f64>,
    factor: Mat<f64>,
    mem: MemBuffer,
}

impl std::fmt::Debug for DenseSystem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DenseSystem").field("dim", &self.n).finish()
    }
}

impl DenseSystem {
    pub(crate) fn new(n: usize) -> Self {
        let req = llt::factor::cholesky_in_place_scratch::<f64>(n, Par::Seq, Default::default());
        Self {
            n,
            a: vec![0.0; n * n],
            factor: Mat::zeros(n, n),
            mem: MemBuffer::new(req),
        }
    }

    /// `A_ij` from the lower triangle.
    #[inline]
    pub(crate) fn at(&self, i: usize, j: usize) -> f64 {
        self.a[i.max(j) + i.min(j) * self.n]
    }

    /// `A`, both triangles.
    pub(crate) fn matrix(&self) -> Mat<f64> {
        Mat::from_fn(self.n, self.n, |i, j| self.at(i, j))
    }
}

impl NormalSystem for DenseSystem {
    fn for_layout(layout: &ParameterLayout, _ws: &mut Workspace) -> Self {
        Self::new(layout.len())
    }

    fn like(&self, _ws: &mut Workspace) -> Self {
        Self::new(self.n)
    }

    fn dim(&self) -> usize {
        self.n
    }

    fn clear(&mut self) {
        self.a.fill(0.0);
    }

    #[inline]
    fn add_local(&mut self, vars: &[usize], h: &[f64]) {
        let (n, l) = (vars.len(), self.n);
        for (k, &vk) in vars.iter().enumerate() {
            for j in k..n {
                let vj = vars[j];
                self.a[vj.max(vk) + vj.min(vk) * l] += h[j + k * n];
            }
        }
    }

    fn add_block(&mut self, place: BlockPlace, d: &[f64], c: &[f64]) {
        let (l, nb, o) = (self.n, place.size, place.start);
        let s = c.len().checked_div(nb).unwrap_or(0);
        let ss = l - s;
        for k in 0..nb {
            for j in k..nb {
                self.a[(o + j) + (o + k) * l] += d[j + k * nb];
            }
            for (q, v) in c[k * s..(k + 1) * s].iter().enumerate() {
                self.a[(ss + q) + (o + k) * l] += v;
            }
        }
    }

    fn add_shared(&mut self, h: &[f64]) {
        let l = self.n;
        let s = h.len().isqrt();
        let ss = l - s;
        for k in 0..s {
            for j in k..s {
                self.a[(ss + j) + (ss + k) * l] += h[j + k * s];
            }
        }
    }

    fn add_dense(&mut self, h: &Mat<f64>) {
        let n = self.n;
        for j in 0..n {
            for i in j..n {
                self.a[i + j * n] += h[(i, j)];
            }
        }
    }

    fn factor(&mut self, scale: &[f64], mu: f64) -> bool {
        let n = self.dim();
        for j in 0..n {
            for i in j..n {
                self.factor[(i, j)] = scale[i] * self.a[i + j * n] * scale[j];
            }
            self.factor[(j, j)] += mu;
        }
        let stack = MemStack::new(&mut self.mem);
        llt::factor::cholesky_in_place(
            self.factor.as_mut(),
            Default::default(),
            Par::Seq,
            stack,
            Default::default(),
        )
        .is_ok()
    }

    fn solve_in_place(&mut self, scale: &[f64], rhs: &mut [f64]) {
        let n = self.dim();
        for (r, s) in rhs.iter_mut().zip(scale) {
            *r *= s;
        }
        let stack = MemStack::new(&mut self.mem);
        llt::solve::solve_in_place(
            self.factor.as_ref(),
            MatMut::from_column_major_slice_mut(rhs, n, 1),
            Par::Seq,
            stack,
        );
        for (r, s) in rhs.iter_mut().zip(scale) {
            *r *= s;
        }
    }

    fn product(&self, x: &[f64], y: &mut [f64]) {
        let n = self.dim();
        y[..n].fill(0.0);
        for j in 0..n {
            y[j] += self.a[j + j * n] * x[j];
            for i in j + 1..n {
                let v = self.a[i + j * n];
                y[i] += v * x[j];
                y[j] += v * x[i];
            }
        }
    }

    fn into_covariance(self, middle: Option<Self>) -> Result<Covariance, CovarianceError> {
        Covariance::from_dense_information(&self.matrix(), middle.map(|m| m.matrix()).as_ref())
    }
}
