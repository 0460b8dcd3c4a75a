//! The solver's configuration and what a solve returns.

use crate::covariance::{Covariance, CovarianceError};
use crate::error::{Breakdown, CtlsError, Result};
use crate::layout::ParameterLayout;
use crate::noise::Weighting;

/// Which curvature the iteration uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Curvature {
    /// The exact Hessian of the CTLS cost: quadratic convergence near the
    /// minimum. The default.
    #[default]
    Newton,
    /// The Gauss–Newton matrix `2 AᵀΣ⁻¹A` (`A = J + ∂(B E*)/∂X`): always
    /// positive semi-definite, needs only first derivatives, converges
    /// linearly on problems with a non-zero residual.
    GaussNewton,
}

/// Which linear algebra solves the Newton systems of a
/// [`SeparableProblem`](crate::SeparableProblem).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LinearSolver {
    /// The block path when the layout has at least two local blocks, the
    /// dense path otherwise.
    #[default]
    Auto,
    /// Dense Cholesky of the `L × L` system: `O(L³)` work, `O(L²)` memory.
    Dense,
    /// Eliminate the local blocks (Schur complement on the shared
    /// unknowns): `O(Σ n_b³ + n_b s²) + O(s³)` work and memory linear in the
    /// number of blocks. The covariance comes from the same factorisation.
    ///
    /// Solves given one [`Workspace`](crate::Workspace) share work: it
    /// keeps the block structure of the last four layouts and the storage
    /// of up to eight finished small systems (1 MiB each at most) for the
    /// next solve of the same sizes. Results do not depend on it.
    Schur,
}

impl LinearSolver {
    pub(crate) fn schur_for(self, layout: &ParameterLayout) -> bool {
        match self {
            Self::Auto => layout.blocks() >= 2,
            Self::Dense => false,
            Self::Schur => true,
        }
    }
}

/// How the general path ([`CtlsSolver::solve`](crate::CtlsSolver::solve))
/// stores and factors `Σ = B W Bᵀ`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Storage {
    /// Separable when the problem has a separable statement and the
    /// weighting is maximum likelihood; else by blocks when it has a
    /// statement by blocks; else sparse when the problem
    /// states the pattern of `B`
    /// ([`CtlsProblem::perturbation_pattern`](crate::CtlsProblem::perturbation_pattern)),
    /// `W` (and `Q`, for the sandwich covariance) are diagonal and there
    /// are at least [`Storage::SPARSE_FROM`] equations; dense otherwise.
    #[default]
    Auto,
    /// `B` as a dense `N × K` matrix, `Σ` factored densely: `O(N²K + N³)`
    /// work and `O(NK)` memory per evaluation.
    Dense,
    /// `B` on its pattern, `Σ` factored by sparse Cholesky: work and
    /// memory linear in `N` when `Σ` is banded. An error for a problem
    /// without a pattern or with a non-diagonal weighting.
    Sparse,
    /// The problem's separable statement
    /// ([`CtlsProblem::separable_rows`](crate::CtlsProblem::separable_rows)):
    /// `Σ` diagonal, `O(N)` work. `Auto` takes it for the
    /// maximum-likelihood weighting when the problem has one; an error
    /// for a problem without one or for another weighting.
    Separable,
    /// The problem's statement by blocks
    /// ([`CtlsProblem::coupled_blocks`](crate::CtlsProblem::coupled_blocks)):
    /// its noise couples the equations of small groups only and many
    /// unknowns are local to one group, so the normal equations are
    /// block-arrowhead (the coupled-block path,
    /// [`CtlsSolver::solve_coupled`](crate::CtlsSolver::solve_coupled)).
    /// `Auto` takes it when the problem has one and no separable
    /// statement; an error for a problem without one.
    Blocks,
}

impl Storage {
    /// Below this many equations a dense factorisation costs less than
    /// the sparse analysis.
    pub const SPARSE_FROM: usize = 24;
}

