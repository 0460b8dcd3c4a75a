//! Baseline estimators the paper compares against (§4), rendered for this
//! measurement model; `docs/baselines.md` says what each one is and why it
//! is a fair rendering. Each takes a regular case ([`Case::is_regular`]).

use ctls_core::{LinearWeights, SolverOptions, Weighting, Workspace};

use super::Estimate;
use super::dls::DependentLs;
use super::options::InitialGuess;
use super::options::{LocateOptions, PipelineOptions};
use super::pipeline::{CoreStep, PipelinePlan, Successor, pseudo_linear_counts};
use super::plan::locate;
use super::start::{LsStart, Rows, iterated_ls, planar_guess};
use crate::case::{AngleBias, BiasModel, Case, RangeBias};
use crate::error::{RadarError, Result};
use crate::identifiability;
use crate::model::DoaForm;
use crate::model::frame::Frame;

/// Localisation that ignores the biases (the paper's "without correction"
/// curve, after Noroozi & Sebt 2017): the default estimator run as if there
/// were no azimuth or range biases. Its covariance is the one that model
/// believes, not its real error.
pub fn ignore_biases(case: &Case, options: &LocateOptions) -> Result<Estimate> {
    let unbiased = case.with_biases(BiasModel::new(AngleBias::None, RangeBias::None))?;
    locate(&unbiased, options)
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
pub fn two_step_wls(case: &Case, max_reweights: usize) -> Result<Estimate> {
    identifiability::check(case)?;
    let frame = Frame::of(case)?;
    require_pseudo_linear(&frame)?;
    let ws = &mut Workspace::new();
    let weights = LinearWeights::Ctls(Weighting::MaximumLikelihood);
    let guess = planar_guess(&frame, InitialGuess::default());
    let stage0 = LsStart {
        form: DoaForm::Robust,
        weighting: Weighting::MaximumLikelihood,
        weights,
        linear_solver: ctls_core::LinearSolver::Auto,
        rows: Rows::All,
    }
    .run(&frame, &guess, ws)?;
    let solver = {
        let mut o = SolverOptions::default();
        o.max_iterations = max_reweights.max(1);
        // The proposed pipeline's tolerance: the same stopping rule.
        o.gradient_tolerance = PipelineOptions::default().solver.gradient_tolerance;
        o
    };
    let stage1 = iterated_ls(&frame, stage0, weights, &solver, ws)?;
    let dls = DependentLs {
        covariance: true,
        linear_solver: ctls_core::LinearSolver::Auto,
    };
    Ok(dls.run(&frame, &stage1, ws)?.finish(case, true))
}

/// Dependent posterior iterative LS in the manner of Yi et al. (2016),
/// adapted to DOA/TDOA: the paper's pipeline with the CTLS step replaced
/// by iterated weighted LS (re-linearise the pseudo-linear equations,
/// re-weight, re-solve until the estimate stops moving), followed by the
/// same dependent LS and posterior bias correction. Its fixed point
/// minimises the weighted residuals with the weights held constant, so it
/// misses the part of the CTLS gradient that comes from the noise in the
/// coefficient matrix.
pub fn dependent_posterior_ils(case: &Case, options: &PipelineOptions) -> Result<Estimate> {
    options.validate()?;
    identifiability::check(case)?;
    let frame = Frame::of(case)?;
    require_pseudo_linear(&frame)?;
    let plan = PipelinePlan::new(&frame, options, CoreStep::IteratedLs, Successor::Nothing)?;
    Ok(plan.run(case, &frame, &mut Workspace::new())?.finish(case, false))
}

fn require_pseudo_linear(frame: &Frame) -> Result<()> {
    let (measurements, unknowns) = pseudo_linear_counts(frame);
    if measurements >= unknowns {
        Ok(())
    } else {
        Err(RadarError::TooFewMeasurements {
            measurements,
            unknowns,
            model: "pseudo-linear system",
        })
    }
}
