//! The CTLS cost of a problem, with its gradient and Hessian.
//!
//! Notation (docs/ctls-derivation.md): `Σ = B W Bᵀ`, `λ = Σ⁻¹ r`,
//! `E* = −W Bᵀ λ`, `P = ∂(B e)/∂X|_{e=E*}`, `D = ∂(Bᵀλ)/∂X`, `A = J + P`,
//! `V = A − B W D`. Then
//!
//! ```text
//! ∇f  = 2 Aᵀ λ
//! ∇²f = 2 Vᵀ Σ⁻¹ V − 2 Dᵀ W D + 2 ∇²_X[λᵀ(r + B E*)]
//! GN  = 2 Aᵀ Σ⁻¹ A
//! ```

use faer::linalg::solvers::{Llt, Solve};
use faer::{Mat, Side};

use crate::block::{Assembly, BlockRows, BlockTerms, InfoAcc};
use crate::error::Breakdown;
use crate::noise::WeightOp;
use crate::problem::CtlsProblem;
use crate::separable::{JetParts, Order, ParameterLayout, RowJet, SeparableProblem};
use crate::solver::Curvature;
use crate::solver::system::{BlockPlace, DenseSystem, NormalSystem};

/// What the Newton iteration needs of a cost function.
pub(crate) trait Objective {
    type System: NormalSystem;

    fn layout(&self) -> &ParameterLayout;

    /// `f(x)`.
    fn cost(&mut self, x: &[f64]) -> Result<f64, Breakdown>;

    /// `f(x)`, writing `∇f` into `g`, the curvature into `sys` and
    /// `diag(GN)` into `gn_diag`.
    fn linearize(
        &mut self,
        x: &[f64],
        curvature: Curvature,
        g: &mut [f64],
        sys: &mut Self::System,
        gn_diag: &mut [f64],
    ) -> Result<f64, Breakdown>;

    /// The information matrix `JᵀΣ_W⁻¹J` into `info`, and, when `middle` is
    /// given, the sandwich middle `JᵀΣ_W⁻¹ B Q Bᵀ Σ_W⁻¹ J`.
    fn information(
        &mut self,
        x: &[f64],
        info: &mut Self::System,
        middle: Option<&mut Self::System>,
    ) -> Result<(), Breakdown>;

    /// [`linearize`](Self::linearize), and the information matrix at the
    /// same `x` into `info` (what [`information`](Self::information) with
    /// no sandwich middle gives), in one pass over the rows where the
    /// objective can.
    fn linearize_with_information(
        &mut self,
        x: &[f64],
        curvature: Curvature,
        g: &mut [f64],
        sys: &mut Self::System,
        gn_diag: &mut [f64],
        info: &mut Self::System,
    ) -> Result<f64, Breakdown> {
        linearize_then_information(self, x, curvature, g, sys, gn_diag, info)
    }

    /// The optimal perturbation `E*(x)`.
    fn perturbation(&mut self, x: &[f64]) -> Result<Vec<f64>, Breakdown>;

    /// Whether the cost is a linear least-squares problem.
    fn is_linear(&self) -> bool {
        false
    }
}

/// [`Objective::linearize_with_information`] as two passes: a
/// linearisation, then the information matrix at the same point.
fn linearize_then_information<O: Objective + ?Sized>(
    obj: &mut O,
    x: &[f64],
    curvature: Curvature,
    g: &mut [f64],
    sys: &mut O::System,
    gn_diag: &mut [f64],
    info: &mut O::System,
) -> Result<f64, Breakdown> {
    let f = obj.linearize(x, curvature, g, sys, gn_diag)?;
    obj.information(x, info, None)?;
    Ok(f)
}

/// Whether every entry is finite (no early exit: the loop vectorises).
fn all_finite(v: &[f64]) -> bool {
    v.iter().fold(true, |ok, x| ok & x.is_finite())
}

fn finite_or(v: f64, b: Breakdown) -> Result<f64, Breakdown> {
    if v.is_finite() { Ok(v) } else { Err(b) }
}

// ---------------------------------------------------------------------------
// General dense problems.

/// The CTLS cost of a general [`CtlsProblem`], `O(N²K + N³)` per
/// evaluation.
pub(crate) struct DenseObjective<'p, P: ?Sized> {
    problem: &'p P,
    layout: ParameterLayout,
    w: WeightOp,
    /// `Q`, only for the sandwich covariance of a non-ML weighting.
    q: Option<WeightOp>,
    n: usize,
    k: usize,
    r: Vec<f64>,
    b: Mat<f64>,
}

