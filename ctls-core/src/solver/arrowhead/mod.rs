//! Block-arrowhead normal equations, solved by eliminating the local blocks
//! (a Schur complement on the shared unknowns), as bundle adjusters do.
//!
//! ```text
//!     ┌ D₁          C₁ ┐
//! A = │    D₂       C₂ │      S̃ = S − Σ_b C_bᵀ D_b⁻¹ C_b
//!     │       ⋱     ⋮  │
//!     └ C₁ᵀ C₂ᵀ …   S  ┘
//! ```
//!
//! Memory and work are linear in the number of blocks: `O(Σ n_b² + n_b s)`
//! storage, `O(Σ n_b³ + n_b s² ) + O(s³)` per factorisation, for blocks of
//! size `n_b` and `s` shared unknowns. The per-block work is small dense
//! kernels unrolled for the block's size; the `Σ n_b s²` part is one
//! product over the blocks' `Y_b = L_b⁻¹ C̃_b` stacked (`S̃ = S − YᵀY`),
//! which is where the time goes when `s` is large.

mod covariance;
mod factor;
mod kernels;

use std::sync::Arc;

use faer::Mat;

use crate::covariance::{Covariance, CovarianceError};
use crate::layout::ParameterLayout;
use crate::solver::system::{BlockParts, BlockPlace, NormalSystem};
use crate::solver::workspace::Workspace;
use crate::solver::workspace::{SHARED, Storage, Structure};
use kernels::block_mul;

/// A block-arrowhead symmetric system over a [`ParameterLayout`].
#[derive(Debug, Clone)]
pub(crate) struct ArrowheadSystem {
    pub(super) st: Arc<Structure>,
    /// The matrix: every `D_b`, then every `C_b`, then `S` (lower
    /// triangle), in one vector so that assembly scatters into one slice.
    pub(super) a: Vec<f64>,
    /// The factor: `L_b` per block, `Y_b = L_b⁻¹ C̃_b` (row-major, back
    /// to back: together the `K × s` matrix `Y`, `K = Σ n_b`), and the
    /// Cholesky factor of the Schur complement.
    pub(super) fd: Vec<f64>,
    pub(super) fy: Vec<f64>,
    pub(super) fs: Vec<f64>,
}

impl ArrowheadSystem {
    fn with_structure(st: Arc<Structure>, ws: &mut Workspace) -> Self {
        let Storage { a, fd, fy, fs } = ws.storage_for(&st);
        Self { st, a, fd, fy, fs }
    }

    pub(crate) fn new(layout: &ParameterLayout, ws: &mut Workspace) -> Self {
        Self::with_structure(ws.structure_for(layout), ws)
    }

    fn blocks(&self) -> usize {
        self.st.size.len()
    }

    fn d(&self) -> &[f64] {
        &self.a[..self.st.c0]
    }

    fn c(&self) -> &[f64] {
        &self.a[self.st.c0..self.st.s0]
    }

    fn ss(&self) -> &[f64] {
        &self.a[self.st.s0..]
    }

    /// `y ← A x` (original `A`).
    fn mul(&self, x: &[f64], y: &mut [f64]) {
        let s = self.st.s;
        let (x_l, xs) = x.split_at(self.st.shared_start);
        let (y_l, y_s) = y.split_at_mut(self.st.shared_start);
        let (xs, y_s) = (&xs[..s], &mut y_s[..s]);
        y_s.fill(0.0);
        for b in 0..self.blocks() {
            let (o, n) = (self.st.start[b], self.st.size[b]);
            let d = &self.d()[self.st.d_off[b]..self.st.d_off[b] + n * n];
            let c = &self.c()[self.st.c_off[b]..self.st.c_off[b] + n * s];
            let (xb, yb) = (&x_l[o..o + n], &mut y_l[o..o + n]);
            with_size!(n, |m| block_mul(d, c, xb, xs, yb, y_s, m));
        }
        let ss = &self.a[self.st.s0..];
        for k in 0..s {
            y_s[k] += ss[k + k * s] * xs[k];
            for i in k + 1..s {
                let v = ss[i + k * s];
                y_s[i] += v * xs[k];
                y_s[k] += v * xs[i];
            }
        }
    }
}

