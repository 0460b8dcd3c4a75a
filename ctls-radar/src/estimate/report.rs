//! What every estimator returns: the estimate, its covariance, and a report
//! of the stages that produced it; and the exact-model cost they are
//! judged by.

use ctls_core::{CovarianceError, Report};

use crate::covariance::RadarCovariance;
use crate::geometry::Observations;
use crate::model::exact::Exact;
use crate::state::{RadarState, TargetRange, Unknowns};

/// A stage of an estimator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Stage {
    /// The plain LS start (the paper's step 2(1)).
    LsStart,
    /// CTLS by Newton on the pseudo-linear equations (step 2(2), eq. 14).
    Ctls,
    /// The dependent LS refinement (step 3, eqs. 17–22).
    DependentLs,
    /// CTLS with `R_p = ‖r_p‖` substituted (this project's alternative to
    /// the dependent LS).
    EliminateRange,
    /// The exact-model ML refinement.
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
    /// Whether every stage met its stopping rule (and, for the pipeline,
    /// the posterior iteration met ε₃, ε₄).
    pub converged: bool,
    /// Total solver iterations over all stages.
    pub iterations: usize,
    /// Passes of the posterior bias iteration (1 for a single pass).
    pub passes: usize,
    /// The exact-model cost `Σ (z − h(X̂))²/σ²` at the estimate: about
    /// χ² with `P(M+1) − #unknowns` degrees of freedom when the model holds.
    pub cost: f64,
    /// Every solver run, in order.
    pub stages: Vec<StageReport>,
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
        }
    }
}

/// An estimate of positions and biases with its first-order covariance.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct Estimate {
    /// Positions (input frame) and biases.
    pub state: RadarState,
    /// The first-order covariance of the estimate.
    pub covariance: Result<RadarCovariance, CovarianceError>,
    /// How it was obtained.
    pub report: EstimateReport,
    /// Targets with a second image the data cannot rule out (only when
    /// [`LocateOptions::allow_ambiguous`](super::LocateOptions) lets them
    /// through; empty otherwise).
    pub ambiguities: Vec<super::Ambiguity>,
}

/// The exact measurement model of `obs` and the parameter vector of
/// `state` in it.
pub(crate) fn exact_problem<'a>(obs: &'a Observations, state: &RadarState) -> (Exact<'a>, Vec<f64>) {
    let frame = obs.frame();
    let unknowns = Unknowns::new(
        obs.target_count(),
        obs.transmitter_count(),
        obs.bias_model(),
        TargetRange::Norm,
    );
    let x = unknowns.pack(&state.restricted_to(obs.bias_model()), &frame.receiver);
    (Exact::new(frame, unknowns), x)
}

/// The exact-model cost of `state`, `Σ (z − h)²/σ²` (`∞` if it cannot be
/// evaluated, e.g. a target on the receiver).
pub fn exact_cost(obs: &Observations, state: &RadarState) -> f64 {
    if state
        .check("state", obs.target_count(), obs.transmitter_count())
        .is_err()
    {
        return f64::INFINITY;
    }
    let (model, x) = exact_problem(obs, state);
    ctls_core::CtlsSolver::new(ctls_core::SolverOptions::default())
        .and_then(|s| s.cost_separable(&model, &x))
        .unwrap_or(f64::INFINITY)
}
