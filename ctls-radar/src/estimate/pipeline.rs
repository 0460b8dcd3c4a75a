//! The seed paper's whole algorithm (§3.3, steps 1–5) on a regular case:
//! LS start, CTLS, dependent LS, and the posterior bias iteration.

use ctls_core::{LinearWeights, SolverOptions, Termination, Weighting, Workspace};

use super::ctls::{CtlsEstimate, CtlsStep};
use super::dls::{DependentLs, EliminateRange};
use super::options::{PipelineOptions, Refinement};
pub(crate) use super::planar::PipelineEstimate;
use super::start::{LsStart, Rows, iterated_ls, planar_guess};
use super::{Estimate, EstimateReport, StageReport, exact_cost};
use crate::case::{AngleBias, Case};
use crate::error::{RadarError, Result};
use crate::model::DoaForm;
use crate::model::frame::{Frame, PlanarState};

/// The pseudo-linear system's counts: `P(M + 1)` equations for `3P +
/// (#azimuth biases) + (#range biases)` unknowns (the auxiliary range adds
/// one per target). Under the paper's bias model this is its condition
/// `(M + 1)P ≥ 4P + M`.
pub(crate) fn pseudo_linear_counts(frame: &Frame) -> (usize, usize) {
    let (p, m) = (frame.targets(), frame.transmitters());
    (
        p * (m + 1),
        3 * p + frame.azimuth_bias_count() + frame.range_bias_count(),
    )
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, a| m.max(a.abs()))
}

/// The seed paper's algorithm, steps 1–5: on the (corrected) measurements
/// of each pass, the LS start, CTLS by Newton and the dependent LS (or the
/// range-eliminated CTLS); the bias estimates correct the measurements
/// (eqs. 23–24) and accumulate (eqs. 25–26) until the corrections fall
/// below `(ε₃, ε₄)`.
///
/// The covariance is that of the last pass, whose biases are the residual
/// corrections; to first order it is the covariance of the accumulated
/// estimate.
///
/// # Errors
/// A case that is not regular, or not identifiable; a stage that breaks
/// down.
pub fn paper_pipeline(case: &Case, options: &PipelineOptions) -> Result<Estimate> {
    options.validate()?;
    crate::identifiability::check(case)?;
    let frame = Frame::of(case)?;
    let plan = PipelinePlan::new(&frame, options, CoreStep::Ctls, Successor::Nothing)?;
    Ok(plan.run(case, &frame, &mut Workspace::new())?.finish(case, false))
}

/// What solves the pseudo-linear system in each pass.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum CoreStep {
    /// CTLS by Newton (the paper).
    Ctls,
    /// Iterated weighted LS: re-linearise, re-weight, re-solve, until the
    /// estimate stops moving (the dependent posterior ILS baseline).
    IteratedLs,
}

/// What follows the pipeline in the plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Successor {
    /// Nothing: the pipeline's estimate is the result, with its exact-model
    /// cost.
    Nothing,
    /// The ML refinement, which re-estimates every unknown from the
    /// positions and range biases alone under per-target azimuth biases and
    /// evaluates and checks the exact-model cost itself.
    MlRefinement,
}

/// How the dependency `R_p = ‖r_p‖` is re-imposed in each pass.
#[derive(Debug, Clone, PartialEq)]
enum RefinementStep {
    DependentLs(DependentLs),
    EliminateRange(SolverOptions),
}

/// The pipeline with every choice made once: which rows, which core step,
/// which refinement, whether a covariance and the exact-model cost are
/// wanted, whether a pass may end the iteration early.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct PipelinePlan {
    options: PipelineOptions,
    core: CoreStep,
    ls_start: LsStart,
    refinement: RefinementStep,
    /// The Newton solves' options (no covariance: the CTLS step's is never
    /// used by the pipeline).
    solver: SolverOptions,
    /// Evaluate the exact-model cost at the end.
    exact_cost: bool,
    /// A pass that reached a certified minimum ends the iteration (see
    /// `PipelineOptions::skip_idempotent_passes`).
    idempotent: bool,
}

