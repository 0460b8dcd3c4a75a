//! The default estimator: the paper's pipeline, then the ML refinement,
//! with a fallback start that does not need the pseudo-linear system.

use ctls_core::{CovarianceError, SolverOptions, Workspace};

use super::ml::MlRefinement;
use super::pipeline::{CoreStep, PipelineOptions, PipelinePlan, Successor};
use super::start::{InitialGuess, initial_guess};
use super::{Estimate, EstimateReport};
use crate::error::{RadarError, Result};
use crate::geometry::Observations;
use crate::identifiability::{self, Checked};

/// Configuration of [`locate`].
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct LocateOptions {
    /// The pipeline's options.
    pub pipeline: PipelineOptions,
    /// Run the paper's pipeline. Off: the azimuth-ray start goes straight
    /// to the ML refinement. Default on.
    pub use_pipeline: bool,
    /// Refine the pipeline's result by exact-model ML. Default on.
    pub ml_refinement: bool,
    /// When the pipeline cannot run (too few equations for the
    /// pseudo-linear system), fails, does not converge, or ends at an
    /// implausible cost, also try the azimuth-ray start and keep the better
    /// result by the exact-model likelihood. Default on.
    pub fallback: bool,
    /// Gradient tolerance of the pipeline's Newton solves when the ML
    /// refinement follows. The refinement re-converges over positions and
    /// biases jointly to `pipeline.solver.gradient_tolerance`, so the
    /// pipeline need only hand it a start in the right basin and leave the
    /// local steps to the refinement, which takes them for every unknown at
    /// once on a smaller problem. The rule is the solver's relative one
    /// (`maxⱼ |gⱼ|/dⱼ ≤ tol·(1 + √f)`), so how much CTLS work it leaves
    /// depends on the size: on large cases the LS start may already meet it,
    /// and the refinement then starts from the dependent LS of the LS start.
    /// The final estimates move by less than 1e-6 of their standard
    /// deviations (the `radar_shortcuts` test checks it). `None`: the pipeline's
    /// own tolerance, which runs the CTLS step to convergence. Default
    /// `Some(0.5)`.
    pub handoff_tolerance: Option<f64>,
}

impl Default for LocateOptions {
    fn default() -> Self {
        Self {
            pipeline: PipelineOptions::default(),
            use_pipeline: true,
            ml_refinement: true,
            fallback: true,
            handoff_tolerance: Some(0.5),
        }
    }
}

/// A cost this far above the χ² degrees of freedom is not a fit: the
/// pipeline has landed in a wrong basin. (The χ² standard deviation is
/// `√(2·dof)`; ten of them is far outside noise.)
fn implausible(cost: f64, dof: usize) -> bool {
    let dof = dof.max(1) as f64;
    !(cost <= dof + 10.0 * (2.0 * dof).sqrt() + 10.0)
}

fn chain(first: &Estimate, second: Estimate) -> Estimate {
    let mut stages = first.report.stages.clone();
    stages.extend(second.report.stages);
    Estimate {
        state: second.state,
        covariance: second.covariance,
        report: EstimateReport::from_stages(
            stages,
            first.report.converged && second.report.converged,
            first.report.passes,
            second.report.cost,
        ),
    }
}

fn better(a: &Estimate, b: &Estimate) -> bool {
    match (a.report.converged, b.report.converged) {
        (true, false) => true,
        (false, true) => false,
        _ => a.report.cost <= b.report.cost,
    }
}

/// The default estimator as a plan: every choice made once from the
/// options, for one case.
struct Plan {
    /// The pipeline, when it runs (and can, on this case).
    pipeline: Option<PipelinePlan>,
    /// The ML refinement's solver options, when it runs.
    ml: Option<SolverOptions>,
    /// Whether to try the azimuth-ray start when the first estimate is
    /// missing or poor.
    fallback: bool,
    /// The pipeline options of a fallback without the ML refinement.
    fallback_pipeline: PipelineOptions,
}

