//! Maximum-likelihood refinement on the exact measurement equations.

use ctls_core::{SolverOptions, Weighting, Workspace};

use super::{Estimate, EstimateReport, Stage, StageReport};
use crate::covariance::{RadarCovariance, RecoveredAzimuth};
use crate::error::{RadarError, Result};
use crate::geometry::{AzimuthBias, Observations, wrap_angle};
use crate::model::exact::Exact;
use crate::state::{RadarState, TargetRange, Unknowns};

/// Refines `start` by safeguarded Newton (exact Hessian, or Gauss–Newton
/// if `options` asks for it) on the exact model's negative log-likelihood
/// `Σ (z − h(X))²/σ²`, over positions and biases. The covariance is the
/// inverse Fisher information at the estimate.
///
/// Under per-target azimuth biases each azimuth is the only equation of its
/// bias: at the minimum `Δθ_p = θ_p − φ(r̂_p)` zeroes its residual, and the
/// positions and range biases minimise the range-sum terms alone (the
/// Schur complement of the bias block of the Fisher information is the
/// range sums' information: docs/radar.md §6). The refinement then solves
/// that smaller problem (two unknowns per target instead of three, `M`
/// rows per target instead of `M + 1`) and recovers the azimuth biases and
/// their variances from the positions: the same minimum and covariance.
pub fn ml_refine(obs: &Observations, start: &RadarState, options: &SolverOptions) -> Result<Estimate> {
    MlRefinement { solver: options }.run(obs, start, &mut Workspace::new())
}

/// The ML refinement as a stage of a plan.
#[derive(Debug, Clone, Copy)]
pub(crate) struct MlRefinement<'a> {
    pub solver: &'a SolverOptions,
}

impl MlRefinement<'_> {
    pub(crate) fn run(&self, obs: &Observations, start: &RadarState, ws: &mut Workspace) -> Result<Estimate> {
        start.check("start", obs.target_count(), obs.transmitter_count())?;
        if obs.bias_model().azimuth == AzimuthBias::PerTarget {
            ml_refine_recovering_azimuth(obs, start, self.solver, ws)
        } else {
            ml_refine_full(obs, start, self.solver, ws)
        }
    }
}

/// [`ml_refine`] on every equation and unknown.
fn ml_refine_full(
    obs: &Observations,
    start: &RadarState,
    options: &SolverOptions,
    ws: &mut Workspace,
) -> Result<Estimate> {
    let (model, x0) = super::exact_problem(obs, start);
    let unknowns = model.unknowns.clone();
    let solution = solve(&model, &x0, options, ws)?;
    let state = unknowns.unpack(&solution.x, &obs.geometry().receiver);
    Ok(Estimate {
        state,
        covariance: solution
            .covariance
            .map(|c| RadarCovariance::new(c, unknowns, None)),
        report: report(solution.report, solution.cost),
        ambiguities: Vec::new(),
    })
}

/// Newton on the exact model's negative log-likelihood.
fn solve(
    model: &Exact<'_>,
    x0: &[f64],
    options: &SolverOptions,
    ws: &mut Workspace,
) -> Result<ctls_core::Solution> {
    let solver = ctls_core::CtlsSolver::new({
        let mut o = options.clone();
        o.weighting = Weighting::MaximumLikelihood;
        o.perturbation = false;
        o
    })
    .map_err(|source| RadarError::Stage {
        stage: "the ML refinement",
        source,
    })?;
    solver
        .solve_separable_in(model, x0, ws)
        .map_err(|source| RadarError::Stage {
            stage: "the ML refinement",
            source,
        })
}

/// The report of a refinement: one stage.
fn report(solver_report: ctls_core::Report, cost: f64) -> EstimateReport {
    let stages = vec![StageReport {
        stage: Stage::MaximumLikelihood,
        pass: 0,
        report: solver_report,
    }];
    EstimateReport::from_stages(stages, true, 1, cost)
}

