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

use crate::error::{Breakdown, CtlsError, Result};
use crate::layout::ParameterLayout;
use crate::noise::{WeightOp, Weighting};
use crate::problem::CtlsProblem;
use crate::row::Order;
use crate::separable::{BlockProblem, SeparableProblem};
use crate::solver::assembly::{BlockSums, BlockTerms, LocalSums, Parts, RowTarget, Terms};
use crate::solver::options::Curvature;
use crate::solver::system::{BlockPlace, DenseSystem, NormalSystem};
use crate::writer::{RowWriter, Sink};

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

/// What an objective is built for: a minimisation needs at least as many
/// equations as unknowns, an evaluation (cost, covariance, check) does
/// not.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Use {
    Minimise,
    Evaluate,
}

pub(crate) fn dense_objective<P: CtlsProblem + ?Sized>(
    problem: &P,
    weighting: Weighting,
    purpose: Use,
) -> Result<DenseObjective<'_, P>> {
    let d = problem.dimensions();
    if purpose == Use::Minimise && d.equations < d.parameters {
        return Err(CtlsError::NotIdentifiable {
            equations: d.equations,
            unknowns: d.parameters,
        });
    }
    let q = problem.noise_covariance();
    q.validate("noise covariance Q", d.noise)?;
    let (w, q_op) = match weighting {
        Weighting::MaximumLikelihood => (WeightOp::from_matrix(&q), None),
        Weighting::Frobenius => {
            let g = problem.frobenius_gram().ok_or(CtlsError::WeightingUnavailable {
                weighting: weighting.name(),
            })?;
            g.validate("Frobenius Gram matrix G", d.noise)?;
            (
                WeightOp::inverse_of(&g, "Frobenius Gram matrix G")?,
                Some(WeightOp::from_matrix(&q)),
            )
        }
    };
    Ok(DenseObjective::new(problem, w, q_op))
}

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
        general_jacobian(self.problem, x, self.n, self.layout.len())
    }
}

/// `J = ∂r/∂X` (`n × l`) of a general problem at `x`, checked finite.
pub(crate) fn general_jacobian<P: CtlsProblem + ?Sized>(
    problem: &P,
    x: &[f64],
    n: usize,
    l: usize,
) -> Result<Mat<f64>, Breakdown> {
    let mut jac = Mat::zeros(n, l);
    problem.jacobian(x, jac.as_mut());
    if jac.is_all_finite() {
        Ok(jac)
    } else {
        Err(Breakdown::NonFiniteEvaluation)
    }
}

/// A general problem's linearisation handed to the iteration: `∇f`
/// (`grad`, `L × 1`) into `g`, `diag(GN)` into `gn_diag` and the
/// symmetrised curvature into `sys`, once every part is finite.
pub(crate) fn store_linearization(
    f: f64,
    grad: &Mat<f64>,
    gn: &Mat<f64>,
    hess: &Mat<f64>,
    g: &mut [f64],
    gn_diag: &mut [f64],
    sys: &mut DenseSystem,
) -> Result<(), Breakdown> {
    if !(grad.is_all_finite() && hess.is_all_finite() && f.is_finite()) {
        return Err(Breakdown::NonFiniteEvaluation);
    }
    let l = hess.nrows();
    for i in 0..l {
        g[i] = grad[(i, 0)];
        gn_diag[i] = gn[(i, i)];
    }
    sys.clear();
    // Symmetrise: rounding leaves the two triangles a few ulps apart.
    let sym = Mat::from_fn(l, l, |i, j| 0.5 * (hess[(i, j)] + hess[(j, i)]));
    sys.add_dense(&sym);
    Ok(())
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
        store_linearization(f, &grad, &gn, &hess, g, gn_diag, sys)?;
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
/// rows touching `k` parameters, assembled into any system that takes
/// rows ([`RowTarget`]).
pub(crate) struct SeparableObjective<'p, P: ?Sized, S> {
    problem: &'p P,
    /// The problem's block statement, when it has one and the layout has
    /// blocks: the linearisations and the information matrix go by blocks.
    blocks: Option<&'p dyn BlockProblem>,
    /// `wᵢ`: `Qᵢᵢ` (ML) or `1/Gᵢᵢ` (Frobenius).
    w: Vec<f64>,
    /// `Qᵢᵢ`, only for the sandwich covariance of a non-ML weighting.
    q: Option<Vec<f64>>,
    /// The local block of each parameter (`u32::MAX` if shared), to check
    /// each row's parameters as it is evaluated.
    owner: Vec<u32>,
    /// Set after a full pass found every row's parameters valid: a
    /// problem's rows keep their parameters from one evaluation to the next.
    validated: bool,
    /// Accumulators of the block path for a system that does not lend its
    /// storage: one block's `D_b` and `C_b`, the shared `S`, and the same
    /// for the information matrix of a combined pass (sized when used).
    scratch: [Vec<f64>; 3],
    info_scratch: [Vec<f64>; 3],
    _system: std::marker::PhantomData<fn() -> S>,
}

