//! The CTLS cost of a general problem whose perturbation map is sparse.
//!
//! With `B(X)` stated by its non-zero pattern and a diagonal weighting
//! `W`, `Σ = B W Bᵀ` has an entry `(i, i')` only where equations `i` and
//! `i'` share a noise component: banded for Toeplitz and Hankel data,
//! diagonal when each noise component enters one equation. `Σ` is then
//! assembled on its fixed pattern and factored by faer's sparse Cholesky
//! (the fill-reducing ordering chosen once), and every quantity of the
//! dense path (`objective.rs`, notation there) follows with `L + 1`
//! sparse solves: work and memory `O(nnz(chol Σ) · L + N L²)`, linear in
//! `N` for a fixed bandwidth.

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, LltRef, SymbolicCholesky, SymmetricOrdering, factorize_symbolic_cholesky,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
use faer::{Conj, Mat, MatMut, Par, Side};

use crate::error::{Breakdown, CtlsError, Result};
use crate::layout::ParameterLayout;
use crate::problem::CtlsProblem;
use crate::solver::objective::{Objective, general_jacobian, store_linearization};
use crate::solver::options::Curvature;
use crate::solver::system::{DenseSystem, NormalSystem};

/// `B` in compressed rows over the problem's pattern (repeated positions
/// merged), and the product terms that assemble `Σ` from it.
#[derive(Debug)]
struct Pattern {
    /// For each position of the problem's pattern, its merged slot.
    slot_of: Vec<usize>,
    /// Row `i`'s slots are `row_ptr[i]..row_ptr[i + 1]`.
    row_ptr: Vec<usize>,
    /// The noise component of each slot.
    col: Vec<usize>,
    /// `Σ[s] += b[a] w[k] b[c]` for each `(a, c, k, s)`.
    products: Vec<(u32, u32, u32, u32)>,
    /// The upper triangle of `Σ`, compressed by columns.
    sigma: SymbolicSparseColMat<usize>,
}

impl Pattern {
    fn new(n: usize, k: usize, positions: &[(usize, usize)]) -> Result<Self> {
        for &(i, c) in positions {
            if i >= n {
                return Err(CtlsError::IndexOutOfRange {
                    what: "perturbation pattern row",
                    index: i,
                    bound: n,
                });
            }
            if c >= k {
                return Err(CtlsError::IndexOutOfRange {
                    what: "perturbation pattern column",
                    index: c,
                    bound: k,
                });
            }
        }
        // Positions by row (a counting sort), then by column within each
        // (short) row; repeated positions share a slot.
        let by_row = bucket(n, positions.iter().map(|&(i, _)| i));
        let mut order = by_row.members;
        let mut slot_of = vec![0; positions.len()];
        let (mut row_ptr, mut col) = (vec![0usize; n + 1], Vec::with_capacity(positions.len()));
        for i in 0..n {
            let members = &mut order[by_row.start[i]..by_row.start[i + 1]];
            members.sort_unstable_by_key(|&p| positions[p].1);
            for &p in members.iter() {
                if col.len() == row_ptr[i] || col.last() != Some(&positions[p].1) {
                    col.push(positions[p].1);
                }
                slot_of[p] = col.len() - 1;
            }
            row_ptr[i + 1] = col.len();
        }
        if let Some(i) = (0..n).find(|&i| row_ptr[i] == row_ptr[i + 1]) {
            return Err(CtlsError::InvalidStructure {
                reason: format!(
                    "equation {i} carries no noise term (its row of B is empty): Σ = B W Bᵀ is singular"
                ),
            });
        }
        if col.len() > u32::MAX as usize / 2 || n > u32::MAX as usize / 2 {
            return Err(CtlsError::InvalidStructure {
                reason: "the perturbation pattern is too large for the sparse path".into(),
            });
        }
        // The slots of each noise component, in equation order.
        let by_col = bucket(k, col.iter().copied());
        let row_of: Vec<usize> = (0..n)
            .flat_map(|i| std::iter::repeat_n(i, row_ptr[i + 1] - row_ptr[i]))
            .collect();
        let members = |c: usize| &by_col.members[by_col.start[c]..by_col.start[c + 1]];
        // Σ's upper triangle by columns (`row ≤ column`), the diagonal
        // always there (faer's analysis reads the upper triangle): equations
        // `i ≤ j` sharing a component give entry `(i, j)`.
        let mut pairs = Vec::new();
        for c in 0..k {
            let m = members(c);
            for (x, &sj) in m.iter().enumerate() {
                for &si in &m[..x] {
                    pairs.push((row_of[sj], row_of[si]));
                }
            }
        }
        let upper = bucket(n, pairs.iter().map(|&(j, _)| j).chain(0..n));
        let mut col_ptr = vec![0usize; n + 1];
        let mut row_idx = Vec::with_capacity(upper.members.len());
        let mut rows = Vec::new();
        for j in 0..n {
            rows.clear();
            rows.extend(
                upper.members[upper.start[j]..upper.start[j + 1]]
                    .iter()
                    .map(|&q| if q < pairs.len() { pairs[q].1 } else { j }),
            );
            rows.sort_unstable();
            rows.dedup();
            row_idx.extend_from_slice(&rows);
            col_ptr[j + 1] = row_idx.len();
        }
        let index = |r: usize, c: usize| {
            let rows = &row_idx[col_ptr[c]..col_ptr[c + 1]];
            col_ptr[c] + rows.partition_point(|&x| x < r)
        };
        let mut products = Vec::with_capacity(pairs.len() + col.len());
        for c in 0..k {
            let m = members(c);
            for (x, &sj) in m.iter().enumerate() {
                for &si in &m[..=x] {
                    let s = index(row_of[si], row_of[sj]);
                    products.push((si as u32, sj as u32, c as u32, s as u32));
                }
            }
        }
        let sigma = SymbolicSparseColMat::new_checked(n, n, col_ptr, None, row_idx);
        Ok(Self {
            slot_of,
            row_ptr,
            col,
            products,
            sigma,
        })
    }
}

