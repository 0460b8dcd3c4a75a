//! The safeguarded Newton iteration (the seed paper's eq. 14).

/// `$body` with `$n` a constant for the common small sizes 1 to 6 (so that
/// inlined kernels unroll and size-generic calls resolve), `$other` for any
/// other size; without `$other`, `$body` with `$n` the size itself.
macro_rules! with_size {
    ($size:expr, |$n:ident| $body:expr, $other:expr) => {
        match $size {
            1 => {
                #[allow(non_upper_case_globals)]
                const $n: usize = 1;
                $body
            }
            2 => {
                #[allow(non_upper_case_globals)]
                const $n: usize = 2;
                $body
            }
            3 => {
                #[allow(non_upper_case_globals)]
                const $n: usize = 3;
                $body
            }
            4 => {
                #[allow(non_upper_case_globals)]
                const $n: usize = 4;
                $body
            }
            5 => {
                #[allow(non_upper_case_globals)]
                const $n: usize = 5;
                $body
            }
            6 => {
                #[allow(non_upper_case_globals)]
                const $n: usize = 6;
                $body
            }
            _ => $other,
        }
    };
    ($size:expr, |$n:ident| $body:expr) => {{
        let size = $size;
        with_size!(size, |$n| $body, {
            let $n = size;
            $body
        })
    }};
}

pub(crate) mod arrowhead;
pub(crate) mod assembly;
pub(crate) mod coupled;
pub(crate) mod objective;
pub(crate) mod options;
pub(crate) mod sparse;
pub(crate) mod system;
pub(crate) mod workspace;

use crate::coupled::CoupledBlockProblem;
use crate::covariance::{Covariance, CovarianceError};
use crate::error::{Breakdown, CtlsError, Result, check_finite, check_len};
use crate::linear::LinearBlocks;
use crate::noise::{NoiseMatrix, Weighting, check_positive_diagonal};
use crate::problem::CtlsProblem;
use crate::rows::SeparableRows;
use crate::separable::{SeparableProblem, validate_rows};
use arrowhead::ArrowheadSystem;
use assembly::RowTarget;
use coupled::CoupledObjective;
use objective::{DenseObjective, Objective, SeparableObjective};
pub(crate) use objective::{Use, dense_objective};
pub use options::{Curvature, LinearSolver, Report, Solution, SolverOptions, Storage, Termination};
use sparse::SparseObjective;
use system::{DenseSystem, NormalSystem};
pub use workspace::Workspace;

/// The CTLS solver: a configuration, applied to problems.
///
/// ```
/// use ctls_core::{CtlsSolver, SolverOptions, Curvature};
/// let mut options = SolverOptions::default();
/// options.curvature = Curvature::GaussNewton;
/// let solver = CtlsSolver::new(options);
/// assert!(solver.is_ok());
/// ```
#[derive(Debug, Clone)]
pub struct CtlsSolver {
    options: SolverOptions,
}

impl CtlsSolver {
    /// Checks the options.
    pub fn new(options: SolverOptions) -> Result<Self> {
        options.validate()?;
        Ok(Self { options })
    }

    /// The configuration.
    pub fn options(&self) -> &SolverOptions {
        &self.options
    }

    /// Minimises the CTLS cost of a general problem from `x0`, with `Σ`
    /// stored as [`SolverOptions::storage`] says.
    pub fn solve<P: CtlsProblem + ?Sized>(&self, problem: &P, x0: &[f64]) -> Result<Solution> {
        if let Some(rows) = self.separable_statement(problem)? {
            let mut solution = self.solve_separable(rows, x0)?;
            if !solution.perturbation.is_empty() {
                solution.perturbation = rows.perturbation(&solution.x, &solution.perturbation);
            }
            return Ok(solution);
        }
        if let Some(blocks) = self.block_statement(problem)? {
            check_len("starting point", problem.dimensions().parameters, x0.len())?;
            let solution = self.solve_coupled(blocks, &blocks.to_blocks(x0))?;
            return Ok(blocks.solution_from_blocks(solution));
        }
        let ws = &mut Workspace::new();
        match general_objective(problem, &self.options, Use::Minimise)? {
            General::Dense(mut obj) => minimize(&mut obj, x0, &self.options, ws),
            General::Sparse(mut obj) => minimize(&mut obj, x0, &self.options, ws),
        }
    }

