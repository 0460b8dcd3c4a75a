//! What every estimator returns: the estimate, its covariance, a report
//! of the stages that produced it, its warnings.

use ctls_core::{CovarianceError, Report};

use super::Covariance;
use crate::case::{Point, State};

/// A stage of an estimator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Stage {
    /// The plain LS start (the paper's step 2(1)), or a pass of the
    /// linear start.
    LsStart,
    /// CTLS by Newton on the pseudo-linear equations (step 2(2), eq. 14).
    Ctls,
    /// The dependent LS refinement (step 3, eqs. 17–22).
    DependentLs,
    /// CTLS with `R_p = ‖r_p‖` substituted (this project's alternative to
    /// the dependent LS).
    EliminateRange,
    /// An exact-model ML solve.
    MaximumLikelihood,
    /// A baseline estimator's own iteration.
    Baseline,
}

/// One solver run within an estimator.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct StageReport {
    /// Which stage.
    pub stage: Stage,
    /// Which posterior iteration (0 for stages outside the loop).
    pub pass: usize,
    /// The core solver's report.
    pub report: Report,
}

/// How an estimator ran.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct EstimateReport {
    /// Whether the stages that produced the estimate met their stopping
    /// rules (and, for the pipeline, the posterior iteration met ε₃, ε₄).
    pub converged: bool,
    /// Total solver iterations over all stages.
    pub iterations: usize,
    /// Passes of the posterior bias iteration (1 without the pipeline).
    pub passes: usize,
    /// The exact-model cost `Σ (z − h(X̂))²/σ²` at the estimate (under a
    /// robust loss, of the weighted rows): about χ² with
    /// [`Estimate::degrees_of_freedom`] when the model holds.
    pub cost: f64,
    /// Every solver run, in order.
    pub stages: Vec<StageReport>,
    /// The plan that ran, as `diagnostics.estimator` writes it
    /// (`pipeline+ml`, `ml`, `pipeline` or `paper`; empty for a single
    /// stage run on its own).
    pub estimator: &'static str,
}

impl EstimateReport {
    pub(crate) fn from_stages(
        stages: Vec<StageReport>,
        extra_converged: bool,
        passes: usize,
        cost: f64,
    ) -> Self {
        Self {
            converged: extra_converged && stages.iter().all(|s| s.report.termination.converged()),
            iterations: stages.iter().map(|s| s.report.iterations).sum(),
            passes,
            cost,
            stages,
            estimator: "",
        }
    }
}

/// An estimate of positions and biases with its first-order covariance.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct Estimate {
    /// Positions and biases.
    pub state: State,
    /// The first-order covariance (the inverse Fisher information at the
    /// estimate after the ML solve); an ambiguous target's includes the
    /// spread to its other image, and a misfit's is inflated by
    /// `cost/dof`.
    pub covariance: Result<Covariance, CovarianceError>,
    /// How it was obtained.
    pub report: EstimateReport,
    /// Targets with a second image the data cannot rule out (under
    /// [`LocateOptions::allow_ambiguous`](super::LocateOptions::allow_ambiguous), and in 3D always).
    pub ambiguities: Vec<Ambiguity>,
    /// What a user should know (an above-plane choice, a misfit, a
    /// transmitter with no range sum), one sentence each.
    pub warnings: Vec<String>,
    /// `measurements − unknowns`: the χ² degrees of freedom of the cost.
    pub degrees_of_freedom: usize,
}

/// The 99.9 % point of χ² with one degree of freedom: a mirror image whose
/// cost exceeds the estimate's by less than this cannot be rejected.
pub const MIRROR_COST_THRESHOLD: f64 = 10.83;

/// A target whose second image fits almost as well.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct Ambiguity {
    /// The target.
    pub target: usize,
    /// The other image (case frame, m).
    pub alternative: Point,
    /// The other image's cost less the reported one's, both solved on
    /// every unknown (under a robust loss, of `Σ ρ`). In 3D the reported
    /// image is the one above the sensors' plane even when the other fits
    /// marginally better; this is then clamped at 0 and the warning gives
    /// the signed value.
    pub cost_increase: f64,
}