impl<'p, P: CtlsProblem + ?Sized> DenseObjective<'p, P> {
    pub(crate) fn new(problem: &'p P, w: WeightOp, q: Option<WeightOp>) -> Self {
        let d = problem.dimensions();
        Self {
            problem,
            layout: ParameterLayout::dense(d.parameters),
            w,
            q,
            n: d.equations,
            k: d.noise,
            r: vec![0.0; d.equations],
            b: Mat::zeros(d.equations, d.noise),
        }
    }

    /// Evaluates `r`, `B`, `W Bᵀ` and the factor of `Σ` at `x`.
    fn sigma(&mut self, x: &[f64]) -> Result<(Mat<f64>, Llt<f64>), Breakdown> {
        self.r.fill(0.0);
        self.problem.residual(x, &mut self.r);
        self.b.fill(0.0);
        self.problem.perturbation_map(x, self.b.as_mut());
        if !self.r.iter().all(|v| v.is_finite()) || !self.b.is_all_finite() {
            return Err(Breakdown::NonFiniteEvaluation);
        }
        let wbt = self.w.apply(self.b.transpose());
        let sigma = &self.b * &wbt;
        let llt = sigma
            .llt(Side::Lower)
            .map_err(|_| Breakdown::SingularPerturbationCovariance { equation: None })?;
        Ok((wbt, llt))
    }

    fn lambda(&self, llt: &Llt<f64>) -> Mat<f64> {
        let r = Mat::from_fn(self.n, 1, |i, _| self.r[i]);
        llt.solve(&r)
    }

    fn jacobian(&self, x: &[f64]) -> Result<Mat<f64>, Breakdown> {
        let mut jac = Mat::zeros(self.n, self.layout.len());
        self.problem.jacobian(x, jac.as_mut());
        if jac.is_all_finite() {
            Ok(jac)
        } else {
            Err(Breakdown::NonFiniteEvaluation)
        }
    }
}

impl<P: CtlsProblem + ?Sized> Objective for DenseObjective<'_, P> {
    type System = DenseSystem;

    fn layout(&self) -> &ParameterLayout {
        &self.layout
    }

    fn cost(&mut self, x: &[f64]) -> Result<f64, Breakdown> {
        let (_, llt) = self.sigma(x)?;
        let lam = self.lambda(&llt);
        let f: f64 = (0..self.n).map(|i| self.r[i] * lam[(i, 0)]).sum();
        finite_or(f, Breakdown::NonFiniteEvaluation)
    }

    fn linearize(
        &mut self,
        x: &[f64],
        curvature: Curvature,
        g: &mut [f64],
        sys: &mut DenseSystem,
        gn_diag: &mut [f64],
    ) -> Result<f64, Breakdown> {
        let l = self.layout.len();
        let (wbt, llt) = self.sigma(x)?;
        let lam = self.lambda(&llt);
        let f: f64 = (0..self.n).map(|i| self.r[i] * lam[(i, 0)]).sum();
        let jac = self.jacobian(x)?;
        let e = -(&wbt * &lam);
        let lam_v: Vec<f64> = (0..self.n).map(|i| lam[(i, 0)]).collect();
        let e_v: Vec<f64> = (0..self.k).map(|i| e[(i, 0)]).collect();
        let mut p = Mat::zeros(self.n, l);
        let mut d = Mat::zeros(self.k, l);
        self.problem
            .perturbation_map_derivatives(x, &e_v, &lam_v, p.as_mut(), d.as_mut());
        let a = &jac + &p;
        let grad = 2.0 * (a.transpose() * &lam);
        let sinv_a = llt.solve(&a);
        let gn = 2.0 * (a.transpose() * &sinv_a);
        let hess = match curvature {
            Curvature::GaussNewton => gn.clone(),
            Curvature::Newton => {
                let wd = self.w.apply(d.as_ref());
                let v = &a - &self.b * &wd;
                let sinv_v = llt.solve(&v);
                let mut lh = Mat::zeros(l, l);
                self.problem.lagrangian_hessian(x, &lam_v, &e_v, lh.as_mut());
                2.0 * (v.transpose() * &sinv_v - d.transpose() * &wd + &lh)
            }
        };
        if !(grad.is_all_finite() && hess.is_all_finite() && f.is_finite()) {
            return Err(Breakdown::NonFiniteEvaluation);
        }
        for i in 0..l {
            g[i] = grad[(i, 0)];
            gn_diag[i] = gn[(i, i)];
        }
        sys.clear();
        // Symmetrise: rounding leaves the two triangles a few ulps apart.
        let sym = Mat::from_fn(l, l, |i, j| 0.5 * (hess[(i, j)] + hess[(j, i)]));
        sys.add_dense(&sym);
        Ok(f)
    }

    fn information(
        &mut self,
        x: &[f64],
        info: &mut DenseSystem,
        middle: Option<&mut DenseSystem>,
    ) -> Result<(), Breakdown> {
        let (_, llt) = self.sigma(x)?;
        let jac = self.jacobian(x)?;
        let sinv_j = llt.solve(&jac);
        info.clear();
        info.add_dense(&(jac.transpose() * &sinv_j));
        if let (Some(m), Some(q)) = (middle, self.q.as_ref()) {
            // Jᵀ Σ_W⁻¹ (B Q Bᵀ) Σ_W⁻¹ J = (Bᵀ Σ_W⁻¹ J)ᵀ Q (Bᵀ Σ_W⁻¹ J).
            let bt_sj = self.b.transpose() * &sinv_j;
            let q_bt_sj = q.apply(bt_sj.as_ref());
            m.clear();
            m.add_dense(&(bt_sj.transpose() * &q_bt_sj));
        }
        Ok(())
    }

    fn perturbation(&mut self, x: &[f64]) -> Result<Vec<f64>, Breakdown> {
        let (wbt, llt) = self.sigma(x)?;
        let lam = self.lambda(&llt);
        let e = -(&wbt * &lam);
        Ok((0..self.k).map(|i| e[(i, 0)]).collect())
    }
}

