//! The plans: which stages [`locate`] runs on a case, chosen once from the
//! options and what the case allows, then run.
//!
//! | stage | what it does |
//! |---|---|
//! | start | the paper's pipeline (a regular case, the plain loss), the azimuth rays (a regular case under `--estimator ml`), or the linear start in passes (any other case) |
//! | ML solve | Newton on the exact model from the start (IRLS under a robust loss) |
//! | fallback | when the solve is poor, the start that follows each target's rays, and the better result kept |
//! | guard | a cost above the χ² quantile of its degrees of freedom: restarts, then a warning |
//! | mirror rule | every target's reflection and sign candidates, solved on every unknown |

use ctls_core::{CovarianceError, Workspace};

use super::guard::{is_misfit, misfit_warning};
use super::mirror::{findings_to_outcome, settle_mirrors};
use super::ml::{
    Fit, coordinate_start, covariance_of, pseudo_linear_start, record, recover_spent_biases, restart,
    robust_solve, solve, start_as_estimate,
};
use super::options::InitialGuess;
use super::options::{Estimator, LocateOptions};
use super::pipeline::{PipelineEstimate, PipelinePlan, Successor, pseudo_linear_counts};
use super::start::planar_guess;
use super::{Estimate, EstimateReport, Stage, StageReport};
use crate::case::Case;
use crate::error::{RadarError, Result};
use crate::identifiability;
use crate::model::exact::Exact;
use crate::model::frame::Frame;

/// The first stage of a plan.
enum Start {
    /// The paper's pipeline on the regular view (followed by the ML solve,
    /// or alone).
    Pipeline(Box<PipelinePlan>, Frame),
    /// Each target on its measured ray (a regular case's azimuth-ray
    /// guess), then the ML solve.
    Rays(Frame),
    /// The linear start in passes (any case), then the ML solve.
    Linear,
}

/// The stages of one case, every choice made once.
struct Plan {
    start: Start,
    /// Whether the ML solve follows the start (off: the pipeline alone).
    ml: bool,
    /// The estimator's name, as `diagnostics.estimator` writes it.
    name: &'static str,
}

impl Plan {
    fn new(case: &Case, options: &LocateOptions) -> Result<Self> {
        let regular = case.is_regular() && options.loss.is_linear();
        let frame = || Frame::of(case);
        let pipeline = |then: Successor| -> Result<Option<Start>> {
            let frame = frame()?;
            let (n, l) = pseudo_linear_counts(&frame);
            if n < l {
                return Ok(None);
            }
            let mut pipeline = options.pipeline.clone();
            if then == Successor::MlRefinement {
                // With the ML solve after it, the pipeline's covariance
                // would be thrown away: it computes none, and hands over
                // once the ML solve can finish.
                pipeline.solver.covariance = false;
                if let Some(t) = options.handoff_tolerance {
                    let own = &mut pipeline.solver.gradient_tolerance;
                    *own = own.max(t);
                }
            }
            let plan = PipelinePlan::new(&frame, &pipeline, super::pipeline::CoreStep::Ctls, then)?;
            Ok(Some(Start::Pipeline(Box::new(plan), frame)))
        };
        Ok(match options.estimator {
            Estimator::Pipeline => {
                if !options.loss.is_linear() {
                    return Err(crate::error::invalid(
                        "loss",
                        "the paper's pipeline minimises the squared cost: a robust loss needs the default or \
                         the ml estimator",
                    ));
                }
                let start = pipeline(Successor::Nothing)?.ok_or_else(|| {
                    let (measurements, unknowns) =
                        frame().map(|f| pseudo_linear_counts(&f)).unwrap_or((0, 0));
                    RadarError::TooFewMeasurements {
                        measurements,
                        unknowns,
                        model: "pseudo-linear system of the CTLS step, (M + 1)P ≥ 3P + #biases",
                    }
                })?;
                let paper = options.pipeline == super::options::PipelineOptions::paper();
                Plan {
                    start,
                    ml: false,
                    name: if paper { "paper" } else { "pipeline" },
                }
            }
            Estimator::Default if regular => match pipeline(Successor::MlRefinement)? {
                Some(start) => Plan {
                    start,
                    ml: true,
                    name: "pipeline+ml",
                },
                None => Plan {
                    start: Start::Rays(frame()?),
                    ml: true,
                    name: "pipeline+ml",
                },
            },
            Estimator::Ml if regular => Plan {
                start: Start::Rays(frame()?),
                ml: true,
                name: "ml",
            },
            Estimator::Default | Estimator::Ml => Plan {
                start: Start::Linear,
                ml: true,
                name: "ml",
            },
        })
    }
}

