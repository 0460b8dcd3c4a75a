//! Maximum-likelihood refinement on the exact measurement equations.

use ctls_core::{SolverOptions, Weighting};

use super::{Estimate, EstimateReport, Stage, StageReport};
use crate::covariance::RadarCovariance;
use crate::error::{RadarError, Result};
use crate::geometry::Observations;
use crate::state::RadarState;

/// Refines `start` by safeguarded Newton (exact Hessian, or Gauss–Newton
/// if `options` asks for it) on the exact model's negative log-likelihood
/// `Σ (z − h(X))²/σ²`, over positions and biases. The covariance is the
/// inverse Fisher information at the estimate.
pub fn ml_refine(obs: &Observations, start: &RadarState, options: &SolverOptions) -> Result<Estimate> {
    let (model, x0) = super::exact_problem(obs, start);
    let unknowns = model.unknowns.clone();
    let receiver = obs.geometry().receiver;
    let solver = ctls_core::CtlsSolver::new(SolverOptions {
        weighting: Weighting::MaximumLikelihood,
        perturbation: false,
        ..options.clone()
    })?;
    let solution = solver
        .solve_separable(&model, &x0)
        .map_err(|source| RadarError::Stage {
            stage: "the ML refinement",
            source,
        })?;
    let state = unknowns.unpack(&solution.x, &receiver);
    let stages = vec![StageReport {
        stage: Stage::MaximumLikelihood,
        pass: 0,
        report: solution.report,
    }];
    Ok(Estimate {
        state,
        covariance: solution
            .covariance
            .map(|c| RadarCovariance::new(c, unknowns, None)),
        report: EstimateReport::from_stages(stages, true, 1, solution.cost),
    })
}