/// [`ml_refine`] under per-target azimuth biases: the range sums' ML over
/// positions and range biases, then `Δθ_p = θ_p − φ(r̂_p)`.
fn ml_refine_recovering_azimuth(
    obs: &Observations,
    start: &RadarState,
    options: &SolverOptions,
    ws: &mut Workspace,
) -> Result<Estimate> {
    let frame = obs.frame();
    let unknowns = Unknowns::without_azimuth_rows(
        obs.target_count(),
        obs.transmitter_count(),
        obs.bias_model(),
        TargetRange::Norm,
    );
    let x0 = unknowns.pack(&start.restricted_to(unknowns.model), &frame.receiver);
    let model = Exact::new(frame, unknowns.clone());
    let solution = solve(&model, &x0, options, ws)?;
    let mut state = unknowns.unpack(&solution.x, &frame.receiver);
    let mut bearing_gradient = Vec::with_capacity(obs.target_count());
    state.azimuth_bias = (0..obs.target_count())
        .map(|p| {
            let (x, y) = (solution.x[unknowns.x(p)], solution.x[unknowns.y(p)]);
            let r2 = x * x + y * y;
            bearing_gradient.push([-y / r2, x / r2]);
            wrap_angle(frame.theta[p] - y.atan2(x))
        })
        .collect();
    let recovered = RecoveredAzimuth {
        var_theta: frame.var_theta,
        bearing_gradient,
    };
    Ok(Estimate {
        state,
        covariance: solution
            .covariance
            .map(|c| RadarCovariance::with_recovered_azimuth(c, unknowns, recovered)),
        // The azimuth terms of the likelihood vanish at the minimum.
        report: report(solution.report, solution.cost),
        ambiguities: Vec::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::NoiseLevels;
    use crate::simulate::Scenario;

    /// The reduced refinement against the full one, from the same start:
    /// the same minimum and the same covariance, to the solvers' tolerance.
    #[test]
    fn recovering_the_azimuth_biases_changes_nothing() {
        let options = {
            let mut o = SolverOptions::default();
            o.gradient_tolerance = 1e-10;
            o
        };
        for sigma in [0.03, 30.0, 300.0] {
            let sc = Scenario::paper().with_noise(NoiseLevels {
                azimuth_std: 0.02,
                bistatic_range_std: sigma,
            });
            for seed in 1..=5 {
                let obs = sc.observe(seed).expect("valid scenario");
                let start = crate::estimate::initial_guess(&obs, crate::estimate::InitialGuess::AzimuthRay);
                let reduced = ml_refine(&obs, &start, &options).expect("solvable");
                let full = ml_refine_full(&obs, &start, &options, &mut Workspace::new()).expect("solvable");
                assert!(reduced.report.converged && full.report.converged);
                assert!((reduced.report.cost - full.report.cost).abs() <= 1e-8 * (1.0 + full.report.cost));
                let (cr, cf) = (
                    reduced.covariance.as_ref().expect("identifiable"),
                    full.covariance.as_ref().expect("identifiable"),
                );
                for p in 0..obs.target_count() {
                    let sd = cf.position_rms(p);
                    let d = (reduced.state.positions[p] - full.state.positions[p]).norm();
                    assert!(
                        d <= 1e-6 * sd,
                        "σ_u {sigma} seed {seed} target {p}: moved {d:.3e}, σ {sd:.3e}"
                    );
                    let da = reduced.state.azimuth_bias[p] - full.state.azimuth_bias[p];
                    assert!(
                        da.abs() <= 1e-6 * cf.azimuth_bias_std(p),
                        "azimuth bias {p}: {da:.3e}"
                    );
                    let (pr, pf) = (cr.position(p), cf.position(p));
                    assert!((pr - pf).norm() <= 1e-8 * pf.norm(), "position covariance {p}");
                    let (ar, af) = (cr.azimuth_bias_std(p), cf.azimuth_bias_std(p));
                    assert!((ar - af).abs() <= 1e-8 * af, "azimuth bias std {p}: {ar} vs {af}");
                }
                for m in 0..obs.transmitter_count() {
                    let (rr, rf) = (cr.range_bias_std(m), cf.range_bias_std(m));
                    assert!((rr - rf).abs() <= 1e-8 * rf, "range bias std {m}: {rr} vs {rf}");
                    let d = reduced.state.range_bias[m] - full.state.range_bias[m];
                    assert!(d.abs() <= 1e-6 * rf, "range bias {m}: {d:.3e}");
                }
            }
        }
    }
}