/// Whether a solve is poor: not converged, singular, or a misfit.
fn poor(s: &Fit, dof: usize) -> bool {
    !s.report.termination.converged()
        || s.covariance.is_err()
        || is_misfit(s.cost, dof)
        || !s.x.iter().all(|v| v.is_finite())
}

/// Whether `a` is a better solve than `b`: converged first, then cheaper.
fn better(a: &Fit, b: &Fit) -> bool {
    converged_then_cheaper(
        (a.report.termination.converged(), a.cost),
        (b.report.termination.converged(), b.cost),
    )
}

/// Whether an outcome `(converged, cost)` is at least as good as another:
/// converged first, then cheaper.
fn converged_then_cheaper((a_converged, a_cost): (bool, f64), (b_converged, b_cost): (bool, f64)) -> bool {
    match (a_converged, b_converged) {
        (true, false) => true,
        (false, true) => false,
        _ => a_cost <= b_cost,
    }
}

/// Widens the position covariance of each ambiguous target listed in
/// `widen` by the second moment `w·d dᵀ` of its other image, `w = 1/(1 +
/// e^{Δ/2})` that image's likelihood share.
fn widen_ambiguous(
    covariance: &mut std::result::Result<super::Covariance, CovarianceError>,
    ambiguities: &[super::Ambiguity],
    widen: &[usize],
    positions: &[crate::case::Point],
) {
    let Ok(c) = covariance else { return };
    for a in ambiguities.iter().filter(|a| widen.contains(&a.target)) {
        let d = a.alternative - positions[a.target];
        let w = 1.0 / (1.0 + (0.5 * a.cost_increase).exp());
        c.widen_position(a.target, d * d.transpose() * w);
    }
}

/// The best estimate the library has for `case` under `options` (see
/// [`LocateOptions`] and [`Estimator`]): a start, the exact-model ML solve,
/// the goodness-of-fit guard and the mirror rule.
///
/// # Errors
/// [`RadarError::DegenerateGeometry`] naming the target when the
/// measurements present cannot fix its position, or when the Fisher
/// information at the estimate is singular;
/// [`RadarError::TooFewMeasurements`]; [`RadarError::Ambiguous`] for a 2D
/// target whose mirror image fits within
/// [`MIRROR_COST_THRESHOLD`](super::MIRROR_COST_THRESHOLD) (unless
/// `allow_ambiguous`); [`RadarError::Stage`] if the solver cannot start.
pub fn locate(case: &Case, options: &LocateOptions) -> Result<Estimate> {
    locate_in(case, options, &mut Workspace::new())
}