    /// Which storage of `Σ` [`solve`](Self::solve) takes for `problem`
    /// under this solver's options ([`Storage::Dense`],
    /// [`Storage::Sparse`] or [`Storage::Separable`]).
    pub fn storage_for<P: CtlsProblem + ?Sized>(&self, problem: &P) -> Result<Storage> {
        if self.separable_statement(problem)?.is_some() {
            return Ok(Storage::Separable);
        }
        if self.block_statement(problem)?.is_some() {
            return Ok(Storage::Blocks);
        }
        Ok(match general_objective(problem, &self.options, Use::Evaluate)? {
            General::Dense(_) => Storage::Dense,
            General::Sparse(_) => Storage::Sparse,
        })
    }

    /// Minimises the CTLS cost of a separable problem from `x0` (with a
    /// fresh [`Workspace`]).
    pub fn solve_separable<P: SeparableProblem + ?Sized>(&self, problem: &P, x0: &[f64]) -> Result<Solution> {
        self.solve_separable_in(problem, x0, &mut Workspace::new())
    }

    /// [`solve_separable`](Self::solve_separable) with the memory of
    /// earlier solves: a caller that runs many solves passes them one
    /// workspace (one per thread). The result does not depend on it.
    pub fn solve_separable_in<P: SeparableProblem + ?Sized>(
        &self,
        problem: &P,
        x0: &[f64],
        workspace: &mut Workspace,
    ) -> Result<Solution> {
        check_len("starting point", problem.layout().len(), x0.len())?;
        check_finite("starting point", x0)?;
        let result = if self.options.linear_solver.schur_for(problem.layout()) {
            let mut obj =
                separable_objective::<P, ArrowheadSystem>(problem, self.options.weighting, Use::Minimise)?;
            minimize(&mut obj, x0, &self.options, workspace)
        } else {
            let mut obj =
                separable_objective::<P, DenseSystem>(problem, self.options.weighting, Use::Minimise)?;
            minimize(&mut obj, x0, &self.options, workspace)
        };
        result.map_err(layout_error)
    }
}

impl CtlsSolver {
    /// Minimises the CTLS cost of a problem whose noise couples the
    /// equations of one local block only (with a fresh [`Workspace`]):
    /// each block's cost, gradient and exact Hessian by the general
    /// formulas on its own equations, summed into the block-arrowhead
    /// system and solved by a Schur complement on the shared unknowns
    /// ([`SolverOptions::linear_solver`] decides, as on the separable
    /// path).
    pub fn solve_coupled<P: CoupledBlockProblem + ?Sized>(
        &self,
        problem: &P,
        x0: &[f64],
    ) -> Result<Solution> {
        self.solve_coupled_in(problem, x0, &mut Workspace::new())
    }

    /// [`solve_coupled`](Self::solve_coupled) with the memory of earlier
    /// solves.
    pub fn solve_coupled_in<P: CoupledBlockProblem + ?Sized>(
        &self,
        problem: &P,
        x0: &[f64],
        workspace: &mut Workspace,
    ) -> Result<Solution> {
        check_len("starting point", problem.layout().len(), x0.len())?;
        check_finite("starting point", x0)?;
        let weighting = self.options.weighting;
        if self.options.linear_solver.schur_for(problem.layout()) {
            let mut obj = CoupledObjective::<P, ArrowheadSystem>::new(problem, weighting, Use::Minimise)?;
            minimize(&mut obj, x0, &self.options, workspace)
        } else {
            let mut obj = CoupledObjective::<P, DenseSystem>::new(problem, weighting, Use::Minimise)?;
            minimize(&mut obj, x0, &self.options, workspace)
        }
    }

    /// The first-order covariance at `x` of a [`CoupledBlockProblem`]
    /// under this solver's weighting.
    pub fn covariance_coupled<P: CoupledBlockProblem + ?Sized>(
        &self,
        problem: &P,
        x: &[f64],
    ) -> Result<Covariance> {
        check_len("point", problem.layout().len(), x.len())?;
        check_finite("point", x)?;
        let ws = &mut Workspace::new();
        let weighting = self.options.weighting;
        let covariance = if self.options.linear_solver.schur_for(problem.layout()) {
            let mut obj = CoupledObjective::<P, ArrowheadSystem>::new(problem, weighting, Use::Evaluate)?;
            covariance_at(&mut obj, x, weighting, None, ws)
        } else {
            let mut obj = CoupledObjective::<P, DenseSystem>::new(problem, weighting, Use::Evaluate)?;
            covariance_at(&mut obj, x, weighting, None, ws)
        };
        Ok(covariance?)
    }