/// Items grouped by a key below `n` (a counting sort, stable): the
/// indices of the items with key `c` are `members[start[c]..start[c + 1]]`.
struct Buckets {
    start: Vec<usize>,
    members: Vec<usize>,
}

fn bucket(n: usize, keys: impl Iterator<Item = usize> + Clone) -> Buckets {
    let mut start = vec![0usize; n + 1];
    for c in keys.clone() {
        start[c + 1] += 1;
    }
    for c in 0..n {
        start[c + 1] += start[c];
    }
    let mut next = start.clone();
    let mut members = vec![0; start[n]];
    for (item, c) in keys.enumerate() {
        members[next[c]] = item;
        next[c] += 1;
    }
    Buckets { start, members }
}

/// The CTLS cost of a [`CtlsProblem`] with a sparse perturbation map and
/// a diagonal weighting.
pub(crate) struct SparseObjective<'p, P: ?Sized> {
    problem: &'p P,
    layout: ParameterLayout,
    /// `W` (diagonal).
    w: Vec<f64>,
    /// `Q` (diagonal), only for the sandwich covariance of a non-ML
    /// weighting.
    q: Option<Vec<f64>>,
    n: usize,
    k: usize,
    pattern: Pattern,
    symbolic: SymbolicCholesky<usize>,
    /// The Cholesky factor's values, valid after a successful `sigma`.
    factor: Vec<f64>,
    mem: MemBuffer,
    /// `B`'s values in the problem's pattern order, and merged.
    raw: Vec<f64>,
    b: Vec<f64>,
    sigma: Vec<f64>,
    r: Vec<f64>,
    /// The point of the last successful factorisation, if the buffers
    /// still hold it: the final cost, perturbation and information at an
    /// already factored point reuse it.
    at: Option<Vec<f64>>,
}

impl<P: ?Sized> std::fmt::Debug for SparseObjective<'_, P> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SparseObjective")
            .field("equations", &self.n)
            .field("noise", &self.k)
            .field("factor_nnz", &self.factor.len())
            .finish()
    }
}

/// The symbolic factorisation of `Σ` under the ordering with the smaller
/// factor: the natural one (already optimal for banded `Σ`) or AMD.
fn analyse(sigma: &SymbolicSparseColMat<usize>) -> Result<SymbolicCholesky<usize>> {
    let out_of_memory = |_| CtlsError::InvalidStructure {
        reason: "out of memory analysing the sparse perturbation covariance".into(),
    };
    let analysis = |ordering| {
        factorize_symbolic_cholesky(
            sigma.as_ref(),
            Side::Upper,
            ordering,
            CholeskySymbolicParams::default(),
        )
        .map_err(out_of_memory)
    };
    let natural = analysis(SymmetricOrdering::Identity)?;
    // Without fill (a banded Σ) no ordering does better.
    if natural.len_val() == sigma.row_idx().len() {
        return Ok(natural);
    }
    let amd = analysis(SymmetricOrdering::Amd)?;
    Ok(if amd.len_val() < natural.len_val() {
        amd
    } else {
        natural
    })
}