/// [`locate`] with the memory of earlier solves: a caller that solves many
/// cases keeps one [`Workspace`] per thread and passes it to every call.
/// The result does not depend on it.
pub fn locate_in(case: &Case, options: &LocateOptions, ws: &mut Workspace) -> Result<Estimate> {
    options.validate()?;
    identifiability::check(case)?;
    let plain = Exact::new(case);
    identifiability::check_model(&plain)?;
    let plan = Plan::new(case, options)?;
    let dof = plain.degrees_of_freedom();
    let rx = *case.receiver();
    let u = &plain.unknowns;
    let solver = &options.pipeline.solver;
    let mut stages: Vec<StageReport> = Vec::new();
    // What the pipeline contributes to the report: its convergence and
    // its passes.
    let (mut start_converged, mut passes) = (true, 1);
    let mut first_error = None;
    if let (Start::Pipeline(pipeline, frame), false) = (&plan.start, plan.ml) {
        return pipeline_with_fallback(case, &plain, pipeline, frame, options, ws);
    }
    let x0 = match &plan.start {
        Start::Pipeline(pipeline, frame) => match pipeline.run(case, frame, ws) {
            Ok(est) => {
                stages.extend(est.report.stages.iter().cloned());
                start_converged = est.report.converged;
                passes = est.report.passes;
                Some(u.pack(&est.state.to_state(case.transmitter_count()), &rx))
            }
            Err(e) => {
                first_error = Some(e);
                None
            }
        },
        Start::Rays(frame) => Some(rays(&plain, frame)),
        Start::Linear => {
            let started = pseudo_linear_start(&plain, options.ctls_step, options.loss, ws);
            if let Some((_, Some(r))) = &started {
                stages.push(StageReport {
                    stage: Stage::Ctls,
                    pass: 0,
                    report: r.clone(),
                });
            }
            started.map(|s| s.0)
        }
    };
    if let (Start::Linear, false) = (&plan.start, options.ml_refinement) {
        let x0 = x0.unwrap_or_else(|| coordinate_start(&plain, options.start_rounds));
        let mut est = start_as_estimate(&plain, &x0, stages, options)?;
        est.report.estimator = "linear";
        unseen_transmitters(case, &mut est.warnings);
        return Ok(est);
    }
    let fallback_start = |plain: &Exact<'_>| match &plan.start {
        Start::Pipeline(_, frame) | Start::Rays(frame) => rays(plain, frame),
        Start::Linear => coordinate_start(plain, options.start_rounds),
    };
    let mut weighted = None;
    let mut solution = if options.loss.is_linear() {
        let mut solution = match &x0 {
            Some(x0) => solve(&plain, x0, solver, ws),
            None => solve(&plain, &fallback_start(&plain), solver, ws),
        };
        if let Ok(s) = &solution {
            record(&mut stages, &s.report);
        }
        // The pseudo-linear equations cannot see what only the angles
        // decide (the side of a sensors' line or plane): where their start
        // fails, ends singular or in another basin, the start that follows
        // each measured ray is tried too, and the better solve kept. The
        // report is of the stages that produced the estimate: those of the
        // start it was chosen over are dropped.
        let fails = !start_converged || solution.as_ref().map_or(true, |s| poor(s, dof));
        if options.fallback && x0.is_some() && fails {
            match solve(&plain, &fallback_start(&plain), solver, ws) {
                Ok(other) => {
                    if solution.as_ref().map_or(true, |s| better(&other, s)) {
                        // The start's convergence says nothing of this one.
                        start_converged = true;
                        passes = 1;
                        stages.clear();
                        record(&mut stages, &other.report);
                        solution = Ok(other);
                    }
                }
                Err(e) => {
                    first_error.get_or_insert(e);
                }
            }
        }
        let mut s = match solution {
            Ok(s) => s,
            Err(e) => return Err(first_error.unwrap_or(e)),
        };
        // The guard: a misfit is searched further before it is reported.
        if is_misfit(s.cost, dof) {
            s = restart(&plain, s, &mut stages, options, ws)?;
        }
        s
    } else {
        let x0 = x0.unwrap_or_else(|| fallback_start(&plain));
        let (s, m) = robust_solve(&plain, x0, options, &mut stages, ws)?;
        weighted = Some(m);
        s
    };
    let model = weighted.as_ref().unwrap_or(&plain);
    let findings = settle_mirrors(model, &plain, &mut solution, &mut stages, options, true, ws)?;
    let (ambiguities, mut warnings, widen) = findings_to_outcome(
        case,
        findings,
        |p| u.position(p, &solution.x) + rx,
        options.allow_ambiguous,
    )?;
    let mut state = u.unpack(&solution.x, &rx);
    let recovered = recover_spent_biases(model, &mut state);
    let mut covariance =
        covariance_of(&solution.covariance, u, &solution.x).map(|c| c.with_recovered(recovered));
    widen_ambiguous(&mut covariance, &ambiguities, &widen, &state.positions);
    if let Err(CovarianceError::Singular) = covariance {
        return Err(RadarError::DegenerateGeometry {
            reason: "the Fisher information at the estimate is singular: the measurements present do not \
                     determine every position and bias"
                .into(),
        });
    }
    guard(
        &plain,
        &solution.x,
        solution.cost,
        dof,
        options,
        &mut covariance,
        &mut warnings,
    );
    unseen_transmitters(case, &mut warnings);
    let mut report = EstimateReport::from_stages(stages, true, passes, solution.cost);
    // Converged: the reported solve met its stopping rule, and so did the
    // pipeline it started from; the attempts it was chosen over are in
    // `stages`.
    report.converged = start_converged && solution.report.termination.converged();
    report.estimator = plan.name;
    Ok(Estimate {
        state,
        covariance,
        report,
        ambiguities,
        warnings,
        degrees_of_freedom: dof,
    })
}