    /// [`cramer_rao_bound`](Self::cramer_rao_bound) for a
    /// [`CoupledBlockProblem`] (its blocks stated on the noise-free data).
    pub fn cramer_rao_bound_coupled<P: CoupledBlockProblem + ?Sized>(
        &self,
        noise_free: &P,
        truth: &[f64],
    ) -> Result<Covariance> {
        self.maximum_likelihood().covariance_coupled(noise_free, truth)
    }

    /// This solver with the maximum-likelihood weighting (what a bound is
    /// evaluated under).
    fn maximum_likelihood(&self) -> Self {
        let mut ml = self.clone();
        ml.options.weighting = Weighting::MaximumLikelihood;
        ml
    }

    /// The problem's statement by blocks, if the options take it.
    fn block_statement<'p, P: CtlsProblem + ?Sized>(
        &self,
        problem: &'p P,
    ) -> Result<Option<&'p LinearBlocks>> {
        match (self.options.storage, problem.coupled_blocks()) {
            (Storage::Auto | Storage::Blocks, Some(blocks)) => Ok(Some(blocks)),
            (Storage::Blocks, None) => Err(CtlsError::InvalidOption {
                option: "storage",
                reason: "the block path needs a problem with a statement by blocks (a LinearCtls whose noise couples \
                         small groups of equations and many of whose unknowns are local to one group)",
            }),
            _ => Ok(None),
        }
    }

    /// The problem's separable statement, if the options take it.
    fn separable_statement<'p, P: CtlsProblem + ?Sized>(
        &self,
        problem: &'p P,
    ) -> Result<Option<&'p SeparableRows>> {
        let ml = self.options.weighting == Weighting::MaximumLikelihood;
        match (self.options.storage, problem.separable_rows()) {
            (Storage::Auto, Some(rows)) if ml => Ok(Some(rows)),
            (Storage::Separable, Some(rows)) if ml => Ok(Some(rows)),
            (Storage::Separable, _) => Err(CtlsError::InvalidOption {
                option: "storage",
                reason: "the separable path needs a problem with a separable statement and the maximum-likelihood weighting",
            }),
            _ => Ok(None),
        }
    }

    /// The first-order covariance of the estimate at `x` for a general
    /// problem, under this solver's weighting (see [`Covariance`]). A
    /// covariance that is not available there (a singular information
    /// matrix) is [`CtlsError::Covariance`].
    pub fn covariance<P: CtlsProblem + ?Sized>(&self, problem: &P, x: &[f64]) -> Result<Covariance> {
        check_len("point", problem.dimensions().parameters, x.len())?;
        check_finite("point", x)?;
        if let Some(rows) = self.separable_statement(problem)? {
            return self.covariance_separable(rows, x);
        }
        if let Some(blocks) = self.block_statement(problem)? {
            let c = self.covariance_coupled(blocks, &blocks.to_blocks(x))?;
            return Ok(blocks.covariance_from_blocks(&c));
        }
        let ws = &mut Workspace::new();
        let weighting = self.options.weighting;
        Ok(match general_objective(problem, &self.options, Use::Evaluate)? {
            General::Dense(mut obj) => covariance_at(&mut obj, x, weighting, None, ws),
            General::Sparse(mut obj) => covariance_at(&mut obj, x, weighting, None, ws),
        }?)
    }

    /// The Cramér–Rao bound at the truth: the maximum-likelihood
    /// first-order covariance `(JᵀΣ⁻¹J)⁻¹` of `noise_free` (the problem
    /// stated on the noise-free data) at `truth`, whatever this solver's
    /// weighting. For a problem with constant structure (`LinearCtls`, or
    /// any `B` that does not depend on the data's noise) this is the bound
    /// on unbiased estimators of `X` with the noise-free data as nuisance
    /// parameters; the CTLS estimate's covariance tends to it as the noise
    /// shrinks. The yardstick of every example in `examples/`.
    pub fn cramer_rao_bound<P: CtlsProblem + ?Sized>(
        &self,
        noise_free: &P,
        truth: &[f64],
    ) -> Result<Covariance> {
        self.maximum_likelihood().covariance(noise_free, truth)
    }

    /// [`cramer_rao_bound`](Self::cramer_rao_bound) for a separable
    /// problem (its rows evaluated on the noise-free data).
    pub fn cramer_rao_bound_separable<P: SeparableProblem + ?Sized>(
        &self,
        noise_free: &P,
        truth: &[f64],
    ) -> Result<Covariance> {
        self.maximum_likelihood().covariance_separable(noise_free, truth)
    }

    /// The first-order covariance at `x` for a separable problem. For a
    /// problem whose perturbation coefficients are constant (an ordinary
    /// nonlinear measurement model) and the ML weighting this is the
    /// inverse Fisher information: at the true `x`, the Cramér–Rao bound.
    pub fn covariance_separable<P: SeparableProblem + ?Sized>(
        &self,
        problem: &P,
        x: &[f64],
    ) -> Result<Covariance> {
        check_len("point", problem.layout().len(), x.len())?;
        check_finite("point", x)?;
        validate_rows(problem, x)?;
        let ws = &mut Workspace::new();
        let covariance = if self.options.linear_solver.schur_for(problem.layout()) {
            let mut obj =
                separable_objective::<P, ArrowheadSystem>(problem, self.options.weighting, Use::Evaluate)?;
            covariance_at(&mut obj, x, self.options.weighting, None, ws)
        } else {
            let mut obj =
                separable_objective::<P, DenseSystem>(problem, self.options.weighting, Use::Evaluate)?;
            covariance_at(&mut obj, x, self.options.weighting, None, ws)
        };
        Ok(covariance?)
    }

    /// The CTLS cost `f(x)` of a separable problem under this solver's
    /// weighting.
    pub fn cost_separable<P: SeparableProblem + ?Sized>(&self, problem: &P, x: &[f64]) -> Result<f64> {
        check_len("point", problem.layout().len(), x.len())?;
        check_finite("point", x)?;
        let mut obj = separable_objective::<P, DenseSystem>(problem, self.options.weighting, Use::Evaluate)?;
        obj.cost(x).map_err(|reason| CtlsError::BadStart { reason })
    }
}