impl<'p, P: SeparableProblem + ?Sized, S: RowTarget> SeparableObjective<'p, P, S> {
    pub(crate) fn new(problem: &'p P, w: Vec<f64>, q: Option<Vec<f64>>) -> Self {
        let layout = problem.layout();
        let mut owner = vec![u32::MAX; layout.len()];
        for b in 0..layout.blocks() {
            for i in layout.block(b) {
                owner[i] = b as u32;
            }
        }
        let blocks = problem.blocks().filter(|_| layout.blocks() > 0);
        let scratch = if blocks.is_some() {
            let (nl, s) = (layout.max_block_size(), layout.shared());
            [vec![0.0; nl * nl], vec![0.0; nl * s], vec![0.0; s * s]]
        } else {
            Default::default()
        };
        Self {
            problem,
            blocks,
            w,
            q,
            owner,
            validated: false,
            scratch,
            info_scratch: Default::default(),
            _system: std::marker::PhantomData,
        }
    }

    /// One pass over the rows one at a time ([`SeparableProblem::evaluate_row`]),
    /// forming `terms` into `target` (and `middle`, `perturbation`);
    /// returns the cost and the sum of the curvatures' traces.
    #[allow(clippy::too_many_arguments)]
    fn row_pass(
        &self,
        x: &[f64],
        terms: Terms,
        order: Order,
        g: &mut [f64],
        gn_diag: &mut [f64],
        target: Option<&mut S>,
        middle: Option<&mut S>,
        perturbation: Option<&mut Vec<f64>>,
    ) -> Result<(f64, f64), Breakdown> {
        let n = self.problem.equations();
        let q = self.q.as_deref().unwrap_or(&[]);
        let sums = LocalSums {
            terms,
            w: &self.w,
            g,
            gn_diag,
            target: target.map(|s| s.row_target()),
            middle: middle.filter(|_| !q.is_empty()).map(|m| (m.row_target(), q)),
            owner: (!self.validated).then_some(&self.owner[..]),
            perturbation,
            f: 0.0,
            check: 0.0,
        };
        let mut out = RowWriter::new(order, 0, n, Sink::Local(sums));
        for i in 0..n {
            self.problem.evaluate_row(i, x, &mut out);
            if out.pushed() != i + 1 {
                return Err(out.error().unwrap_or(Breakdown::InvalidRow { equation: i }));
            }
        }
        match out.into_sink()? {
            Sink::Local(s) => Ok((s.f, s.check)),
            _ => Err(Breakdown::NonFiniteEvaluation),
        }
    }