// ---------------------------------------------------------------------------
// Separable problems: Σ diagonal, the cost a sum over rows.

/// The CTLS cost of a [`SeparableProblem`], `O(N k²)` per evaluation for
/// rows touching `k` parameters, assembled into any [`NormalSystem`].
pub(crate) struct SeparableObjective<'p, P: ?Sized, S> {
    problem: &'p P,
    /// `wᵢ`: `Qᵢᵢ` (ML) or `1/Gᵢᵢ` (Frobenius).
    w: Vec<f64>,
    /// `Qᵢᵢ`, only for the sandwich covariance of a non-ML weighting.
    q: Option<Vec<f64>>,
    jet: RowJet,
    /// Row scratch: `a`, `v` and `w` of [`row_terms`], `k` entries each.
    scratch: Vec<f64>,
    h: Vec<f64>,
    /// The local block of each parameter (`u32::MAX` if shared), to check
    /// each row's parameters as it is evaluated.
    owner: Vec<u32>,
    /// Set after a full pass found every row's parameters valid: a
    /// problem's rows keep their parameters from one evaluation to the next.
    validated: bool,
    /// The block path, when the problem evaluates its rows by blocks.
    blocks: Option<BlockPath>,
    _system: std::marker::PhantomData<fn() -> S>,
}

/// The accumulators of the block path: one block's `D_b` and `C_b`, and the
/// shared `S` of a pass.
struct BlockPath {
    d: Vec<f64>,
    c: Vec<f64>,
    sh: Vec<f64>,
    /// The same for the information matrix of a combined pass.
    info: [Vec<f64>; 3],
}

impl<'p, P: SeparableProblem + ?Sized, S: NormalSystem> SeparableObjective<'p, P, S> {
    pub(crate) fn new(problem: &'p P, w: Vec<f64>, q: Option<Vec<f64>>) -> Self {
        let k = problem.max_row_vars();
        let layout = problem.layout();
        let mut owner = vec![u32::MAX; layout.len()];
        for b in 0..layout.blocks() {
            for i in layout.block(b) {
                owner[i] = b as u32;
            }
        }
        let blocks = (problem.evaluates_blocks() && layout.blocks() > 0).then(|| {
            let (nl, s) = (layout.max_block_size(), layout.shared());
            BlockPath {
                d: vec![0.0; nl * nl],
                c: vec![0.0; nl * s],
                sh: vec![0.0; s * s],
                info: [Vec::new(), Vec::new(), Vec::new()],
            }
        });
        Self {
            problem,
            w,
            q,
            jet: RowJet::new(k),
            scratch: vec![0.0; 3 * k],
            h: vec![0.0; k * k],
            owner,
            validated: false,
            blocks,
            _system: std::marker::PhantomData,
        }
    }

