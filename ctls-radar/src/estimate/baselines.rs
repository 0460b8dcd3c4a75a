//! Baseline estimators the paper compares against (§4), rendered for this
//! measurement model; `docs/baselines.md` says what each one is and why it
//! is a fair rendering.

use ctls_core::{LinearWeights, SolverOptions, Weighting};

use super::Estimate;
use super::dls::dependent_ls;
use super::locate::{LocateOptions, locate};
use super::pipeline::{CoreStep, PipelineOptions, PipelinePlan, Successor};
use super::start::{InitialGuess, initial_guess, iterated_ls, ls_start};
use crate::error::{RadarError, Result};
use crate::geometry::{AzimuthBias, BiasModel, Observations, RangeBias};
use crate::identifiability;
use crate::model::DoaForm;

/// Localisation that ignores the biases (the paper's "without correction"
/// curve, after Noroozi & Sebt 2017): the default estimator run as if there
/// were no azimuth or range biases. Its covariance is the one that model
/// believes, not its real error.
pub fn ignore_biases(obs: &Observations, options: &LocateOptions) -> Result<Estimate> {
    let unbiased = obs.with_bias_model(BiasModel {
        azimuth: AzimuthBias::None,
        range: RangeBias::None,
    });
    let mut est = locate(&unbiased, options)?;
    est.state = est.state.restricted_to(obs.bias_model());
    Ok(est)
}

/// Two-step WLS in the manner of Wang & Ho (2013), adapted to this model.
///
/// Stage 1: weighted LS of the pseudo-linear equations over positions,
/// auxiliary ranges and biases, with the weights `1/(bᵢ² σᵢ²)` of the noise
/// propagation and the state-dependent coefficients (`2u − 2R − δ`, the
/// azimuth-bias column) evaluated at the current estimate, re-evaluated
/// and re-solved until the estimate stops moving (at most
/// `max_reweights` times; Ho's practice of refreshing the weights, carried
/// to convergence because the range biases make the first solve far off).
/// Stage 2: impose `R_p = ‖r_p‖` by the WLS on squared coordinates
/// (eqs. 17–22) with stage 1's covariance. No CTLS, no posterior iteration:
/// stage 1 treats the coefficient matrix as exact, which is what CTLS
/// corrects.
pub fn two_step_wls(obs: &Observations, max_reweights: usize) -> Result<Estimate> {
    identifiability::check(obs)?;
    require_pseudo_linear(obs)?;
    let weights = LinearWeights::Ctls(Weighting::MaximumLikelihood);
    let guess = initial_guess(obs, InitialGuess::default());
    let stage0 = ls_start(
        obs,
        DoaForm::Robust,
        Weighting::MaximumLikelihood,
        weights,
        &guess,
    )?;
    let solver = {
        let mut o = SolverOptions::default();
        o.max_iterations = max_reweights.max(1);
        // The proposed pipeline's tolerance: the same stopping rule.
        o.gradient_tolerance = PipelineOptions::default().solver.gradient_tolerance;
        o
    };
    let stage1 = iterated_ls(obs, stage0, weights, &solver, &mut ctls_core::Workspace::new())?;
    dependent_ls(obs, &stage1)
}

/// Dependent posterior iterative LS in the manner of Yi et al. (2016),
/// adapted to DOA/TDOA: the paper's pipeline with the CTLS step replaced
/// by iterated weighted LS (re-linearise the pseudo-linear equations,
/// re-weight, re-solve until the estimate stops moving), followed by the
/// same dependent LS and posterior bias correction. Its fixed point
/// minimises the weighted residuals with the weights held constant, so it
/// misses the part of the CTLS gradient that comes from the noise in the
/// coefficient matrix.
pub fn dependent_posterior_ils(obs: &Observations, options: &PipelineOptions) -> Result<Estimate> {
    require_pseudo_linear(obs)?;
    options.validate()?;
    let checked = identifiability::check(obs)?;
    PipelinePlan::new(&checked, options, CoreStep::IteratedLs, Successor::Nothing)?
        .run(&checked, &mut ctls_core::Workspace::new())
}

fn require_pseudo_linear(obs: &Observations) -> Result<()> {
    if identifiability::pseudo_linear_solvable(obs) {
        Ok(())
    } else {
        let (measurements, unknowns) = identifiability::pseudo_linear_counts(obs);
        Err(RadarError::TooFewMeasurements {
            measurements,
            unknowns,
            model: "pseudo-linear system",
        })
    }
}