    /// One pass over the rows block by block ([`BlockProblem::evaluate_block`]),
    /// forming `terms` into `sys` (and the gradient and `diag(GN)` for the
    /// curvature, and the information matrix into `info`); returns the
    /// cost. The cost, the gradient and every entry are summed in row
    /// order: the row path's sums, to the bit.
    fn block_pass(
        &mut self,
        blocks: &dyn BlockProblem,
        x: &[f64],
        terms: BlockTerms,
        g: &mut [f64],
        gn_diag: &mut [f64],
        sys: &mut S,
        mut info: Option<&mut S>,
    ) -> Result<f64, Breakdown> {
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
        let direct = sys.block_parts(0).is_some();
        let direct_info = info.as_deref_mut().is_some_and(|i| i.block_parts(0).is_some());
        let [path_d, path_c, path_sh] = &mut self.scratch;
        if direct {
            if let Some(p) = sys.block_parts(0) {
                p.sh.fill(0.0);
            }
        } else {
            sys.clear();
            path_sh.fill(0.0);
        }
        if let Some(info) = info.as_deref_mut() {
            if direct_info {
                if let Some(p) = info.block_parts(0) {
                    p.sh.fill(0.0);
                }
            } else {
                info.clear();
                let nl = layout.max_block_size();
                for (v, len) in self.info_scratch.iter_mut().zip([nl * nl, nl * s, s * s]) {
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
            let rows = blocks.block_rows(b);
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
                None => (&mut path_d[..nl * nl], &mut path_c[..nl * s], &mut path_sh[..]),
            };
            d.fill(0.0);
            c.fill(0.0);
            let info_parts = match info.as_deref_mut() {
                Some(i) if direct_info => i.block_parts(b).map(|p| Parts {
                    d: p.d,
                    c: p.c,
                    sh: p.sh,
                }),
                Some(_) => {
                    let [di, ci, shi] = &mut self.info_scratch;
                    Some(Parts {
                        d: &mut di[..nl * nl],
                        c: &mut ci[..nl * s],
                        sh: &mut shi[..],
                    })
                }
                None => None,
            };
            let mut sums = BlockSums {
                terms,
                w: &self.w[rows.clone()],
                start: block.start,
                local: nl,
                shared_start: ss,
                shared: s,
                g: &mut *g,
                gn_diag: &mut *gn_diag,
                sums: Parts { d, c, sh },
                f,
                validate: !self.validated,
                info: info_parts,
            };
            if let Some(acc) = sums.info.as_mut() {
                acc.d.fill(0.0);
                acc.c.fill(0.0);
            }
            let mut out = RowWriter::new(order, rows.start, rows.len(), Sink::Block(sums));
            blocks.evaluate_block(b, x, &mut out);
            let Sink::Block(sums) = out.into_sink()? else {
                return Err(Breakdown::NonFiniteEvaluation);
            };
            f = sums.f;
            if !(all_finite(sums.sums.d) && all_finite(sums.sums.c)) {
                return Err(Breakdown::NonFiniteEvaluation);
            }
            if let Some(acc) = sums.info.as_ref()
                && !(all_finite(acc.d) && all_finite(acc.c))
            {
                return Err(Breakdown::NonFiniteEvaluation);
            }
            if !direct {
                sys.add_block(place, &path_d[..nl * nl], &path_c[..nl * s]);
            }
            if let (Some(info), false) = (info.as_deref_mut(), direct_info) {
                info.add_block(
                    place,
                    &self.info_scratch[0][..nl * nl],
                    &self.info_scratch[1][..nl * s],
                );
            }
        }
        if next_row != self.w.len() {
            return Err(Breakdown::InvalidRow { equation: next_row });
        }
        if !direct {
            sys.add_shared(path_sh);
        }
        let sh_finite = match sys.block_parts(0) {
            Some(p) if direct => all_finite(p.sh),
            _ => all_finite(path_sh),
        };
        if !(f.is_finite() && sh_finite) {
            return Err(Breakdown::NonFiniteEvaluation);
        }
        if let Some(info) = info {
            let finite = match info.block_parts(0) {
                Some(p) if direct_info => all_finite(p.sh),
                _ => all_finite(&self.info_scratch[2]),
            };
            if !finite {
                return Err(Breakdown::NonFiniteEvaluation);
            }
            if !direct_info {
                info.add_shared(&self.info_scratch[2]);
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
        blocks: &dyn BlockProblem,
        x: &[f64],
        curvature: Curvature,
        g: &mut [f64],
        sys: &mut S,
        gn_diag: &mut [f64],
        info: Option<&mut S>,
    ) -> Result<f64, Breakdown> {
        g.fill(0.0);
        gn_diag.fill(0.0);
        let f = self.block_pass(blocks, x, BlockTerms::Curvature(curvature), g, gn_diag, sys, info)?;
        if !g.iter().all(|v| v.is_finite()) {
            return Err(Breakdown::NonFiniteEvaluation);
        }
        self.validated = true;
        Ok(f)
    }
}

impl<P: SeparableProblem + ?Sized, S: RowTarget> Objective for SeparableObjective<'_, P, S> {
    type System = S;

    fn is_linear(&self) -> bool {
        self.problem.is_linear()
    }

    fn layout(&self) -> &ParameterLayout {
        self.problem.layout()
    }

    fn cost(&mut self, x: &[f64]) -> Result<f64, Breakdown> {
        let (f, _) = self.row_pass(x, Terms::Value, Order::Value, &mut [], &mut [], None, None, None)?;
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
        if let Some(blocks) = self.blocks {
            return self.linearize_blocks(blocks, x, curvature, g, sys, gn_diag, None);
        }
        let order = match curvature {
            Curvature::Newton => Order::Hessian,
            Curvature::GaussNewton => Order::Gradient,
        };
        g.fill(0.0);
        gn_diag.fill(0.0);
        sys.clear();
        let (f, check) = self.row_pass(
            x,
            Terms::Curvature(curvature),
            order,
            g,
            gn_diag,
            Some(sys),
            None,
            None,
        )?;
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
        let Some(blocks) = self.blocks else {
            return linearize_then_information(self, x, curvature, g, sys, gn_diag, info);
        };
        let curvature = self.curvature_for(curvature);
        self.linearize_blocks(blocks, x, curvature, g, sys, gn_diag, Some(info))
    }

    fn information(&mut self, x: &[f64], info: &mut S, mut middle: Option<&mut S>) -> Result<(), Breakdown> {
        if let (None, Some(blocks)) = (middle.as_ref(), self.blocks) {
            self.block_pass(blocks, x, BlockTerms::Information, &mut [], &mut [], info, None)?;
            self.validated = true;
            return Ok(());
        }
        info.clear();
        if let Some(m) = middle.as_deref_mut() {
            m.clear();
        }
        let (_, check) = self.row_pass(
            x,
            Terms::Information,
            Order::Gradient,
            &mut [],
            &mut [],
            Some(info),
            middle,
            None,
        )?;
        if check.is_finite() {
            Ok(())
        } else {
            Err(Breakdown::NonFiniteEvaluation)
        }
    }

    fn perturbation(&mut self, x: &[f64]) -> Result<Vec<f64>, Breakdown> {
        let mut e = Vec::with_capacity(self.problem.equations());
        self.row_pass(
            x,
            Terms::Perturbation,
            Order::Value,
            &mut [],
            &mut [],
            None,
            None,
            Some(&mut e),
        )?;
        Ok(e)
    }
}