    /// One pass over the rows block by block ([`SeparableProblem::evaluate_block`]),
    /// assembling `terms` into `sys` (and the gradient and `diag(GN)` for
    /// the curvature); returns the cost. The cost, the gradient and every
    /// entry are summed in row order: the row path's sums, to the bit.
    fn block_pass(
        &mut self,
        x: &[f64],
        terms: BlockTerms,
        g: &mut [f64],
        gn_diag: &mut [f64],
        sys: &mut S,
        mut info: Option<&mut S>,
    ) -> Result<f64, Breakdown> {
        let Some(path) = self.blocks.as_mut() else {
            return Err(Breakdown::NonFiniteEvaluation);
        };
        let layout = self.problem.layout();
        let (s, ss) = (layout.shared(), layout.shared_start());
        let order = match terms {
            BlockTerms::Curvature(Curvature::Newton) => Order::Hessian,
            _ => Order::Gradient,
        };
        // A system that lends its storage is summed into in place: each
        // block's `D_b`, `C_b` is zeroed as the block starts and `S` once,
        // and the pass writes every entry, so the system needs no clearing.
        // Either way every entry is the same sum from 0 in row order.
        let direct = layout.blocks() > 0 && sys.block_parts(0).is_some();
        let direct_info =
            layout.blocks() > 0 && info.as_deref_mut().is_some_and(|i| i.block_parts(0).is_some());
        if direct {
            if let Some(p) = sys.block_parts(0) {
                p.sh.fill(0.0);
            }
        } else {
            sys.clear();
            path.sh.fill(0.0);
        }
        if let Some(info) = info.as_deref_mut() {
            if direct_info {
                if let Some(p) = info.block_parts(0) {
                    p.sh.fill(0.0);
                }
            } else {
                info.clear();
                let nl = layout.max_block_size();
                for (v, len) in path.info.iter_mut().zip([nl * nl, nl * s, s * s]) {
                    v.clear();
                    v.resize(len, 0.0);
                }
            }
        }
        let mut f = 0.0;
        let mut next_row = 0;
        for b in 0..layout.blocks() {
            let block = layout.block(b);
            let nl = block.len();
            let rows = self.problem.block_rows(b);
            if rows.start != next_row || rows.end < rows.start || rows.end > self.w.len() {
                return Err(Breakdown::InvalidRow { equation: next_row });
            }
            next_row = rows.end;
            let place = BlockPlace {
                block: b,
                start: block.start,
                size: nl,
            };
            let parts = if direct { sys.block_parts(b) } else { None };
            let (d, c, sh) = match parts {
                Some(p) => (p.d, p.c, p.sh),
                None => (&mut path.d[..nl * nl], &mut path.c[..nl * s], &mut path.sh[..]),
            };
            d.fill(0.0);
            c.fill(0.0);
            let with_info = info.is_some();
            let info_parts = match info.as_deref_mut() {
                Some(i) if direct_info => i.block_parts(b),
                _ => None,
            };
            let mut info_acc = match (info_parts, with_info) {
                (Some(p), _) => Some(InfoAcc {
                    d: p.d,
                    c: p.c,
                    sh: p.sh,
                }),
                (None, true) => {
                    let [di, ci, shi] = &mut path.info;
                    Some(InfoAcc {
                        d: &mut di[..nl * nl],
                        c: &mut ci[..nl * s],
                        sh: &mut shi[..],
                    })
                }
                (None, false) => None,
            };
            if let Some(acc) = info_acc.as_mut() {
                acc.d.fill(0.0);
                acc.c.fill(0.0);
            }
            let assembly = Assembly {
                terms,
                w: &self.w[rows.clone()],
                start: block.start,
                local: nl,
                shared_start: ss,
                shared: s,
                g: &mut *g,
                gn_diag: &mut *gn_diag,
                d: &mut *d,
                c: &mut *c,
                sh,
                f,
                validate: !self.validated,
                info: info_acc.as_mut().map(|a| InfoAcc {
                    d: &mut *a.d,
                    c: &mut *a.c,
                    sh: &mut *a.sh,
                }),
            };
            let mut block_rows = BlockRows::assemble(order, rows.start, assembly);
            self.problem.evaluate_block(b, x, &mut block_rows);
            f = block_rows.finish()?;
            if !(all_finite(d) && all_finite(c)) {
                return Err(Breakdown::NonFiniteEvaluation);
            }
            if let Some(acc) = info_acc.as_ref()
                && !(all_finite(acc.d) && all_finite(acc.c))
            {
                return Err(Breakdown::NonFiniteEvaluation);
            }
            if !direct {
                sys.add_block(place, &path.d[..nl * nl], &path.c[..nl * s]);
            }
            if let (Some(info), false) = (info.as_deref_mut(), direct_info) {
                info.add_block(place, &path.info[0][..nl * nl], &path.info[1][..nl * s]);
            }
        }
        if next_row != self.w.len() {
            return Err(Breakdown::InvalidRow { equation: next_row });
        }
        if !direct {
            sys.add_shared(&path.sh);
        }
        let sh_finite = match sys.block_parts(0) {
            Some(p) if direct => all_finite(p.sh),
            _ => all_finite(&path.sh),
        };
        if !(f.is_finite() && sh_finite) {
            return Err(Breakdown::NonFiniteEvaluation);
        }
        if let Some(info) = info {
            let finite = match info.block_parts(0) {
                Some(p) if direct_info => all_finite(p.sh),
                _ => all_finite(&path.info[2]),
            };
            if !finite {
                return Err(Breakdown::NonFiniteEvaluation);
            }
            if !direct_info {
                info.add_shared(&path.info[2]);
            }
        }
        Ok(f)
    }