/// Configuration of [`CtlsSolver`](crate::CtlsSolver), checked once by [`CtlsSolver::new`](crate::CtlsSolver::new).
///
/// | field | default | meaning |
/// |---|---|---|
/// | `curvature` | `Newton` | exact Hessian or Gauss–Newton |
/// | `weighting` | `MaximumLikelihood` | `W = Q` or the paper's `W = G⁻¹` |
/// | `linear_solver` | `Auto` | for separable problems: Schur when there are blocks |
/// | `storage` | `Auto` | for general problems: sparse `Σ` when `B` has a pattern |
/// | `max_iterations` | 100 | Newton iterations (accepted or not) |
/// | `gradient_tolerance` | 1e-10 | stop when `maxⱼ |gⱼ|/dⱼ ≤ tol·(1 + √f)` and the next step `‖d∘s‖ ≤ √tol·(1 + ‖d∘x‖)` |
/// | `step_tolerance` | 1e-10 | stop when an accepted step has `‖d∘s‖ ≤ tol·(‖d∘x‖ + tol)` |
/// | `cost_tolerance` | 1e-12 | stop when the actual and predicted decrease are `≤ tol·f` and `‖d∘s‖ ≤ √tol·(1 + ‖d∘x‖)` |
/// | `initial_damping` | 1e-8 | Levenberg–Marquardt `μ` of the first iteration |
/// | `covariance` | true | compute the first-order covariance |
/// | `divergence_limit` | 1e10 | stop as diverged when `‖x‖∞ > limit·(1 + ‖x₀‖∞)` |
/// | `absolute_step_tolerance` | none | stop when every `|sⱼ| ≤ tolⱼ` |
/// | `perturbation` | true | compute `E*` of the solution |
///
/// `dⱼ = √(GNⱼⱼ)` are the column norms of the whitened Jacobian: the
/// scaling that makes the tests (and the damping) independent of the units
/// of the unknowns. In these units a step of 1 is about one standard
/// deviation of the estimate.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct SolverOptions {
    /// Exact Hessian or Gauss–Newton.
    pub curvature: Curvature,
    /// The weighting of the cost.
    pub weighting: Weighting,
    /// Linear algebra for separable problems.
    pub linear_solver: LinearSolver,
    /// Storage of `Σ` for general problems.
    pub storage: Storage,
    /// Iteration limit.
    pub max_iterations: usize,
    /// Scaled-gradient stopping tolerance.
    pub gradient_tolerance: f64,
    /// Relative scaled-step stopping tolerance.
    pub step_tolerance: f64,
    /// Relative cost-decrease stopping tolerance.
    pub cost_tolerance: f64,
    /// Damping of the first iteration, relative to the scaled curvature.
    pub initial_damping: f64,
    /// Whether to compute the covariance of the estimate.
    pub covariance: bool,
    /// Relative size at which the iterate is declared divergent.
    pub divergence_limit: f64,
    /// Whether to compute the optimal perturbation `E*` of the solution (one
    /// more pass over the equations).
    pub perturbation: bool,
    /// Optional componentwise rule: stop when an accepted step has
    /// `|sⱼ| ≤ tolⱼ` for every `j` (use `f64::INFINITY` for unknowns the
    /// rule ignores). The seed paper stops its Newton loop this way on the
    /// bias increments (its ε₁, ε₂).
    pub absolute_step_tolerance: Option<Vec<f64>>,
}

impl Default for SolverOptions {
    fn default() -> Self {
        Self {
            curvature: Curvature::Newton,
            weighting: Weighting::MaximumLikelihood,
            linear_solver: LinearSolver::Auto,
            storage: Storage::Auto,
            max_iterations: 100,
            gradient_tolerance: 1e-10,
            step_tolerance: 1e-10,
            cost_tolerance: 1e-12,
            initial_damping: 1e-8,
            covariance: true,
            divergence_limit: 1e10,
            absolute_step_tolerance: None,
            perturbation: true,
        }
    }
}