impl ArrowheadSystem {
    /// Where parameter `v` goes: `(shared, index in its block or among the
    /// shared)`, and its block.
    #[inline(always)]
    fn slot_of(&self, v: usize) -> (bool, usize, u32) {
        let o = self.st.owner[v];
        (o == SHARED, self.st.local[v] as usize, o)
    }

    #[inline(always)]
    fn add_pair(
        &mut self,
        dbase: usize,
        cbase: usize,
        nb: usize,
        (js, lj): (bool, usize),
        (ks, lk): (bool, usize),
        v: f64,
    ) {
        let s = self.st.s;
        let (lo, hi) = (lj.min(lk), lj.max(lk));
        match (js, ks) {
            (false, false) => self.a[dbase + hi + lo * nb] += v,
            (false, true) => self.a[self.st.c0 + cbase + lj * s + lk] += v,
            (true, false) => self.a[self.st.c0 + cbase + lk * s + lj] += v,
            (true, true) => self.a[self.st.s0 + hi + lo * s] += v,
        }
    }

    fn bases(&self, block: u32) -> (usize, usize, usize) {
        if block == SHARED {
            (0, 0, 0)
        } else {
            let b = block as usize;
            (self.st.d_off[b], self.st.c_off[b], self.st.size[b])
        }
    }

    /// `add_local` for rows of `N` parameters (unrolled), `h[k][j]` holding
    /// entry `(j, k)`.
    #[inline(always)]
    fn add_local_n<const N: usize>(&mut self, vars: &[usize; N], h: &[[f64; N]; N]) {
        let mut slot = [(false, 0usize); N];
        let mut block = SHARED;
        for k in 0..N {
            let (sh, l, o) = self.slot_of(vars[k]);
            slot[k] = (sh, l);
            if !sh {
                block = o;
            }
        }
        let (dbase, cbase, nb) = self.bases(block);
        // Rows listing their local unknowns first, each group in increasing
        // order (as problems usually do), map entry (j, k) to storage
        // without comparing: unrolled for each count of local unknowns.
        let mut nl = 0;
        let mut canonical = true;
        for k in 0..N {
            if !slot[k].0 {
                canonical &= nl == k && (k == 0 || slot[k].1 > slot[k - 1].1);
                nl += 1;
            } else if k > nl {
                canonical &= slot[k].1 > slot[k - 1].1;
            }
        }
        let code = slot.map(|(_, l)| l);
        let bases = (dbase, cbase, nb);
        match (canonical, nl) {
            (true, 0) => self.add_canonical::<N, 0>(&code, bases, h),
            (true, 1) => self.add_canonical::<N, 1>(&code, bases, h),
            (true, 2) => self.add_canonical::<N, 2>(&code, bases, h),
            (true, 3) => self.add_canonical::<N, 3>(&code, bases, h),
            (true, 4) => self.add_canonical::<N, 4>(&code, bases, h),
            (true, 5) => self.add_canonical::<N, 5>(&code, bases, h),
            (true, 6) => self.add_canonical::<N, 6>(&code, bases, h),
            _ => {
                for k in 0..N {
                    for j in k..N {
                        self.add_pair(dbase, cbase, nb, slot[j], slot[k], h[k][j]);
                    }
                }
            }
        }
    }

    /// `add_local_n` for a row whose first `NL` unknowns are local, in
    /// increasing order, and the rest shared, in increasing order: `code`
    /// holds their indices in the block or among the shared unknowns.
    #[inline(always)]
    fn add_canonical<const N: usize, const NL: usize>(
        &mut self,
        code: &[usize; N],
        (dbase, cbase, nb): (usize, usize, usize),
        h: &[[f64; N]; N],
    ) {
        let (c0, s0, s) = (self.st.c0, self.st.s0, self.st.s);
        let nl = NL.min(N);
        let a = &mut self.a;
        for k in 0..nl {
            for j in k..nl {
                a[dbase + code[j] + code[k] * nb] += h[k][j];
            }
            for j in nl..N {
                a[c0 + cbase + code[k] * s + code[j]] += h[k][j];
            }
        }
        for k in nl..N {
            for j in k..N {
                a[s0 + code[j] + code[k] * s] += h[k][j];
            }
        }
    }