/// The azimuth-ray start of a regular case in the exact model's unknowns.
fn rays(plain: &Exact<'_>, frame: &Frame) -> Vec<f64> {
    let case = plain.case();
    let guess = planar_guess(frame, InitialGuess::AzimuthRay);
    plain
        .unknowns
        .pack(&guess.to_state(case.transmitter_count()), case.receiver())
}

/// The paper's pipeline alone, and when it fails or ends poor (not
/// converged, a misfit) and the fallback is on, the pipeline again from
/// the azimuth-ray guess; the better kept (converged first, then cheaper).
fn pipeline_with_fallback(
    case: &Case,
    plain: &Exact<'_>,
    pipeline: &PipelinePlan,
    frame: &Frame,
    options: &LocateOptions,
    ws: &mut Workspace,
) -> Result<Estimate> {
    let dof = plain.degrees_of_freedom();
    let first = pipeline.run(case, frame, ws);
    let poor =
        |e: &PipelineEstimate| !e.report.converged || is_misfit(e.report.cost, dof) || !e.state.is_finite();
    let chosen = match first {
        Ok(est) if !poor(&est) || !options.fallback => est,
        first => {
            let mut again = options.pipeline.clone();
            again.initial_guess = InitialGuess::AzimuthRay;
            let other = PipelinePlan::new(frame, &again, super::pipeline::CoreStep::Ctls, Successor::Nothing)
                .and_then(|plan| plan.run(case, frame, ws));
            match (first, other) {
                (Ok(a), Ok(b)) => {
                    let b_better = converged_then_cheaper(
                        (b.report.converged, b.report.cost),
                        (a.report.converged, a.report.cost),
                    );
                    if b_better { b } else { a }
                }
                (Ok(a), Err(_)) => a,
                (Err(_), Ok(b)) => b,
                (Err(e), Err(_)) => return Err(e),
            }
        }
    };
    pipeline_alone(case, plain, chosen, options, ws)
}