    /// A linear problem's Hessian is its Gauss–Newton matrix (no second
    /// derivatives, constant `bᵢ`): its rows are not asked for the zeros.
    fn curvature_for(&self, curvature: Curvature) -> Curvature {
        if self.problem.is_linear() {
            Curvature::GaussNewton
        } else {
            curvature
        }
    }

    /// [`linearize`](Objective::linearize) over the blocks, and with `info`
    /// the information matrix in the same pass.
    fn linearize_blocks(
        &mut self,
        x: &[f64],
        curvature: Curvature,
        g: &mut [f64],
        sys: &mut S,
        gn_diag: &mut [f64],
        info: Option<&mut S>,
    ) -> Result<f64, Breakdown> {
        g.fill(0.0);
        gn_diag.fill(0.0);
        let f = self.block_pass(x, BlockTerms::Curvature(curvature), g, gn_diag, sys, info)?;
        if !g.iter().all(|v| v.is_finite()) {
            return Err(Breakdown::NonFiniteEvaluation);
        }
        self.validated = true;
        Ok(f)
    }

    /// Evaluates row `i` and returns `(r, b, s = 1/(w b²), t = r/b)`.
    #[inline(always)]
    fn row(&mut self, i: usize, x: &[f64], order: Order) -> Result<(f64, f64, f64, f64), Breakdown> {
        self.jet.reset(order);
        self.problem.evaluate_row(i, x, &mut self.jet);
        if !self.validated {
            self.check_row(i)?;
        }
        let (r, b) = (self.jet.residual, self.jet.perturbation);
        if !(r.is_finite() && b.is_finite()) {
            return Err(Breakdown::NonFiniteEvaluation);
        }
        let bw = b * self.w[i];
        let sb = b * bw;
        if !(sb > f64::MIN_POSITIVE && sb.is_finite()) {
            return Err(Breakdown::SingularPerturbationCovariance { equation: Some(i) });
        }
        // One division per row (its latency sits on every row's critical
        // path): r/b = r·bw·s.
        let s = 1.0 / sb;
        Ok((r, b, s, r * bw * s))
    }

    /// Row `i`'s parameters exist and touch one local block at most.
    fn check_row(&self, i: usize) -> Result<(), Breakdown> {
        let mut block = u32::MAX;
        for &v in self.jet.vars() {
            match self.owner.get(v) {
                None => return Err(Breakdown::InvalidRow { equation: i }),
                Some(&u32::MAX) => {}
                Some(&b) if block == u32::MAX || block == b => block = b,
                Some(_) => return Err(Breakdown::InvalidRow { equation: i }),
            }
        }
        Ok(())
    }
}