impl Plan {
    fn new(checked: &Checked<'_>, options: &LocateOptions) -> Result<Self> {
        if !options.use_pipeline && !options.ml_refinement {
            return Err(crate::error::invalid(
                "estimator",
                "with the pipeline off, the ML refinement must be on",
            ));
        }
        if let Some(t) = options.handoff_tolerance
            && !(t.is_finite() && t > 0.0)
        {
            return Err(crate::error::invalid(
                "handoff_tolerance",
                "must be finite and positive",
            ));
        }
        options.pipeline.validate()?;
        // With the ML refinement after it, the pipeline's covariance would
        // be thrown away: it computes none, and hands over once the
        // refinement can finish.
        let mut pipeline = options.pipeline.clone();
        pipeline.solver.covariance &= !options.ml_refinement;
        if let (true, Some(t)) = (options.ml_refinement, options.handoff_tolerance) {
            let own = &mut pipeline.solver.gradient_tolerance;
            *own = own.max(t);
        }
        let then = if options.ml_refinement {
            Successor::MlRefinement
        } else {
            Successor::Nothing
        };
        let pipeline_plan = if options.use_pipeline && checked.pseudo_linear_solvable() {
            Some(PipelinePlan::new(checked, &pipeline, CoreStep::Ctls, then)?)
        } else {
            None
        };
        Ok(Self {
            pipeline: pipeline_plan,
            ml: options.ml_refinement.then(|| options.pipeline.solver.clone()),
            fallback: options.fallback || !options.use_pipeline,
            fallback_pipeline: PipelineOptions {
                initial_guess: InitialGuess::AzimuthRay,
                ..pipeline
            },
        })
    }

    /// Runs the plan; its solves share `ws`.
    fn run(&self, checked: &Checked<'_>, ws: &mut Workspace) -> Result<Estimate> {
        let obs = checked.observations();
        let dof = checked.degrees_of_freedom();
        let mut first_error = None;
        let mut best: Option<Estimate> = None;
        if let Some(pipeline) = &self.pipeline {
            let refined = pipeline.run(checked, ws).and_then(|est| match &self.ml {
                Some(solver) => Ok(chain(&est, MlRefinement { solver }.run(obs, &est.state, ws)?)),
                None => Ok(est),
            });
            match refined {
                Ok(est) => best = Some(est),
                Err(e) => first_error = Some(e),
            }
        }
        let needs_fallback = best
            .as_ref()
            .is_none_or(|b| !b.report.converged || implausible(b.report.cost, dof) || !b.state.is_finite());
        if self.fallback && needs_fallback {
            let guess = initial_guess(obs, InitialGuess::AzimuthRay);
            let alternative = match &self.ml {
                Some(solver) => MlRefinement { solver }.run(obs, &guess, ws),
                None => PipelinePlan::new(
                    checked,
                    &self.fallback_pipeline,
                    CoreStep::Ctls,
                    Successor::Nothing,
                )
                .and_then(|plan| plan.run(checked, ws)),
            };
            match alternative {
                Ok(alt) if best.as_ref().is_none_or(|b| better(&alt, b)) => best = Some(alt),
                Ok(_) => {}
                Err(e) => {
                    first_error.get_or_insert(e);
                }
            }
        }
        let best = match best {
            Some(b) => b,
            None => {
                return Err(first_error.unwrap_or_else(|| {
                    let (measurements, unknowns) = identifiability::pseudo_linear_counts(obs);
                    RadarError::TooFewMeasurements {
                        measurements,
                        unknowns,
                        model: "pseudo-linear system (enable the ML refinement or the fallback)",
                    }
                }));
            }
        };
        if !best.state.is_finite() {
            return Err(RadarError::DegenerateGeometry {
                reason: "no finite estimate was found".into(),
            });
        }
        if let Err(CovarianceError::Singular) = best.covariance {
            return Err(RadarError::DegenerateGeometry {
                reason: "the Fisher information is singular at the estimate: the measurements do not \
                         determine every position and bias"
                    .into(),
            });
        }
        Ok(best)
    }
}

/// The best estimate the library has: the paper's pipeline (robust DOA
/// form, ML weighting, dependent LS) followed by the exact-model ML
/// refinement, with the azimuth-ray fallback; see [`LocateOptions`].
///
/// The case is checked once ([`identifiability::check`]), the plan of
/// stages made once from the options, and then run.
///
/// Returns a typed error for cases the measurements cannot determine,
/// including a singular Fisher information at the estimate.
pub fn locate(obs: &Observations, options: &LocateOptions) -> Result<Estimate> {
    locate_in(obs, options, &mut Workspace::new())
}

/// [`locate`] with the memory of earlier solves: a caller that solves many
/// cases keeps one [`Workspace`] per thread and passes it to every call
/// (the structures and storage of a case's five solves are then built once
/// per thread, not once per case). The result does not depend on it.
pub fn locate_in(obs: &Observations, options: &LocateOptions, workspace: &mut Workspace) -> Result<Estimate> {
    let checked = identifiability::check(obs)?;
    Plan::new(&checked, options)?.run(&checked, workspace)
}