impl<'p, P: CtlsProblem + ?Sized> SparseObjective<'p, P> {
    /// `positions`: the problem's pattern of `B`.
    pub(crate) fn new(
        problem: &'p P,
        positions: &[(usize, usize)],
        w: Vec<f64>,
        q: Option<Vec<f64>>,
    ) -> Result<Self> {
        let d = problem.dimensions();
        let pattern = Pattern::new(d.equations, d.noise, positions)?;
        let symbolic = analyse(&pattern.sigma)?;
        let l = d.parameters;
        let req = StackReq::any_of(&[
            symbolic.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default()),
            symbolic.solve_in_place_scratch::<f64>(l.max(1), Par::Seq),
        ]);
        let mem = MemBuffer::try_new(req).map_err(|_| CtlsError::InvalidStructure {
            reason: "out of memory for the sparse factorisation".into(),
        })?;
        Ok(Self {
            problem,
            layout: ParameterLayout::dense(l),
            w,
            q,
            n: d.equations,
            k: d.noise,
            factor: vec![0.0; symbolic.len_val()],
            symbolic,
            mem,
            raw: vec![0.0; positions.len()],
            b: vec![0.0; pattern.col.len()],
            sigma: vec![0.0; pattern.sigma.row_idx().len()],
            r: vec![0.0; d.equations],
            at: None,
            pattern,
        })
    }

    /// Evaluates `r` and `B` at `x` and factors `Σ`.
    fn sigma(&mut self, x: &[f64]) -> Result<(), Breakdown> {
        if self.at.as_deref() == Some(x) {
            return Ok(());
        }
        self.at = None;
        self.r.fill(0.0);
        self.problem.residual(x, &mut self.r);
        self.raw.fill(0.0);
        self.problem.perturbation_values(x, &mut self.raw);
        self.b.fill(0.0);
        for (v, &s) in self.raw.iter().zip(&self.pattern.slot_of) {
            self.b[s] += v;
        }
        if !(self.r.iter().all(|v| v.is_finite()) && self.b.iter().all(|v| v.is_finite())) {
            return Err(Breakdown::NonFiniteEvaluation);
        }
        self.sigma.fill(0.0);
        for &(a, c, k, s) in &self.pattern.products {
            self.sigma[s as usize] += self.b[a as usize] * self.w[k as usize] * self.b[c as usize];
        }
        let a = SparseColMatRef::new(self.pattern.sigma.as_ref(), &self.sigma);
        self.symbolic
            .factorize_numeric_llt(
                &mut self.factor,
                a,
                Side::Upper,
                LltRegularization::default(),
                Par::Seq,
                MemStack::new(&mut self.mem),
                Default::default(),
            )
            .map_err(|_| Breakdown::SingularPerturbationCovariance { equation: None })?;
        self.at = Some(x.to_vec());
        Ok(())
    }

    /// `rhs ← Σ⁻¹ rhs` with the factor of the last `sigma`.
    fn solve(&mut self, rhs: MatMut<'_, f64>) {
        LltRef::new(&self.symbolic, &self.factor).solve_in_place_with_conj(
            Conj::No,
            rhs,
            Par::Seq,
            MemStack::new(&mut self.mem),
        );
    }

    /// `λ = Σ⁻¹ r` and the cost `rᵀλ`.
    fn lambda(&mut self) -> (Mat<f64>, f64) {
        let mut lam = Mat::from_fn(self.n, 1, |i, _| self.r[i]);
        self.solve(lam.as_mut());
        let f = (0..self.n).map(|i| self.r[i] * lam[(i, 0)]).sum();
        (lam, f)
    }

    /// `v = Bᵀ u` (length `K`).
    fn bt_times(&self, u: &[f64]) -> Vec<f64> {
        let mut v = vec![0.0; self.k];
        for i in 0..self.n {
            for s in self.pattern.row_ptr[i]..self.pattern.row_ptr[i + 1] {
                v[self.pattern.col[s]] += self.b[s] * u[i];
            }
        }
        v
    }

    /// `E* = −W Bᵀ λ`.
    fn perturbation_of(&self, lam: &[f64]) -> Vec<f64> {
        let mut e = self.bt_times(lam);
        for (e, w) in e.iter_mut().zip(&self.w) {
            *e *= -w;
        }
        e
    }

    /// `f`, `∇f`, the curvature and `diag(GN)` at `x`, and with `info`
    /// the information matrix `JᵀΣ⁻¹J` from the same factorisation.
    fn linearize_at(
        &mut self,
        x: &[f64],
        curvature: Curvature,
        g: &mut [f64],
        sys: &mut DenseSystem,
        gn_diag: &mut [f64],
        info: Option<&mut DenseSystem>,
    ) -> Result<f64, Breakdown> {
        let l = self.layout.len();
        self.sigma(x)?;
        let (lam, f) = self.lambda();
        let jac = general_jacobian(self.problem, x, self.n, l)?;
        let lam_v: Vec<f64> = (0..self.n).map(|i| lam[(i, 0)]).collect();
        let e = self.perturbation_of(&lam_v);
        let mut p = Mat::zeros(self.n, l);
        let mut d = Mat::zeros(self.k, l);
        self.problem
            .perturbation_map_derivatives(x, &e, &lam_v, p.as_mut(), d.as_mut());
        let a = &jac + &p;
        let grad = 2.0 * (a.transpose() * &lam);
        let mut sinv_a = a.clone();
        self.solve(sinv_a.as_mut());
        let gn = 2.0 * (a.transpose() * &sinv_a);
        let hess = match curvature {
            Curvature::GaussNewton => gn.clone(),
            Curvature::Newton => {
                let wd = Mat::from_fn(self.k, l, |c, j| self.w[c] * d[(c, j)]);
                // V = A − B (W D), a column at a time over B's pattern.
                let mut v = a.clone();
                for j in 0..l {
                    let (vj, wdj) = (v.col_mut(j).try_as_col_major_mut(), wd.col(j).try_as_col_major());
                    let (Some(vj), Some(wdj)) = (vj, wdj) else {
                        return Err(Breakdown::NonFiniteEvaluation);
                    };
                    let (vj, wdj) = (vj.as_slice_mut(), wdj.as_slice());
                    for (i, vi) in vj.iter_mut().enumerate() {
                        let slots = self.pattern.row_ptr[i]..self.pattern.row_ptr[i + 1];
                        let bw: f64 = self.b[slots.clone()]
                            .iter()
                            .zip(&self.pattern.col[slots])
                            .map(|(b, &c)| b * wdj[c])
                            .sum();
                        *vi -= bw;
                    }
                }
                let mut sinv_v = v.clone();
                self.solve(sinv_v.as_mut());
                let mut lh = Mat::zeros(l, l);
                self.problem.lagrangian_hessian(x, &lam_v, &e, lh.as_mut());
                2.0 * (v.transpose() * &sinv_v - d.transpose() * &wd + &lh)
            }
        };
        store_linearization(f, &grad, &gn, &hess, g, gn_diag, sys)?;
        if let Some(info) = info {
            let mut sinv_j = jac.clone();
            self.solve(sinv_j.as_mut());
            info.clear();
            info.add_dense(&(jac.transpose() * &sinv_j));
        }
        Ok(f)
    }
}

