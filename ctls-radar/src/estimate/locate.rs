//! The default estimator: the paper's pipeline, then the ML refinement,
//! with a fallback start that does not need the pseudo-linear system.

use ctls_core::{CovarianceError, SolverOptions, Workspace};
use nalgebra::Matrix2;

use super::ambiguity::{
    Ambiguity, MIRROR_COST_THRESHOLD, MirrorAxis, REFLECTION_GATE, direct_cost, distinct, mirror_images,
    mirrored_state, own_azimuth_bias, reflections, target_information,
};
use super::ml::MlRefinement;
use super::pipeline::{CoreStep, PipelineOptions, PipelinePlan, Successor};
use super::start::{InitialGuess, initial_guess};
use super::{Estimate, EstimateReport};
use crate::error::{RadarError, Result};
use crate::geometry::{Observations, wrap_angle};
use crate::identifiability::{self, Checked};
use crate::state::RadarState;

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
    /// Report targets whose mirror image fits within
    /// [`MIRROR_COST_THRESHOLD`] (in [`Estimate::ambiguities`], the better
    /// image as the position and a covariance that spans both) instead of
    /// failing with [`RadarError::Ambiguous`]. Default off.
    pub allow_ambiguous: bool,
}

impl Default for LocateOptions {
    fn default() -> Self {
        Self {
            pipeline: PipelineOptions::default(),
            use_pipeline: true,
            ml_refinement: true,
            fallback: true,
            handoff_tolerance: Some(0.5),
            allow_ambiguous: false,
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
        ambiguities: second.ambiguities,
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

    /// Applies the near-ambiguity rule to an estimate (docs/radar.md §8).
    ///
    /// Candidates for a second configuration are the whole configuration
    /// mirrored with its biases re-fitted, and each target mirrored alone
    /// (the rest held, [`mirror_images`]), when they land less than
    /// [`REFLECTION_GATE`] up the cost. A target whose image fits within
    /// [`MIRROR_COST_THRESHOLD`] with the rest held is ambiguous (holding
    /// the rest can only raise the image's cost); the other candidates are
    /// refined on every unknown, a better configuration replaces the
    /// estimate, and a different one within the threshold makes its
    /// targets ambiguous. An ambiguous target is then an error, or, when
    /// `allow` is set, recorded, its covariance widened by the other
    /// image's second moment `w·d dᵀ`, `w = 1/(1 + e^{Δ/2})` the other
    /// image's likelihood share.
    fn settle_mirrors(
        &self,
        obs: &Observations,
        mut est: Estimate,
        allow: bool,
        ws: &mut Workspace,
    ) -> Result<Estimate> {
        let solver = self.ml.clone().unwrap_or_default();
        let axis = MirrorAxis::of(obs.geometry());
        let mut starts = Vec::new();
        let mirrored = mirrored_state(obs, &est.state, &axis);
        if direct_cost(obs, &mirrored) - direct_cost(obs, &est.state) < REFLECTION_GATE {
            starts.push(mirrored);
        }
        let mut candidates = reflections(obs, &est.state, position_covariance(&est), REFLECTION_GATE);
        for a in candidates
            .iter()
            .filter(|a| !(0.0..MIRROR_COST_THRESHOLD).contains(&a.cost_increase))
        {
            let mut start = est.state.clone();
            swap_image(obs, &mut start, a);
            starts.push(start);
        }
        // Other configurations, refined, with their costs.
        let mut others: Vec<(RadarState, f64)> = Vec::new();
        for start in &starts {
            let Some(alt) = MlRefinement { solver: &solver }
                .run(obs, start, ws)
                .ok()
                .filter(|r| r.state.is_finite() && r.report.cost.is_finite())
            else {
                continue;
            };
            // The same answer in the metric of either is no alternative.
            if different_targets(obs, &est, &alt.state).is_empty()
                || different_targets(obs, &alt, &est.state).is_empty()
            {
                continue;
            }
            // Without the ML refinement in the plan, the estimate is the
            // pipeline's: replaced only by an image it cannot be told from.
            let replaces = match self.ml {
                Some(_) => alt.report.cost < est.report.cost,
                None => (0.0..MIRROR_COST_THRESHOLD).contains(&(est.report.cost - alt.report.cost)),
            };
            if replaces {
                others.push((est.state.clone(), est.report.cost));
                est = chain(&est, alt);
            } else {
                others.push((alt.state, alt.report.cost));
            }
        }
        let mut images = if others.is_empty() {
            // The estimate is unchanged: the candidates within the
            // threshold are its mirror images.
            candidates.retain(|a| a.cost_increase < MIRROR_COST_THRESHOLD);
            candidates
        } else {
            mirror_images(obs, &est.state, position_covariance(&est))
        };
        // The better image first, the other recorded.
        for a in images.iter_mut().filter(|a| a.cost_increase < 0.0) {
            let here = est.state.positions[a.target];
            swap_image(obs, &mut est.state, a);
            a.position = here;
            a.cost_increase = -a.cost_increase;
        }
        for (state, cost) in &others {
            let increase = cost - est.report.cost;
            if !(0.0..MIRROR_COST_THRESHOLD).contains(&increase) {
                continue;
            }
            for p in different_targets(obs, &est, state) {
                let there = state.positions[p];
                match images.iter_mut().find(|a| a.target == p) {
                    Some(a) if a.cost_increase <= increase => {}
                    Some(a) => {
                        a.position = there;
                        a.cost_increase = increase;
                    }
                    None => images.push(Ambiguity::new(p, there, increase, axis)),
                }
            }
        }
        images.sort_by_key(|a| a.target);
        if images.is_empty() {
            return Ok(est);
        }
        if let (false, Some(a)) = (allow, images.first()) {
            return Err(RadarError::Ambiguous {
                target: a.target,
                x: a.position.x,
                y: a.position.y,
                cost_increase: a.cost_increase,
                axis_x: a.axis.point.x,
                axis_y: a.axis.point.y,
                axis_bearing: a.axis.bearing,
            });
        }
        if let Ok(c) = &mut est.covariance {
            for a in &images {
                let d = a.position - est.state.positions[a.target];
                let w = 1.0 / (1.0 + (0.5 * a.cost_increase).exp());
                c.widen_position(a.target, d * d.transpose() * w);
            }
        }
        est.ambiguities = images;
        Ok(est)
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
/// including a singular Fisher information at the estimate and a target
/// whose mirror image fits almost as well ([`mirror_images`]; see
/// [`LocateOptions::allow_ambiguous`]).
pub fn locate(obs: &Observations, options: &LocateOptions) -> Result<Estimate> {
    locate_in(obs, options, &mut Workspace::new())
}

/// [`locate`] with the memory of earlier solves: a caller that solves many
/// cases keeps one [`Workspace`] per thread and passes it to every call
/// (the structures and storage of a case's five solves are then built once
/// per thread, not once per case). The result does not depend on it.
pub fn locate_in(obs: &Observations, options: &LocateOptions, workspace: &mut Workspace) -> Result<Estimate> {
    let checked = identifiability::check(obs)?;
    let plan = Plan::new(&checked, options)?;
    let estimate = plan.run(&checked, workspace)?;
    plan.settle_mirrors(obs, estimate, options.allow_ambiguous, workspace)
}

/// The targets whose position in `other` is a different answer from the
/// estimate's.
fn different_targets(obs: &Observations, est: &Estimate, other: &RadarState) -> Vec<usize> {
    let covariance = position_covariance(est);
    (0..obs.target_count())
        .filter(|&p| {
            distinct(est.state.positions[p], other.positions[p], covariance(p), || {
                target_information(obs, &est.state, p)
            })
        })
        .collect()
}

/// The position covariances of an estimate, for [`mirror_images`].
fn position_covariance(est: &Estimate) -> impl Fn(usize) -> Option<Matrix2<f64>> + '_ {
    |p| est.covariance.as_ref().ok().map(|c| c.position(p))
}

/// Moves target `a.target` of `state` to its other image, with the
/// azimuth bias that image implies when the bias is the target's own.
fn swap_image(obs: &Observations, state: &mut RadarState, a: &Ambiguity) {
    let p = a.target;
    let old = state.positions[p];
    state.positions[p] = a.position;
    if !own_azimuth_bias(obs) {
        return;
    }
    let g = obs.geometry();
    let turn = g.azimuth(&old) - g.azimuth(&a.position);
    // Per-target: bias p; common (with one target): the one bias.
    let i = if state.azimuth_bias.len() == 1 { 0 } else { p };
    if let Some(bias) = state.azimuth_bias.get_mut(i) {
        *bias = wrap_angle(*bias + turn);
    }
}