impl PipelinePlan {
    /// The plan for `frame` (whose bias model decides which rows the solves
    /// need when the ML refinement follows). `options` must be valid.
    ///
    /// Before the ML refinement with no covariance wanted, per-target
    /// azimuth biases and their rows are left out of the solves: each
    /// azimuth is the only equation of its bias, so the positions and range
    /// biases are those of the full system (docs/radar.md §6), and the
    /// biases are recovered from the positions.
    pub(crate) fn new(
        frame: &Frame,
        options: &PipelineOptions,
        core: CoreStep,
        then: Successor,
    ) -> Result<Self> {
        let (measurements, unknowns) = pseudo_linear_counts(frame);
        if measurements < unknowns {
            return Err(RadarError::TooFewMeasurements {
                measurements,
                unknowns,
                model: "pseudo-linear system of the CTLS step, (M + 1)P ≥ 3P + #biases",
            });
        }
        let model = frame.biases;
        let (np, nm) = (frame.targets(), frame.transmitters());
        let weights = options
            .ls_weights
            .unwrap_or(LinearWeights::Ctls(options.weighting));
        let mut solver = options.solver.clone();
        solver.weighting = options.weighting;
        let want_covariance = solver.covariance;
        let rows = if then == Successor::MlRefinement
            && model.azimuth == AngleBias::PerTarget
            && core == CoreStep::Ctls
            && options.refinement == Refinement::DependentLs
            && !want_covariance
        {
            Rows::WithoutAzimuth
        } else {
            Rows::All
        };
        if let Some((e1, e2)) = options.newton_bias_tolerance {
            let aux = rows.unknowns(frame);
            let mut tol = vec![f64::INFINITY; aux.len()];
            for p in 0..np {
                if let Some(i) = aux.azimuth_bias(p) {
                    tol[i] = e2;
                }
            }
            for m in 0..nm {
                if let Some(i) = aux.range_bias(m) {
                    tol[i] = e1;
                }
            }
            solver.absolute_step_tolerance = Some(tol);
        }
        solver.covariance = false;
        let refinement = match options.refinement {
            Refinement::DependentLs => RefinementStep::DependentLs(DependentLs {
                covariance: want_covariance,
                linear_solver: solver.linear_solver,
            }),
            Refinement::EliminateRange => RefinementStep::EliminateRange({
                let mut solver = solver.clone();
                solver.covariance = want_covariance;
                solver
            }),
        };
        Ok(Self {
            ls_start: LsStart {
                form: options.doa_form,
                weighting: options.weighting,
                weights,
                linear_solver: solver.linear_solver,
                rows,
            },
            idempotent: options.skip_idempotent_passes
                && options.warm_start
                && core == CoreStep::Ctls
                && options.doa_form == DoaForm::Robust
                && options.weighting == Weighting::MaximumLikelihood,
            exact_cost: then == Successor::Nothing,
            options: options.clone(),
            core,
            refinement,
            solver,
        })
    }

    /// The LS start's weights.
    fn weights(&self) -> LinearWeights {
        self.ls_start.weights
    }