impl SolverOptions {
    pub(crate) fn validate(&self) -> Result<()> {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !positive(self.gradient_tolerance) {
            return Err(CtlsError::InvalidOption {
                option: "gradient_tolerance",
                reason: "must be finite and positive",
            });
        }
        if !positive(self.step_tolerance) {
            return Err(CtlsError::InvalidOption {
                option: "step_tolerance",
                reason: "must be finite and positive",
            });
        }
        if !positive(self.cost_tolerance) {
            return Err(CtlsError::InvalidOption {
                option: "cost_tolerance",
                reason: "must be finite and positive",
            });
        }
        if !(self.divergence_limit > 1.0) {
            return Err(CtlsError::InvalidOption {
                option: "divergence_limit",
                reason: "must be greater than 1",
            });
        }
        if let Some(t) = &self.absolute_step_tolerance
            && t.iter().any(|v| !(*v >= 0.0))
        {
            return Err(CtlsError::InvalidOption {
                option: "absolute_step_tolerance",
                reason: "entries must be non-negative",
            });
        }
        if !(self.initial_damping.is_finite() && self.initial_damping >= 0.0) {
            return Err(CtlsError::InvalidOption {
                option: "initial_damping",
                reason: "must be finite and non-negative",
            });
        }
        Ok(())
    }
}

/// Why the iteration stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Termination {
    /// The scaled gradient fell below `gradient_tolerance`.
    GradientTolerance,
    /// The scaled step fell below `step_tolerance`.
    StepTolerance,
    /// The cost decrease fell below `cost_tolerance`.
    CostTolerance,
    /// `max_iterations` was reached first.
    MaxIterations,
    /// The problem is linear and one exact Newton step solved it.
    LinearSolve,
    /// The iterate ran away: `‖x‖∞ > divergence_limit · (1 + ‖x₀‖∞)`, or
    /// [`ESCAPE_STEPS`](crate::ESCAPE_STEPS) accepted steps in a
    /// row each grew `‖x‖∞` by 10 % or more in nearly the same direction
    /// and took it past 1000 · (1 + ‖x₀‖∞): the cost decreases towards an
    /// asymptote, not a minimum.
    Diverged,
    /// The model could not be evaluated, or the damping overflowed; the
    /// estimate is the last good iterate.
    NumericalBreakdown(Breakdown),
}

impl Termination {
    /// Whether a stopping rule was met (rather than a limit or a failure).
    pub fn converged(&self) -> bool {
        matches!(
            self,
            Self::GradientTolerance | Self::StepTolerance | Self::CostTolerance | Self::LinearSolve
        )
    }
}

/// What happened during a solve.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct Report {
    /// Why it stopped.
    pub termination: Termination,
    /// Newton iterations (each one linear solve and one trial point).
    pub iterations: usize,
    /// Of these, the steps that were accepted.
    pub accepted_steps: usize,
    /// Cost evaluations, including the linearisations.
    pub evaluations: usize,
    /// The cost at the starting point.
    pub initial_cost: f64,
    /// The cost at the estimate.
    pub cost: f64,
    /// `maxⱼ |gⱼ|/dⱼ` at the estimate.
    pub gradient_norm: f64,
    /// The Levenberg–Marquardt damping `μ` at the end.
    pub damping: f64,
}

impl Report {
    /// The report of an iteration run outside this solver (a baseline's
    /// own loop, say): its termination, iterations (each one accepted and
    /// one evaluation) and costs; no gradient norm or damping.
    pub fn of_iteration(termination: Termination, iterations: usize, initial_cost: f64, cost: f64) -> Self {
        Self {
            termination,
            iterations,
            accepted_steps: iterations,
            evaluations: iterations,
            initial_cost,
            cost,
            gradient_norm: 0.0,
            damping: 0.0,
        }
    }
}

/// The result of a solve: the estimate, the optimal perturbation, the
/// report and the covariance.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct Solution {
    /// The estimate `X̂`.
    pub x: Vec<f64>,
    /// The optimal perturbation `E* = −W Bᵀ Σ⁻¹ r` at `X̂`: the estimated
    /// noise of the data (empty if it could not be evaluated or was not
    /// requested).
    pub perturbation: Vec<f64>,
    /// `f(X̂)`.
    pub cost: f64,
    /// Iterations and the termination reason.
    pub report: Report,
    /// The first-order covariance of `X̂`.
    pub covariance: std::result::Result<Covariance, CovarianceError>,
}