impl<P: SeparableProblem + ?Sized, S: NormalSystem> Objective for SeparableObjective<'_, P, S> {
    type System = S;

    fn is_linear(&self) -> bool {
        self.problem.is_linear()
    }

    fn layout(&self) -> &ParameterLayout {
        self.problem.layout()
    }

    fn cost(&mut self, x: &[f64]) -> Result<f64, Breakdown> {
        let mut f = 0.0;
        for i in 0..self.problem.equations() {
            let (r, _, s, _) = self.row(i, x, Order::Value)?;
            f += s * r * r;
        }
        finite_or(f, Breakdown::NonFiniteEvaluation)
    }

    fn linearize(
        &mut self,
        x: &[f64],
        curvature: Curvature,
        g: &mut [f64],
        sys: &mut S,
        gn_diag: &mut [f64],
    ) -> Result<f64, Breakdown> {
        let curvature = self.curvature_for(curvature);
        if self.blocks.is_some() {
            return self.linearize_blocks(x, curvature, g, sys, gn_diag, None);
        }
        let order = match curvature {
            Curvature::Newton => Order::Hessian,
            Curvature::GaussNewton => Order::Gradient,
        };
        g.fill(0.0);
        gn_diag.fill(0.0);
        sys.clear();
        let mut f = 0.0;
        let mut check = 0.0;
        for i in 0..self.problem.equations() {
            let (r, _, s, t) = self.row(i, x, order)?;
            f += s * r * r;
            let p = self.jet.parts();
            let n = p.vars.len();
            let h = &mut self.h[..n * n];
            // The row's size is a constant in each arm: the row terms and
            // the assembly are unrolled for it.
            check += with_size!(
                n,
                |N| {
                    let (vars, h, trace) = row_terms_n::<N>(&p, s, r, t, curvature, g, gn_diag);
                    sys.add_local_array::<N>(&vars, &h);
                    trace
                },
                {
                    let c = row_terms(&p, s, r, t, curvature, g, gn_diag, &mut self.scratch, h, n);
                    sys.add_local(p.vars, h);
                    c
                }
            );
        }
        if !(f.is_finite() && check.is_finite() && g.iter().all(|v| v.is_finite())) {
            return Err(Breakdown::NonFiniteEvaluation);
        }
        self.validated = true;
        Ok(f)
    }

    fn linearize_with_information(
        &mut self,
        x: &[f64],
        curvature: Curvature,
        g: &mut [f64],
        sys: &mut S,
        gn_diag: &mut [f64],
        info: &mut S,
    ) -> Result<f64, Breakdown> {
        if self.blocks.is_none() {
            return linearize_then_information(self, x, curvature, g, sys, gn_diag, info);
        }
        let curvature = self.curvature_for(curvature);
        self.linearize_blocks(x, curvature, g, sys, gn_diag, Some(info))
    }

    fn information(&mut self, x: &[f64], info: &mut S, mut middle: Option<&mut S>) -> Result<(), Breakdown> {
        if middle.is_none() && self.blocks.is_some() {
            self.block_pass(x, BlockTerms::Information, &mut [], &mut [], info, None)?;
            self.validated = true;
            return Ok(());
        }
        info.clear();
        if let Some(m) = middle.as_deref_mut() {
            m.clear();
        }
        let mut check = 0.0;
        for i in 0..self.problem.equations() {
            let (_, b, s, _) = self.row(i, x, Order::Gradient)?;
            let p = self.jet.parts();
            let n = p.vars.len();
            let h = &mut self.h[..n * n];
            check += with_size!(
                n,
                |N| {
                    let (vars, h, trace) = outer_n::<N>(s, &p);
                    info.add_local_array::<N>(&vars, &h);
                    trace
                },
                {
                    let c = outer_lower(s, p.grad_r, h, n);
                    info.add_local(p.vars, h);
                    c
                }
            );
            if let (Some(m), Some(q)) = (middle.as_deref_mut(), self.q.as_ref()) {
                // Σ_W⁻¹ (b q b) Σ_W⁻¹ = q b² s².
                let c = q[i] * b * b * s * s;
                for k in 0..n {
                    for j in k..n {
                        h[j + k * n] = c * p.grad_r[j] * p.grad_r[k];
                    }
                }
                m.add_local(p.vars, h);
            }
        }
        if check.is_finite() {
            Ok(())
        } else {
            Err(Breakdown::NonFiniteEvaluation)
        }
    }

    fn perturbation(&mut self, x: &[f64]) -> Result<Vec<f64>, Breakdown> {
        (0..self.problem.equations())
            .map(|i| self.row(i, x, Order::Value).map(|(_, _, _, t)| -t))
            .collect()
    }
}