    /// Runs the plan on the regular view `frame` of `case` it was made for.
    pub(crate) fn run(&self, case: &Case, frame: &Frame, ws: &mut Workspace) -> Result<PipelineEstimate> {
        let options = &self.options;
        let nm = frame.transmitters();
        // The data corrected by the biases found so far (borrowed until a
        // pass is followed by another).
        let mut current = std::borrow::Cow::Borrowed(frame);
        let mut range_bias = vec![0.0; frame.range_bias_count()];
        let mut azimuth_bias = vec![0.0; frame.azimuth_bias_count()];
        let mut stages: Vec<StageReport> = Vec::new();
        let mut converged = false;
        let mut passes = 0;
        let mut last = None;
        let mut previous: Option<(CtlsEstimate, Vec<f64>, Vec<f64>)> = None;
        for pass in 0..options.max_posterior_iterations {
            passes = pass + 1;
            let start = match previous.take() {
                Some((prev, dr, da)) if options.warm_start => {
                    // The previous CTLS minimum, seen from the corrected
                    // data: its biases less the correction just applied.
                    let mut x = prev.x.clone();
                    for m in 0..nm {
                        if let Some(i) = prev.unknowns.range_bias(m) {
                            x[i] -= dr[m];
                        }
                    }
                    // One entry per target, or one common entry: each once.
                    for (k, inc) in da.iter().enumerate() {
                        if let Some(i) = prev.unknowns.azimuth_bias(k) {
                            x[i] -= inc;
                        }
                    }
                    CtlsEstimate::new(
                        &current,
                        prev.unknowns.clone(),
                        prev.form,
                        prev.weighting,
                        x,
                        Vec::new(),
                    )
                }
                _ => {
                    let guess = planar_guess(&current, options.initial_guess);
                    self.ls_start.run(&current, &guess, ws)?
                }
            };
            let ctls = match self.core {
                CoreStep::Ctls => CtlsStep { solver: &self.solver }.run(&current, &start, ws)?,
                CoreStep::IteratedLs => iterated_ls(&current, start, self.weights(), &self.solver, ws)?,
            };
            let est = match &self.refinement {
                RefinementStep::DependentLs(dls) => dls.run(&current, &ctls, ws)?,
                RefinementStep::EliminateRange(solver) => {
                    EliminateRange { solver }.run(&current, &ctls, ws)?
                }
            };
            previous = Some((ctls, est.state.range_bias.clone(), est.state.azimuth_bias.clone()));
            stages.extend(est.report.stages.iter().cloned().map(|mut s| {
                s.pass = pass;
                s
            }));
            let (dr, da) = (&est.state.range_bias, &est.state.azimuth_bias);
            for (acc, inc) in range_bias.iter_mut().zip(dr) {
                *acc += inc;
            }
            for (acc, inc) in azimuth_bias.iter_mut().zip(da) {
                *acc += inc;
            }
            // After an equivariant pass that reached the CTLS minimum (not a
            // stalled iterate, which the next pass would carry on from) the
            // next pass would return zero corrections (see
            // `skip_idempotent_passes`).
            let at_minimum = est.report.stages.iter().all(|s| {
                matches!(
                    s.report.termination,
                    Termination::GradientTolerance | Termination::LinearSolve
                )
            });
            converged = (self.idempotent && at_minimum)
                || (max_abs(dr) <= options.posterior_tolerance.0
                    && max_abs(da) <= options.posterior_tolerance.1);
            // A pass whose own solves failed cannot be corrected by more
            // passes: report it rather than iterate on garbage.
            let pass_failed = !est.report.converged || !est.state.is_finite();
            let stop = converged || pass_failed;
            if !stop {
                current = std::borrow::Cow::Owned(current.corrected(dr, da));
            }
            last = Some(est);
            if stop {
                converged &= !pass_failed;
                break;
            }
        }
        let last =
            last.ok_or_else(|| crate::error::invalid("max_posterior_iterations", "must be at least 1"))?;
        let state = PlanarState {
            positions: last.state.positions,
            azimuth_bias,
            range_bias,
        };
        let cost = if self.exact_cost {
            exact_cost(case, &state.to_state(nm))
        } else {
            0.0
        };
        if !(cost.is_finite() && state.is_finite()) {
            return Err(RadarError::DegenerateGeometry {
                reason: "the estimate puts a target on the receiver or on a transmitter".into(),
            });
        }
        Ok(PipelineEstimate {
            state,
            covariance: last.covariance,
            report: EstimateReport::from_stages(stages, converged, passes, cost),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simulate::Scenario;

    /// Without the azimuth rows (the pipeline before the ML refinement under
    /// per-target azimuth biases) the positions and range biases are those
    /// of the full system: each azimuth only fixes its own bias.
    #[test]
    fn leaving_the_azimuth_rows_out_keeps_positions_and_range_biases() {
        let mut options = PipelineOptions::default();
        options.solver.covariance = false;
        for sigma in [0.03, 30.0, 300.0] {
            let sc = Scenario::paper().with_noise(0.02, sigma);
            let mut worst = 0.0f64;
            for seed in 1..=10 {
                let case = sc.observe(seed).expect("valid scenario");
                let frame = Frame::of(&case).expect("regular");
                let plan =
                    |then| PipelinePlan::new(&frame, &options, CoreStep::Ctls, then).expect("solvable");
                let ws = &mut Workspace::new();
                let reduced = plan(Successor::MlRefinement)
                    .run(&case, &frame, ws)
                    .expect("solvable");
                let full = plan(Successor::Nothing).run(&case, &frame, ws).expect("solvable");
                assert!(reduced.report.converged && full.report.converged);
                // Rows per target in the CTLS stage: M without, M + 1 with.
                assert!(reduced.report.stages.len() <= full.report.stages.len());
                for (a, b) in reduced.state.positions.iter().zip(&full.state.positions) {
                    // Newton stops at a 1e-8 scaled gradient (a last step of
                    // ~1e-8 σ) along different paths.
                    assert!(
                        (a - b).norm() <= 1e-7 * sigma.max(1.0),
                        "σ_u {sigma} seed {seed}: {a} vs {b}"
                    );
                }
                for (a, b) in reduced.state.range_bias.iter().zip(&full.state.range_bias) {
                    assert!(
                        (a - b).abs() <= 1e-7 * sigma.max(1.0),
                        "σ_u {sigma} seed {seed}: {a} vs {b}"
                    );
                }
                for (p, (a, b)) in reduced
                    .state
                    .azimuth_bias
                    .iter()
                    .zip(&full.state.azimuth_bias)
                    .enumerate()
                {
                    // Recovered: the exact azimuth residual of the chosen
                    // position is zero.
                    let r = reduced.state.positions[p] - frame.receiver;
                    let residual = crate::case::wrap_angle(frame.theta[p] - r.y.atan2(r.x) - a);
                    assert!(
                        residual.abs() <= 1e-12,
                        "σ_u {sigma} seed {seed} target {p}: {residual}"
                    );
                    // The paper's dependent LS estimates the bias from its
                    // linearised azimuth row instead, which lags the LS's
                    // position update: a different estimator, off by the
                    // angle that update subtends (measured at most 2e-11,
                    // 2.3e-5 and 2.2e-3 rad at the three noise levels,
                    // against σ_θ = 0.02 rad). The ML refinement after the
                    // pipeline re-estimates the biases either way; this only
                    // guards against a gross error (a wrong sign or target).
                    worst = worst.max((a - b).abs());
                    assert!(
                        (a - b).abs() <= 0.25 * frame.var_theta.sqrt(),
                        "σ_u {sigma} seed {seed} target {p}: {a} vs {b}"
                    );
                }
            }
            eprintln!("σ_u {sigma}: largest azimuth-bias difference {worst:.2e} rad");
        }
    }
}