/// A row outside its layout is the problem's statement at fault, not the
/// starting point.
fn layout_error(e: CtlsError) -> CtlsError {
    match e {
        CtlsError::BadStart {
            reason: Breakdown::InvalidRow { equation },
        } => CtlsError::InvalidLayout {
            reason: format!(
                "equation {equation} touches a parameter outside the layout or the parameters of two local blocks"
            ),
        },
        other => other,
    }
}

/// The objective of a general problem, dense or sparse (built once per
/// solve: its size does not matter).
#[allow(clippy::large_enum_variant)]
pub(crate) enum General<'p, P: ?Sized> {
    Dense(DenseObjective<'p, P>),
    Sparse(SparseObjective<'p, P>),
}

/// A diagonal `W`, and `Q` when it differs from `W` (for the sandwich
/// covariance).
type DiagonalWeights = (Vec<f64>, Option<Vec<f64>>);

/// `W` and (for a non-ML weighting) `Q` as diagonals, if both are.
fn diagonal_weights<P: CtlsProblem + ?Sized>(
    problem: &P,
    weighting: Weighting,
) -> Result<Option<DiagonalWeights>> {
    let k = problem.dimensions().noise;
    let NoiseMatrix::Diagonal(q) = problem.noise_covariance() else {
        return Ok(None);
    };
    check_len("noise covariance Q", k, q.len())?;
    check_positive_diagonal("noise covariance Q", &q)?;
    Ok(match weighting {
        Weighting::MaximumLikelihood => Some((q, None)),
        Weighting::Frobenius => match problem.frobenius_gram() {
            Some(NoiseMatrix::Diagonal(g)) => {
                check_len("Frobenius Gram matrix G", k, g.len())?;
                check_positive_diagonal("Frobenius Gram matrix G", &g)?;
                Some((g.iter().map(|v| 1.0 / v).collect(), Some(q)))
            }
            _ => None,
        },
    })
}

/// The dense or the sparse objective of `problem`, as `opts.storage` and
/// the problem's structure decide.
pub(crate) fn general_objective<'p, P: CtlsProblem + ?Sized>(
    problem: &'p P,
    opts: &SolverOptions,
    purpose: Use,
) -> Result<General<'p, P>> {
    let d = problem.dimensions();
    let wanted = match opts.storage {
        Storage::Dense | Storage::Separable => false,
        Storage::Sparse => true,
        Storage::Auto | Storage::Blocks => d.equations >= Storage::SPARSE_FROM,
    };
    let pattern = if wanted {
        problem.perturbation_pattern()
    } else {
        None
    };
    let weights = match pattern {
        Some(_) => diagonal_weights(problem, opts.weighting)?,
        None => None,
    };
    match (pattern, weights) {
        (Some(pattern), Some((w, q))) => {
            if purpose == Use::Minimise && d.equations < d.parameters {
                return Err(CtlsError::NotIdentifiable {
                    equations: d.equations,
                    unknowns: d.parameters,
                });
            }
            Ok(General::Sparse(SparseObjective::new(problem, &pattern, w, q)?))
        }
        _ if opts.storage == Storage::Sparse => Err(CtlsError::InvalidOption {
            option: "storage",
            reason: "the sparse path needs a problem that states the pattern of B and a diagonal weighting",
        }),
        _ => Ok(General::Dense(dense_objective(problem, opts.weighting, purpose)?)),
    }
}