/// `h ← c·ggᵀ` (lower triangle, `n × n`); returns the trace. Callers pass
/// a literal `n` for the common sizes so that the loops unroll.
#[inline(always)]
fn outer_lower(c: f64, g: &[f64], h: &mut [f64], n: usize) -> f64 {
    let (g, h) = (&g[..n], &mut h[..n * n]);
    for k in 0..n {
        let ck = c * g[k];
        for j in k..n {
            h[j + k * n] = ck * g[j];
        }
    }
    (0..n).map(|k| h[k + k * n]).sum()
}

/// A row's parameters, `c·∇r∇rᵀ` (lower triangle, `h[k][j]` for `j ≥ k`)
/// and its trace, for rows of exactly `N` parameters, on stack arrays.
#[inline(always)]
fn outer_n<const N: usize>(c: f64, p: &JetParts<'_>) -> ([usize; N], [[f64; N]; N], f64) {
    let mut h = [[0.0; N]; N];
    let trace = outer_lower(c, p.grad_r, h.as_flattened_mut(), N);
    (std::array::from_fn(|k| p.vars[k]), h, trace)
}

/// [`row_terms`] for rows of exactly `N` parameters, on stack arrays:
/// returns the parameters, the local curvature (`h[k][j]` holding entry
/// `(j, k)`, `j ≥ k`) and its trace.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn row_terms_n<const N: usize>(
    p: &JetParts<'_>,
    s: f64,
    r: f64,
    t: f64,
    curvature: Curvature,
    g: &mut [f64],
    gn_diag: &mut [f64],
) -> ([usize; N], [[f64; N]; N], f64) {
    let mut scratch = [[0.0; N]; 3];
    let mut h = [[0.0; N]; N];
    let trace = row_terms(
        p,
        s,
        r,
        t,
        curvature,
        g,
        gn_diag,
        scratch.as_flattened_mut(),
        h.as_flattened_mut(),
        N,
    );
    (std::array::from_fn(|k| p.vars[k]), h, trace)
}

/// One row's gradient, Gauss–Newton diagonal and (lower-triangle) local
/// curvature, for rows touching `n` parameters; callers pass a literal `n`
/// for the common sizes, so that inlining unrolls the loops. Returns the
/// trace of the local curvature (for the finiteness check).
#[inline(always)]
fn row_terms(
    p: &JetParts<'_>,
    s: f64,
    r: f64,
    t: f64,
    curvature: Curvature,
    g: &mut [f64],
    gn_diag: &mut [f64],
    scratch: &mut [f64],
    h: &mut [f64],
    n: usize,
) -> f64 {
    let (vars, gr, gb) = (&p.vars[..n], &p.grad_r[..n], &p.grad_b[..n]);
    let k_max = scratch.len() / 3;
    let (a, vw) = scratch.split_at_mut(k_max);
    let (v, w) = vw.split_at_mut(k_max);
    let (a, v, w) = (&mut a[..n], &mut v[..n], &mut w[..n]);
    let h = &mut h[..n * n];
    let (s2, s2r) = (2.0 * s, 2.0 * s * r);
    for k in 0..n {
        a[k] = gr[k] - t * gb[k];
        g[vars[k]] += s2r * a[k];
        gn_diag[vars[k]] += s2 * a[k] * a[k];
    }
    // Lower triangle only (j ≥ k): the systems mirror it.
    match curvature {
        Curvature::GaussNewton => {
            for k in 0..n {
                let ak = s2 * a[k];
                for j in k..n {
                    h[j + k * n] = ak * a[j];
                }
            }
        }
        Curvature::Newton => {
            // ∇²φ = 2s[aaᵀ − t(∇b aᵀ + a ∇bᵀ)] + 2sr(∇²r − t∇²b)
            // = w aᵀ − a vᵀ with v = 2st∇b, w = 2sa − v: two products an entry.
            for k in 0..n {
                v[k] = s2 * t * gb[k];
                w[k] = s2 * a[k] - v[k];
            }
            for k in 0..n {
                for j in k..n {
                    h[j + k * n] = w[j] * a[k] - a[j] * v[k];
                }
            }
            for &(j, k, v) in p.hess_r {
                h[j + k * n] += s2r * v;
            }
            let s2rt = s2r * t;
            for &(j, k, v) in p.hess_b {
                h[j + k * n] -= s2rt * v;
            }
        }
    }
    (0..n).map(|k| h[k + k * n]).sum()
}