impl<P: CtlsProblem + ?Sized> Objective for SparseObjective<'_, P> {
    type System = DenseSystem;

    fn layout(&self) -> &ParameterLayout {
        &self.layout
    }

    fn cost(&mut self, x: &[f64]) -> Result<f64, Breakdown> {
        self.sigma(x)?;
        let (_, f) = self.lambda();
        if f.is_finite() {
            Ok(f)
        } else {
            Err(Breakdown::NonFiniteEvaluation)
        }
    }

    fn linearize(
        &mut self,
        x: &[f64],
        curvature: Curvature,
        g: &mut [f64],
        sys: &mut DenseSystem,
        gn_diag: &mut [f64],
    ) -> Result<f64, Breakdown> {
        self.linearize_at(x, curvature, g, sys, gn_diag, None)
    }

    fn linearize_with_information(
        &mut self,
        x: &[f64],
        curvature: Curvature,
        g: &mut [f64],
        sys: &mut DenseSystem,
        gn_diag: &mut [f64],
        info: &mut DenseSystem,
    ) -> Result<f64, Breakdown> {
        self.linearize_at(x, curvature, g, sys, gn_diag, Some(info))
    }
    fn information(
        &mut self,
        x: &[f64],
        info: &mut DenseSystem,
        middle: Option<&mut DenseSystem>,
    ) -> Result<(), Breakdown> {
        self.sigma(x)?;
        let jac = general_jacobian(self.problem, x, self.n, self.layout.len())?;
        let mut sinv_j = jac.clone();
        self.solve(sinv_j.as_mut());
        info.clear();
        info.add_dense(&(jac.transpose() * &sinv_j));
        if let (Some(m), Some(q)) = (middle, self.q.as_ref()) {
            // (Bᵀ Σ_W⁻¹ J)ᵀ Q (Bᵀ Σ_W⁻¹ J), one column of J at a time.
            let l = self.layout.len();
            let cols: Vec<Vec<f64>> = (0..l)
                .map(|j| {
                    let u: Vec<f64> = (0..self.n).map(|i| sinv_j[(i, j)]).collect();
                    self.bt_times(&u)
                })
                .collect();
            let mid = Mat::from_fn(l, l, |a, b| {
                (0..self.k).map(|c| cols[a][c] * q[c] * cols[b][c]).sum::<f64>()
            });
            m.clear();
            m.add_dense(&mid);
        }
        Ok(())
    }

    fn perturbation(&mut self, x: &[f64]) -> Result<Vec<f64>, Breakdown> {
        self.sigma(x)?;
        let (lam, _) = self.lambda();
        let lam: Vec<f64> = (0..self.n).map(|i| lam[(i, 0)]).collect();
        Ok(self.perturbation_of(&lam))
    }
}