pub(crate) fn separable_objective<P: SeparableProblem + ?Sized, S: RowTarget>(
    problem: &P,
    weighting: Weighting,
    purpose: Use,
) -> Result<SeparableObjective<'_, P, S>> {
    let n = problem.equations();
    let l = problem.layout().len();
    if purpose == Use::Minimise && n < l {
        return Err(CtlsError::NotIdentifiable {
            equations: n,
            unknowns: l,
        });
    }
    let q: Vec<f64> = (0..n).map(|i| problem.noise_variance(i)).collect();
    check_positive_diagonal("noise variances", &q)?;
    match weighting {
        Weighting::MaximumLikelihood => Ok(SeparableObjective::new(problem, q, None)),
        Weighting::Frobenius => {
            let g = (0..n)
                .map(|i| problem.frobenius_gram(i))
                .collect::<Option<Vec<f64>>>()
                .ok_or(CtlsError::WeightingUnavailable {
                    weighting: weighting.name(),
                })?;
            check_positive_diagonal("Frobenius Gram diagonal", &g)?;
            Ok(SeparableObjective::new(
                problem,
                g.iter().map(|v| 1.0 / v).collect(),
                Some(q),
            ))
        }
    }
}

/// The scaling `1/dⱼ`, `dⱼ = √(GNⱼⱼ)`; unknowns the data do not touch keep
/// scale 1 so that the damping still bounds their step.
fn update_scale(gn_diag: &[f64], scale: &mut [f64]) {
    for (s, &v) in scale.iter_mut().zip(gn_diag) {
        *s = if v > 0.0 && v.is_finite() {
            1.0 / v.sqrt()
        } else {
            1.0
        };
    }
}

/// `maxⱼ |vⱼ| sⱼ`: the gradient in standard-deviation units.
fn scaled_max(v: &[f64], scale: &[f64]) -> f64 {
    v.iter()
        .zip(scale)
        .map(|(a, s)| (a * s).abs())
        .fold(0.0, f64::max)
}

/// The cosine of the angle between `a` and `b` (0 if either is zero).
fn cosine(a: &[f64], b: &[f64]) -> f64 {
    let dot: f64 = a.iter().zip(b).map(|(x, y)| x * y).sum();
    let na: f64 = a.iter().map(|x| x * x).sum::<f64>().sqrt();
    let nb: f64 = b.iter().map(|x| x * x).sum::<f64>().sqrt();
    if na > 0.0 && nb > 0.0 {
        dot / (na * nb)
    } else {
        0.0
    }
}

fn scaled_norm(v: &[f64], scale: &[f64]) -> f64 {
    v.iter()
        .zip(scale)
        .map(|(a, s)| (a / s) * (a / s))
        .sum::<f64>()
        .sqrt()
}

const DAMPING_LIMIT: f64 = 1e32;

/// Accepted steps in a row that each grow `‖x‖∞` by 10 % in nearly the
/// same direction before a far-out iterate is declared divergent: Newton
/// on a cost with an asymptote `f ≈ a + b/‖x‖²` grows `x` by a third per
/// step, so a runaway is named after a dozen steps instead of the ~80 it
/// takes to reach the divergence limit.
pub const ESCAPE_STEPS: usize = 8;