/// The paper's pipeline alone: its estimate with its own covariance, the
/// mirror rule (findings only: the estimate is the pipeline's) and the
/// guard's warning.
fn pipeline_alone(
    case: &Case,
    plain: &Exact<'_>,
    est: PipelineEstimate,
    options: &LocateOptions,
    ws: &mut Workspace,
) -> Result<Estimate> {
    let mut estimate = est.finish(case, false);
    if let Err(CovarianceError::Singular) = estimate.covariance {
        return Err(RadarError::DegenerateGeometry {
            reason: "the Fisher information is singular at the estimate: the measurements do not determine \
                     every position and bias"
                .into(),
        });
    }
    let x = plain.unknowns.pack(&estimate.state, case.receiver());
    if !(estimate.report.cost.is_finite() && estimate.state.is_finite()) {
        return Err(RadarError::DegenerateGeometry {
            reason: "the estimate puts a target on the receiver or on a transmitter".into(),
        });
    }
    // The images are judged against the minimum of the estimate's basin:
    // the pipeline's estimate is not a minimum of the exact model's cost,
    // which an image's full re-fit is.
    let reference = solve(plain, &x, &options.pipeline.solver, ws)
        .ok()
        .filter(|s| s.report.termination.converged() && estimate.report.converged);
    let Some(mut solution) = reference else {
        return finish_alone(case, plain, estimate, &x, options);
    };
    let mut stages = Vec::new();
    let findings = settle_mirrors(plain, plain, &mut solution, &mut stages, options, false, ws)?;
    let (ambiguities, warnings, widen) = findings_to_outcome(
        case,
        findings,
        |p| estimate.state.positions[p],
        options.allow_ambiguous,
    )?;
    widen_ambiguous(
        &mut estimate.covariance,
        &ambiguities,
        &widen,
        &estimate.state.positions,
    );
    estimate.ambiguities = ambiguities;
    estimate.warnings = warnings;
    finish_alone(case, plain, estimate, &x, options)
}

/// The pipeline's estimate with the guard's verdict, the warnings for
/// transmitters without range sums, and its name.
fn finish_alone(
    case: &Case,
    plain: &Exact<'_>,
    mut estimate: Estimate,
    x: &[f64],
    options: &LocateOptions,
) -> Result<Estimate> {
    let dof = plain.degrees_of_freedom();
    let cost = estimate.report.cost;
    let mut warnings = std::mem::take(&mut estimate.warnings);
    guard(
        plain,
        x,
        cost,
        dof,
        options,
        &mut estimate.covariance,
        &mut warnings,
    );
    unseen_transmitters(case, &mut warnings);
    estimate.warnings = warnings;
    estimate.report.estimator = if options.pipeline == super::options::PipelineOptions::paper() {
        "paper"
    } else {
        "pipeline"
    };
    Ok(estimate)
}

/// The guard's verdict on a final cost: above the χ² quantile, a warning
/// naming the worst-fitting measurements and the covariance inflated by
/// `cost/dof`.
fn guard(
    plain: &Exact<'_>,
    x: &[f64],
    cost: f64,
    dof: usize,
    options: &LocateOptions,
    covariance: &mut std::result::Result<super::Covariance, CovarianceError>,
    warnings: &mut Vec<String>,
) {
    // A robust loss expects outliers: the fit is judged on the rows it
    // keeps (within the outlier gate), their squared cost against the χ²
    // of their count less the unknowns.
    let (cost, dof) = if options.loss.is_linear() {
        (cost, dof)
    } else {
        let kept: Vec<f64> = plain
            .whitened(x)
            .into_iter()
            .filter(|e| e.abs() <= super::ml::OUTLIER_GATE)
            .collect();
        let unknowns = plain.unknowns.len();
        (
            kept.iter().map(|e| e * e).sum::<f64>(),
            kept.len().saturating_sub(unknowns),
        )
    };
    if !is_misfit(cost, dof) {
        return;
    }
    let inflation = cost / dof.max(1) as f64;
    if let Ok(c) = covariance {
        c.inflate(inflation);
    }
    warnings.push(misfit_warning(
        cost,
        dof,
        options.loss,
        &plain.worst_rows(x, 3),
        inflation,
    ));
}

/// A warning for each transmitter that no range sum of the case uses.
fn unseen_transmitters(case: &Case, warnings: &mut Vec<String>) {
    for m in 0..case.transmitter_count() {
        if !case.transmitter_seen(m) {
            warnings.push(format!(
                "transmitters[{m}] has no range sum in the case: its range bias is not estimated"
            ));
        }
    }
}