    fn add_local_any(&mut self, vars: &[usize], h: &[f64]) {
        let n = vars.len();
        let mut slot = Vec::with_capacity(n);
        let mut block = SHARED;
        for &v in vars {
            let (sh, l, o) = self.slot_of(v);
            slot.push((sh, l));
            if !sh {
                block = o;
            }
        }
        let (dbase, cbase, nb) = self.bases(block);
        for k in 0..n {
            for j in k..n {
                self.add_pair(dbase, cbase, nb, slot[j], slot[k], h[j + k * n]);
            }
        }
    }
}

impl NormalSystem for ArrowheadSystem {
    fn for_layout(layout: &ParameterLayout, ws: &mut Workspace) -> Self {
        Self::new(layout, ws)
    }

    fn recycle(mut self, ws: &mut Workspace) {
        ws.recycle(Storage {
            a: std::mem::take(&mut self.a),
            fd: std::mem::take(&mut self.fd),
            fy: std::mem::take(&mut self.fy),
            fs: std::mem::take(&mut self.fs),
        });
    }

    fn like(&self, ws: &mut Workspace) -> Self {
        Self::with_structure(Arc::clone(&self.st), ws)
    }

    fn dim(&self) -> usize {
        self.st.owner.len()
    }

    fn clear(&mut self) {
        self.a.fill(0.0);
    }

    fn add_local(&mut self, vars: &[usize], h: &[f64]) {
        self.add_local_any(vars, h)
    }

    #[inline(always)]
    fn add_local_array<const N: usize>(&mut self, vars: &[usize; N], h: &[[f64; N]; N]) {
        self.add_local_n::<N>(vars, h);
    }

    #[inline]
    fn add_block(&mut self, place: BlockPlace, d: &[f64], c: &[f64]) {
        let (b, n) = (place.block, place.size);
        let (dof, cof, s) = (self.st.d_off[b], self.st.c_off[b], self.st.s);
        for (a, v) in self.a[dof..dof + n * n].iter_mut().zip(&d[..n * n]) {
            *a += v;
        }
        let c0 = self.st.c0 + cof;
        for (a, v) in self.a[c0..c0 + n * s].iter_mut().zip(&c[..n * s]) {
            *a += v;
        }
    }

    #[inline(always)]
    fn block_parts(&mut self, b: usize) -> Option<BlockParts<'_>> {
        let st = &*self.st;
        let (n, s) = (st.size[b], st.s);
        let (dof, cof) = (st.d_off[b], st.c_off[b]);
        let (dc, sh) = self.a.split_at_mut(st.s0);
        let (d, c) = dc.split_at_mut(st.c0);
        Some(BlockParts {
            d: &mut d[dof..dof + n * n],
            c: &mut c[cof..cof + n * s],
            sh,
        })
    }

    fn add_shared(&mut self, h: &[f64]) {
        let s0 = self.st.s0;
        for (a, v) in self.a[s0..].iter_mut().zip(h) {
            *a += v;
        }
    }

    fn add_dense(&mut self, h: &Mat<f64>) {
        let n = self.dim();
        let vars: Vec<usize> = (0..n).collect();
        let flat: Vec<f64> = (0..n * n).map(|jk| h[(jk % n, jk / n)]).collect();
        self.add_local(&vars, &flat);
    }

    fn factor(&mut self, scale: &[f64], mu: f64) -> bool {
        self.factor_scaled(scale, mu)
    }

    fn solve_in_place(&mut self, scale: &[f64], rhs: &mut [f64]) {
        for (r, s) in rhs.iter_mut().zip(scale) {
            *r *= s;
        }
        self.solve_scaled(rhs);
        for (r, s) in rhs.iter_mut().zip(scale) {
            *r *= s;
        }
    }

    fn product(&self, x: &[f64], y: &mut [f64]) {
        self.mul(x, y);
    }

    fn into_covariance(self, middle: Option<Self>) -> Result<Covariance, CovarianceError> {
        self.covariance(middle)
    }
}