/// How far out (relative to `1 + ‖x₀‖∞`) a run of growing steps must have
/// taken the iterate before it counts as a runaway: far enough that a
/// long but legitimate approach from a poor start is not cut short.
const ESCAPE_FACTOR: f64 = 1e3;

/// Levenberg–Marquardt-safeguarded Newton iteration (Nielsen's damping
/// update) on the scaled system `(S H S + μ I) z = −S g`, `s = S z`.
pub(crate) fn minimize<O: Objective>(
    obj: &mut O,
    x0: &[f64],
    opts: &SolverOptions,
    ws: &mut Workspace,
) -> Result<Solution> {
    let n = obj.layout().len();
    check_len("starting point", n, x0.len())?;
    check_finite("starting point", x0)?;
    if let Some(t) = &opts.absolute_step_tolerance {
        check_len("absolute_step_tolerance", n, t.len())?;
    }
    let mut x = x0.to_vec();
    let mut x_trial = vec![0.0; n];
    let mut g = vec![0.0; n];
    let mut gn = vec![0.0; n];
    let mut scale = vec![1.0; n];
    let mut step = vec![0.0; n];
    // `H s`, for the predicted decrease.
    let mut hs = vec![0.0; n];
    let mut sys = O::System::for_layout(obj.layout(), ws);
    // Only for steps judged by their gradient (see below).
    let mut spare_system: Option<O::System> = None;
    let (mut g2, mut gn2) = (vec![0.0; n], vec![0.0; n]);
    // Optimistic at the start: the first, nearly undamped Newton step from a
    // reasonable start is accepted, and linearising its trial point at once
    // saves a cost pass (a rejected step wastes one linearisation instead).
    let mut last_rho = 1.0f64;
    let mut f = obj
        .linearize(&x, opts.curvature, &mut g, &mut sys, &mut gn)
        .map_err(|reason| CtlsError::BadStart { reason })?;
    let initial_cost = f;
    let linear = obj.is_linear();
    let divergence_bound = opts.divergence_limit * (1.0 + x0.iter().map(|v| v.abs()).fold(0.0, f64::max));
    // A linear problem is solved by one undamped Newton step.
    let mut mu = if linear { 0.0 } else { opts.initial_damping };
    let mut nu = 2.0;
    let (mut iterations, mut accepted, mut evaluations) = (0, 0, 1);
    let mut gnorm;
    // The ML covariance is the inverse information at the final point. When
    // a step is expected to end the iteration, its trial point is linearised
    // together with the information matrix, and the covariance takes that
    // instead of a pass of its own at the same point.
    let want_info = opts.covariance && opts.weighting == Weighting::MaximumLikelihood && !linear;
    let mut info_sys: Option<O::System> = None;
    let mut info_at_x = false;
    let x0_norm = x0.iter().map(|v| v.abs()).fold(0.0, f64::max);
    let mut last_step = vec![0.0; n];
    let mut escaping = 0usize;
    let termination = 'outer: loop {
        update_scale(&gn, &mut scale);
        gnorm = scaled_max(&g, &scale);
        let f_scale = 1.0 + f.sqrt();
        // An indefinite Hessian is shifted just enough to factor; the shift
        // is not remembered, so Newton's quadratic convergence returns as
        // soon as the Hessian is positive definite again.
        let mut shift = mu;
        while !sys.factor(&scale, shift) {
            shift = if shift > 0.0 { shift * 10.0 } else { 1e-10 };
            if shift > DAMPING_LIMIT {
                break 'outer Termination::NumericalBreakdown(Breakdown::DampingOverflow);
            }
        }
        for (s, gi) in step.iter_mut().zip(&g) {
            *s = -gi;
        }
        sys.solve_in_place(&scale, &mut step);
        let step_norm = scaled_norm(&step, &scale);
        let x_norm = scaled_norm(&x, &scale);
        // Small gradient alone is not enough: far out on an asymptote both
        // the gradient and the curvature vanish, but the next step does not.
        if gnorm <= opts.gradient_tolerance * f_scale
            && step_norm <= opts.gradient_tolerance.sqrt() * (1.0 + x_norm)
        {
            break Termination::GradientTolerance;
        }
        if iterations >= opts.max_iterations {
            break Termination::MaxIterations;
        }
        iterations += 1;
        let gs: f64 = g.iter().zip(&step).map(|(a, b)| a * b).sum();
        sys.product(&step, &mut hs);
        let shs: f64 = step.iter().zip(&hs).map(|(a, b)| a * b).sum();
        let predicted = -(gs + 0.5 * shs);
        if linear && shift == 0.0 {
            // One undamped Newton step solves a linear least-squares problem
            // exactly: its cost is the quadratic model's, and its gradient
            // g + Hs vanishes to rounding.
            for i in 0..n {
                x[i] += step[i];
            }
            gnorm = g
                .iter()
                .zip(&hs)
                .zip(&scale)
                .map(|((a, b), s)| ((a + b) * s).abs())
                .fold(0.0, f64::max);
            f = (f - predicted).max(0.0);
            accepted += 1;
            break Termination::LinearSolve;
        }
        for i in 0..n {
            x_trial[i] = x[i] + step[i];
        }
        evaluations += 1;
        // After a step the model predicted well, the next one is very likely
        // accepted too: linearise the trial point straight away instead of
        // evaluating its cost and then linearising it again.
        let mut linearized_trial = None;
        let mut trial_info = false;
        let f_trial = if last_rho > 0.75 {
            let spare = spare_system.get_or_insert_with(|| sys.like(ws));
            // (Newton's quadratic rate: from a scaled gradient within 100×
            // of √tol the next is typically below tol; on the paper's case
            // the ML refinement goes ≈ 0.9 → 3·10⁻³ → 3·10⁻¹⁰ relative.)
            let linearized = if want_info && gnorm <= 100.0 * opts.gradient_tolerance.sqrt() * f_scale {
                let info = info_sys.get_or_insert_with(|| spare.like(ws));
                trial_info = true;
                obj.linearize_with_information(&x_trial, opts.curvature, &mut g2, spare, &mut gn2, info)
            } else {
                obj.linearize(&x_trial, opts.curvature, &mut g2, spare, &mut gn2)
            };
            match linearized {
                Ok(v) => {
                    linearized_trial = Some(v);
                    v
                }
                Err(_) => f64::INFINITY,
            }
        } else {
            obj.cost(&x_trial).unwrap_or(f64::INFINITY)
        };
        let actual = f - f_trial;
        // Below the cost's rounding level the comparison says nothing: trust
        // the quadratic model (the step is then tiny and Newton's final,
        // most accurate one).
        let noise = 16.0 * f64::EPSILON * f.abs().max(f_trial.abs());
        let rho = if predicted > 0.0 && predicted <= noise && actual.abs() <= noise {
            1.0
        } else if predicted > 0.0 {
            actual / predicted
        } else {
            f64::NEG_INFINITY
        };
        let small_cost = actual <= opts.cost_tolerance * f
            && predicted <= opts.cost_tolerance * f
            && step_norm <= opts.cost_tolerance.sqrt() * (1.0 + x_norm);
        let mut accept = rho > 1e-4 && f_trial.is_finite();
        if !accept && f_trial.is_finite() && predicted > 0.0 && predicted <= 1e-6 * (1.0 + f) {
            // The model promises almost nothing: when the residuals cancel
            // (pseudo-linear rows in m² that vanish to metres), cost
            // differences this small are rounding. Judge the step by the
            // gradient, which Newton's method drives to zero.
            if linearized_trial.is_none() {
                let spare = spare_system.get_or_insert_with(|| sys.like(ws));
                trial_info = false;
                if let Ok(v) = obj.linearize(&x_trial, opts.curvature, &mut g2, spare, &mut gn2) {
                    evaluations += 1;
                    linearized_trial = Some(v);
                }
            }
            if linearized_trial.is_some() && scaled_max(&g2, &scale) < gnorm {
                accept = true;
            }
        }
        if !accept {
            linearized_trial = None;
            // The information storage now holds the rejected point's.
            info_at_x &= !trial_info;
        }
        last_rho = if accept { rho.min(1.0) } else { 0.0 };
        if accept {
            let small_step = step_norm <= opts.step_tolerance * (x_norm + opts.step_tolerance)
                || opts
                    .absolute_step_tolerance
                    .as_ref()
                    .is_some_and(|t| step.iter().zip(t).all(|(s, t)| s.abs() <= *t));
            std::mem::swap(&mut x, &mut x_trial);
            if let (Some(v), Some(spare)) = (linearized_trial, spare_system.as_mut()) {
                std::mem::swap(&mut g, &mut g2);
                std::mem::swap(&mut gn, &mut gn2);
                std::mem::swap(&mut sys, spare);
                f = v;
                info_at_x = trial_info;
            } else {
                info_at_x = false;
                evaluations += 1;
                match obj.linearize(&x, opts.curvature, &mut g, &mut sys, &mut gn) {
                    Ok(v) => f = v,
                    Err(b) => {
                        // Keep the last point whose derivatives were usable.
                        std::mem::swap(&mut x, &mut x_trial);
                        break Termination::NumericalBreakdown(b);
                    }
                }
            }
            accepted += 1;
            let x_norm_new = x.iter().map(|v| v.abs()).fold(0.0, f64::max);
            if x_norm_new > divergence_bound {
                break Termination::Diverged;
            }
            let x_norm_old = x_trial.iter().map(|v| v.abs()).fold(0.0, f64::max);
            let along = cosine(&step, &last_step) > 0.9;
            escaping = if along && x_norm_new >= 1.1 * x_norm_old {
                escaping + 1
            } else {
                0
            };
            last_step.copy_from_slice(&step);
            if escaping >= ESCAPE_STEPS && x_norm_new > ESCAPE_FACTOR * (1.0 + x0_norm) {
                break Termination::Diverged;
            }
            // Nielsen's update, allowed to shrink tenfold after a near-perfect
            // model prediction so that Newton's local rate is reached quickly.
            mu *= 0.1f64.max(1.0 - (2.0 * rho - 1.0).powi(3));
            nu = 2.0;
            if linear {
                update_scale(&gn, &mut scale);
                gnorm = scaled_max(&g, &scale);
                break Termination::LinearSolve;
            }
            if small_step || small_cost {
                update_scale(&gn, &mut scale);
                gnorm = scaled_max(&g, &scale);
                break if small_step {
                    Termination::StepTolerance
                } else {
                    Termination::CostTolerance
                };
            }
        } else {
            // At the minimum, rounding makes every step look bad: stop when
            // no decrease above the cost tolerance is left to find.
            if small_cost {
                break Termination::CostTolerance;
            }
            mu = shift.max(1e-10) * nu;
            nu *= 2.0;
            if mu > DAMPING_LIMIT {
                break Termination::NumericalBreakdown(Breakdown::DampingOverflow);
            }
        }
    };
    let perturbation = if opts.perturbation {
        obj.perturbation(&x).unwrap_or_default()
    } else {
        Vec::new()
    };
    // The iteration's systems are given back before the covariance works
    // (a dense system is L × L), but for one it may reuse.
    let covariance = match (opts.covariance, info_sys) {
        (true, Some(info)) if info_at_x => {
            if let Some(spare) = spare_system {
                spare.recycle(ws);
            }
            sys.recycle(ws);
            info.into_covariance(None)
        }
        (true, info) => {
            if let Some(info) = info {
                info.recycle(ws);
            }
            let keep = match spare_system {
                Some(spare) => {
                    sys.recycle(ws);
                    spare
                }
                None => sys,
            };
            covariance_at(obj, &x, opts.weighting, Some(keep), ws)
        }
        (false, info) => {
            for s in [Some(sys), spare_system, info].into_iter().flatten() {
                s.recycle(ws);
            }
            Err(CovarianceError::NotRequested)
        }
    };
    Ok(Solution {
        cost: f,
        report: Report {
            termination,
            iterations,
            accepted_steps: accepted,
            evaluations,
            initial_cost,
            cost: f,
            gradient_norm: gnorm,
            damping: mu,
        },
        x,
        perturbation,
        covariance,
    })
}

/// The covariance at `x`; `spare`, a system of the objective's structure
/// that is no longer needed, is reused for the information matrix.
pub(crate) fn covariance_at<O: Objective>(
    obj: &mut O,
    x: &[f64],
    weighting: Weighting,
    spare: Option<O::System>,
    ws: &mut Workspace,
) -> std::result::Result<Covariance, CovarianceError> {
    let mut info = spare.unwrap_or_else(|| O::System::for_layout(obj.layout(), ws));
    let mut middle = match weighting {
        Weighting::MaximumLikelihood => None,
        Weighting::Frobenius => Some(info.like(ws)),
    };
    obj.information(x, &mut info, middle.as_mut())
        .map_err(|_| CovarianceError::Breakdown)?;
    info.into_covariance(middle)
}
