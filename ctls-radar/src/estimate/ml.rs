//! The exact-model ML solve: the starts that need no pseudo-linear
//! solve (each target on its measured rays, re-fitted alone), safeguarded
//! Newton with a Gauss–Newton walk for long valleys, restarts from other
//! basins, IRLS under a robust loss, and the covariance with the spent
//! angle biases recovered.

use ctls_core::{CovarianceError, CtlsError, Curvature, SolverOptions, Termination, Weighting, Workspace};
use nalgebra::Vector3;

use super::options::LocateOptions;
use super::{Covariance, Estimate, EstimateReport, SpentAngle, Stage, StageReport};
use crate::case::{Altitude, Case, Dimension, State, wrap_angle};
use crate::error::{RadarError, Result};
use crate::model::exact::{Exact, median};
use crate::model::linear::{linear_start, robust_weights};
use crate::model::unknowns::{Kind, Unknowns};
use crate::robust::Loss;

/// Candidate first positions of target `p` (relative): along its measured
/// direction, or a fan of directions where an angle is missing, each at
/// the median range where the ray meets the bistatic ellipsoids.
pub(super) fn candidates(model: &Exact<'_>, p: usize) -> Vec<Vector3<f64>> {
    use std::f64::consts::PI;
    let case = model.case();
    let t = &case.targets()[p];
    let rx = *case.receiver();
    let q: Vec<Vector3<f64>> = case.transmitters().iter().map(|q| q - rx).collect();
    let azimuths: Vec<f64> = match t.sighting().azimuth {
        Some(a) => vec![a.value],
        None => (0..8).map(|k| f64::from(k) * PI / 4.0).collect(),
    };
    let z_known = model.unknowns.z_fixed[p].or(match t.altitude {
        Some(Altitude::Exact(a)) if case.surface().is_some() => Some(model.altitude_as_z(a)),
        Some(Altitude::Measured(a)) if case.surface().is_some() => Some(model.altitude_as_z(a.value)),
        Some(Altitude::Measured(a)) => Some(a.value - rx.z),
        _ => None,
    });
    let elevations: Vec<Option<f64>> = match (case.dimension(), t.sighting().elevation) {
        (Dimension::Two, _) => vec![Some(0.0)],
        (_, Some(e)) => vec![Some(e.value)],
        // The height fixes the elevation once the range is known.
        (_, None) if z_known.is_some() => vec![None],
        // Echoes come from the sky.
        (_, None) => vec![Some(0.05), Some(0.3), Some(0.8)],
    };
    let floor = 10.0 + 0.1 * q.iter().map(|v| v.norm()).fold(0.0, f64::max);
    let mut out = Vec::new();
    let mut buf = Vec::new();
    for &az in &azimuths {
        for &el in &elevations {
            // A direction with an unknown elevation starts horizontal and is
            // lifted to the known height below.
            let e0 = el.unwrap_or(0.0);
            let e = Vector3::new(az.cos() * e0.cos(), az.sin() * e0.cos(), e0.sin());
            buf.clear();
            for (m, u) in t.sighting().bistatic_range.iter().enumerate() {
                if let Some(u) = u {
                    // ‖t e − q‖ + t = u  ⇔  t = (u² − ‖q‖²) / (2(u − qᵀe)).
                    let denom = 2.0 * (u.value - q[m].dot(&e));
                    let s = (u.value * u.value - q[m].norm_squared()) / denom;
                    if denom > 0.0 && s > 0.0 && s.is_finite() {
                        buf.push(s);
                    }
                }
            }
            let range = median(&mut buf).unwrap_or(floor).max(floor);
            let mut r = e * range;
            if el.is_none()
                && let Some(z) = z_known
            {
                let h = (range * range - z * z).max(floor * floor).sqrt();
                r = Vector3::new(az.cos() * h, az.sin() * h, z);
            }
            // On its surface where the exact altitude holds it there.
            if model.unknowns.on_surface(p) {
                r = model.unknowns.complete(p, r);
            }
            out.push(r);
        }
    }
    out
}

/// Sets every bias of `x` to the median misfit of the rows it enters,
/// positions held.
pub(super) fn update_biases(model: &Exact<'_>, x: &mut [f64]) {
    let u = &model.unknowns;
    let n = u.len();
    // The misfits of each bias, one slice of one buffer per unknown (in
    // target order, as they are met).
    let mut start = vec![0usize; n + 1];
    for p in 0..u.targets() {
        for s in model.target_rows(p) {
            if let Some(i) = model.bias_of(p, s.kind) {
                start[i + 1] += 1;
            }
        }
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
    let mut misfits = vec![0.0; start[n]];
    let mut next = start.clone();
    for p in 0..u.targets() {
        let r = u.position(p, x);
        let big_r = r.norm();
        for s in model.target_rows(p) {
            if let Some(i) = model.bias_of(p, s.kind) {
                // The residual at zero bias is the misfit the bias explains.
                misfits[next[i]] = model.residual(s, &r, big_r, 0.0);
                next[i] += 1;
            }
        }
    }
    let shared = u.layout().shared_start();
    for i in 0..n {
        let v = &mut misfits[start[i]..start[i + 1]];
        if i < shared && v.len() == 1 {
            x[i] = v[0];
        } else if let Some(m) = median(v) {
            x[i] = m;
        }
    }
}

/// Re-fits every target alone, the biases of `x` held, from its current
/// position and from its ray candidates; keeps the best fit.
pub(super) fn refit_targets(model: &Exact<'_>, x: &mut [f64], from_candidates: bool, iterations: usize) {
    let u = &model.unknowns;
    for p in 0..u.targets() {
        let here = u.position(p, x);
        let mut best = model.fit_target(p, here, x, iterations);
        if from_candidates {
            for c in candidates(model, p) {
                let fit = model.fit_target(p, c, x, iterations);
                if fit.1 < best.1 {
                    best = fit;
                }
            }
        }
        if best.1.is_finite() {
            for (k, i) in u.position_indices(p).enumerate() {
                x[i] = best.0[k];
            }
        }
    }
}

/// The pseudo-linear LS start ([`linear_start`]) from each target's ray,
/// its angle biases then set to their misfits; `None` where that system is
/// too small or singular for the rows present.
pub(super) fn pseudo_linear_start(
    model: &Exact<'_>,
    ctls: bool,
    loss: Loss,
    ws: &mut Workspace,
) -> Option<(Vec<f64>, Option<ctls_core::Report>)> {
    let u = &model.unknowns;
    let rays: Vec<Vector3<f64>> = (0..u.targets())
        .map(|p| {
            let c = candidates(model, p);
            c[c.len() / 2]
        })
        .collect();
    let ls = linear_start(model, &rays, ctls, loss, ws)?;
    let mut x = vec![0.0; u.len()];
    for (p, r) in ls.positions.iter().enumerate() {
        for (k, i) in u.position_indices(p).enumerate() {
            x[i] = r[k];
        }
    }
    update_biases(model, &mut x);
    for (m, d) in ls.range_bias.iter().enumerate() {
        if let (Some(i), Some(d)) = (u.range_bias(m), d) {
            x[i] = *d;
        }
    }
    Some((x, ls.ctls))
}

/// The block-coordinate start: each target fitted alone from its ray
/// candidates, biases set to their median misfits, repeated `rounds`
/// times (the candidates tried again in each round, against the better
/// biases).
pub(super) fn coordinate_start(model: &Exact<'_>, rounds: usize) -> Vec<f64> {
    let u = &model.unknowns;
    let mut x = vec![0.0; u.len()];
    for p in 0..u.targets() {
        let best = candidates(model, p)
            .into_iter()
            .map(|c| model.fit_target(p, c, &x, 30))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((r, _)) = best {
            for (k, i) in u.position_indices(p).enumerate() {
                x[i] = r[k];
            }
        }
    }
    update_biases(model, &mut x);
    for _ in 1..rounds.max(1) {
        refit_targets(model, &mut x, true, 20);
        update_biases(model, &mut x);
    }
    x
}

/// A solve's estimate, cost, report and covariance (what the stages pass
/// on of a [`ctls_core::Solution`]).
#[derive(Debug, Clone)]
pub(crate) struct Fit {
    pub x: Vec<f64>,
    pub cost: f64,
    pub report: ctls_core::Report,
    pub covariance: std::result::Result<ctls_core::Covariance, CovarianceError>,
}

impl From<ctls_core::Solution> for Fit {
    fn from(s: ctls_core::Solution) -> Self {
        Self {
            x: s.x,
            cost: s.cost,
            report: s.report,
            covariance: s.covariance,
        }
    }
}

/// Newton on the exact model's negative log-likelihood from `x0`.
pub(super) fn solve(
    model: &Exact<'_>,
    x0: &[f64],
    options: &SolverOptions,
    ws: &mut Workspace,
) -> Result<Fit> {
    let stage = |source| RadarError::Stage {
        stage: "the ML solve",
        source,
    };
    let mut o = options.clone();
    o.weighting = Weighting::MaximumLikelihood;
    o.perturbation = false;
    let solver = ctls_core::CtlsSolver::new(o.clone()).map_err(stage)?;
    let first = solver.solve_separable_in(model, x0, ws).map_err(stage)?;
    if first.report.termination != Termination::MaxIterations || o.curvature == Curvature::GaussNewton {
        return Ok(first.into());
    }
    // A long curved valley (a barely determined direction, typically many
    // measurements missing) where the damped Newton steps stay short:
    // Gauss–Newton, whose curvature is never indefinite, walks it, and
    // Newton finishes from there.
    let mut gn = o.clone();
    gn.curvature = Curvature::GaussNewton;
    let walked = ctls_core::CtlsSolver::new(gn)
        .map_err(stage)?
        .solve_separable_in(model, &first.x, ws)
        .map_err(stage)?;
    let last = solver.solve_separable_in(model, &walked.x, ws).map_err(stage)?;
    let mut best = if last.cost <= first.cost { last } else { first };
    best.report.iterations += walked.report.iterations;
    Ok(best.into())
}

/// Adds an ML solve's report to the stages run.
pub(super) fn record(stages: &mut Vec<StageReport>, report: &ctls_core::Report) {
    stages.push(StageReport {
        stage: Stage::MaximumLikelihood,
        pass: stages.len(),
        report: report.clone(),
    });
}

/// Solves again from other starts while the cost is implausible (another
/// basin): every target re-fitted from its ray candidates against the
/// solve's biases; then the target that fits worst, reflected through the
/// sensors' plane with the biases free to follow (a target that crossed
/// the plane drags the biases with it, so that alone it no longer fits
/// better on the right side). The best solve is kept; at most four more.
pub(super) fn restart(
    model: &Exact<'_>,
    mut best: Fit,
    stages: &mut Vec<StageReport>,
    options: &LocateOptions,
    ws: &mut Workspace,
) -> Result<Fit> {
    let u = &model.unknowns;
    let dof = model.degrees_of_freedom();
    let plane = crate::model::sensors::sensors_plane(model.case());
    let rx = *model.case().receiver();
    let mut tried = Vec::new();
    for attempt in 0..4 {
        if !super::guard::is_misfit(best.cost, dof) {
            break;
        }
        let mut x = best.x.clone();
        if attempt == 0 {
            refit_targets(model, &mut x, true, 30);
            update_biases(model, &mut x);
            refit_targets(model, &mut x, false, 30);
        } else {
            // The worst-fitting target not yet tried, per row.
            let worst = (0..u.targets())
                .filter(|p| !tried.contains(p))
                .map(|p| {
                    let rows = model.target_rows(p).len().max(1) as f64;
                    (model.target_cost(p, &u.position(p, &x), &x) / rows, p)
                })
                .max_by(|a, b| a.0.total_cmp(&b.0));
            let Some((_, p)) = worst else { break };
            tried.push(p);
            let (r, _) = crate::model::sensors::reflect(&u.position(p, &x), &rx, plane);
            for (k, i) in u.position_indices(p).enumerate() {
                x[i] = r[k];
            }
        }
        let trial = solve(model, &x, &options.pipeline.solver, ws)?;
        record(stages, &trial.report);
        if trial.cost < best.cost {
            best = trial;
        }
    }
    Ok(best)
}

/// A row whose whitened residual exceeds this is set aside before IRLS
/// under a robust loss (in 100 Gaussian rows a residual beyond 5σ turns up
/// once in 17 000 cases).
pub(super) const OUTLIER_GATE: f64 = 5.0;
/// The weight of a row set aside: its variance grows by 10¹², so that it
/// no longer pulls, while the problem keeps its shape.
const SET_ASIDE: f64 = 1e-12;

/// IRLS rounds at most; each is a warm-started Newton solve.
const IRLS_ROUNDS: usize = 30;

/// Minimises the robust cost `Σ ρ(e)` from `x0` by iteratively
/// reweighted least squares (module docs of `robust`): returns the last
/// solve and the weighted model it solved.
pub(super) fn irls<'a>(
    model: &Exact<'a>,
    x0: &[f64],
    options: &LocateOptions,
    stages: &mut Vec<StageReport>,
    ws: &mut Workspace,
) -> Result<(Fit, Exact<'a>)> {
    let loss = options.loss;
    // Between reweightings one Newton step, with no covariance: the
    // weights and the step converge together; the last weights get a full
    // solve.
    let mut step = options.pipeline.solver.clone();
    step.weighting = Weighting::MaximumLikelihood;
    step.perturbation = false;
    step.covariance = false;
    step.max_iterations = 1;
    let stepper = ctls_core::CtlsSolver::new(step).map_err(|source| RadarError::Stage {
        stage: "the ML solve",
        source,
    })?;
    let mut weights = robust_weights(model, x0, loss);
    let mut x = x0.to_vec();
    let mut iterations = 0;
    let mut weighted = model.clone();
    for _ in 0..IRLS_ROUNDS {
        weighted.reweigh(model, &weights);
        if let Ok(s) = stepper.solve_separable_in(&weighted, &x, ws)
            && s.x.iter().all(|v| v.is_finite())
        {
            iterations += s.report.iterations;
            x = s.x;
        }
        let next = robust_weights(model, &x, loss);
        let change = next
            .iter()
            .zip(&weights)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        weights = next;
        // A weight that moves by less than 1 % moves the estimate by less
        // than a hundredth of that row's share of it.
        if change < 1e-2 {
            break;
        }
    }
    weighted.reweigh(model, &weights);
    let mut solution = solve(&weighted, &x, &options.pipeline.solver, ws)?;
    solution.report.iterations += iterations;
    record(stages, &solution.report);
    Ok((solution, weighted))
}

/// The covariance from a solution, or the error a singular one means.
pub(crate) fn covariance_of(
    solution: &std::result::Result<ctls_core::Covariance, CovarianceError>,
    unknowns: &Unknowns,
    x: &[f64],
) -> std::result::Result<Covariance, CovarianceError> {
    solution
        .clone()
        .map(|inner| Covariance::new(inner, unknowns.clone()).with_slopes(surface_slopes(unknowns, x)))
}

/// Per target on a surface of constant ellipsoid height, its slopes at `x`.
pub(crate) fn surface_slopes(u: &Unknowns, x: &[f64]) -> Vec<Option<[f64; 2]>> {
    (0..u.targets())
        .map(|p| u.surface_in(p, x).map(|s| s.grad))
        .collect()
}

/// The spent angle biases of `state` recovered from its positions —
/// `Δ = measured − model`, which zeroes their rows — and, per target, the
/// angle variances and gradients their variances need.
pub(crate) fn recover_spent_biases(model: &Exact<'_>, state: &mut State) -> Vec<[Option<SpentAngle>; 2]> {
    let case = model.case();
    let u = &model.unknowns;
    let rx = *case.receiver();
    (0..u.targets())
        .map(|p| {
            let t = &case.targets()[p];
            let r = state.positions[p] - rx;
            let (x, y, z) = (r.x, r.y, r.z);
            let s2 = x * x + y * y;
            let (s, r2) = (s2.sqrt(), s2 + z * z);
            let mut out = [None, None];
            if let Some(a) = t.sighting().azimuth.filter(|_| u.spent(p, Kind::Azimuth)) {
                state.azimuth_bias[p] = wrap_angle(wrap_angle(a.value) - y.atan2(x));
                out[0] = Some((a.std * a.std, Vector3::new(-y / s2, x / s2, 0.0)));
            }
            if let Some(e) = t.sighting().elevation.filter(|_| u.spent(p, Kind::Elevation)) {
                state.elevation_bias[p] = wrap_angle(e.value - z.atan2(s));
                let g = Vector3::new(-z * x / (s * r2), -z * y / (s * r2), s / r2);
                out[1] = Some((e.std * e.std, g));
            }
            out
        })
        .collect()
}

/// The start itself as the estimate: its exact-model cost and covariance.
pub(super) fn start_as_estimate(
    model: &Exact<'_>,
    x: &[f64],
    stages: Vec<StageReport>,
    options: &LocateOptions,
) -> Result<Estimate> {
    let stage = |source| RadarError::Stage {
        stage: "the start's covariance",
        source,
    };
    let solver = ctls_core::CtlsSolver::new(options.pipeline.solver.clone()).map_err(stage)?;
    let cost = solver.cost_separable(model, x).map_err(stage)?;
    let inner = solver.covariance_separable(model, x).map_err(|e| match e {
        CtlsError::Covariance(c) => c,
        _ => CovarianceError::Singular,
    });
    let mut report = EstimateReport::from_stages(stages, true, 1, cost);
    report.converged = report.stages.iter().all(|s| s.report.termination.converged());
    Ok(estimate_at(model, x, &inner, report))
}

/// Newton on the exact model's negative log-likelihood `Σ (z − h(X))²/σ²`
/// from `start`, nothing else (no start of its own, no restarts, no mirror
/// rule): the minimum of the basin `start` is in, over positions and
/// biases, with the inverse Fisher information there as its covariance.
/// What [`locate`](super::locate) returns is judged against it (is it the
/// minimum the truth's basin holds?).
///
/// An angle that is the only one its bias enters (a per-target bias) is
/// spent on it: at the minimum the bias zeroes its residual, and the
/// positions and the other biases minimise the remaining terms alone (the
/// Schur complement of the bias block is the other rows' information:
/// docs/radar.md §6). The solve leaves such angles and biases out and
/// recovers them, with their variances, from the positions.
///
/// # Errors
/// A start that does not fit the case, too few measurements, a solve that
/// cannot start.
pub fn ml_refine(case: &Case, start: &State, options: &SolverOptions) -> Result<Estimate> {
    start.check(case)?;
    let model = Exact::new(case);
    crate::identifiability::check_model(&model)?;
    let u = &model.unknowns;
    let rx = *case.receiver();
    let solution = solve(&model, &u.pack(start, &rx), options, &mut Workspace::new())?;
    Ok(solution_estimate(&model, solution, vec![]))
}

/// The estimate of a solve of `model` (its stages before it in `stages`).
pub(crate) fn solution_estimate(model: &Exact<'_>, solution: Fit, mut stages: Vec<StageReport>) -> Estimate {
    if stages.is_empty() {
        stages.push(StageReport {
            stage: Stage::MaximumLikelihood,
            pass: 0,
            report: solution.report.clone(),
        });
    }
    let mut report = EstimateReport::from_stages(stages, true, 1, solution.cost);
    report.converged = solution.report.termination.converged();
    estimate_at(model, &solution.x, &solution.covariance, report)
}

/// The estimate at `x` of `model`: its state with the spent angles'
/// biases recovered, the covariance (`inner`, the solver's) with their
/// variances, and `report`.
fn estimate_at(
    model: &Exact<'_>,
    x: &[f64],
    inner: &std::result::Result<ctls_core::Covariance, CovarianceError>,
    report: EstimateReport,
) -> Estimate {
    let u = &model.unknowns;
    let mut state = u.unpack(x, model.case().receiver());
    let recovered = recover_spent_biases(model, &mut state);
    let covariance = covariance_of(inner, u, x).map(|c| c.with_recovered(recovered));
    Estimate {
        state,
        covariance,
        report,
        ambiguities: Vec::new(),
        warnings: Vec::new(),
        degrees_of_freedom: model.degrees_of_freedom(),
    }
}

/// The exact-model cost of `state`, `Σ (z − h)²/σ²` over the measurements
/// present (`∞` if it cannot be evaluated, e.g. a target on the receiver).
pub fn exact_cost(case: &Case, state: &State) -> f64 {
    if state.check(case).is_err() {
        return f64::INFINITY;
    }
    // Every row: an angle spent on its own bias has a residual wherever
    // the state is not the ML minimum.
    let model = Exact::with_spent_rows(case);
    let x = model.unknowns.pack(state, case.receiver());
    ctls_core::CtlsSolver::new(SolverOptions::default())
        .and_then(|s| s.cost_separable(&model, &x))
        .unwrap_or(f64::INFINITY)
}

/// The robust solve from `x0`: IRLS on the exact model under the robust
/// loss. Outliers of thousands of σ can drag the start into another basin,
/// where IRLS stays; so while a row's whitened residual exceeds
/// [`OUTLIER_GATE`], the worst row is set aside and the rest solved again,
/// from where it was and afresh (a forward search: at a dragged solve the
/// outlier's own residual is still the largest); the basin rules of the
/// plain loss then apply to the rows kept, and IRLS runs on every row from
/// there. Returns the last solve and the weighted model it solved.
pub(super) fn robust_solve<'a>(
    plain: &Exact<'a>,
    x0: Vec<f64>,
    options: &LocateOptions,
    stages: &mut Vec<StageReport>,
    ws: &mut Workspace,
) -> Result<(Fit, Exact<'a>)> {
    let model = plain;
    let case = plain.case();
    let u = &plain.unknowns;
    let (n, l) = (ctls_core::SeparableProblem::equations(plain), u.len());
    let (mut s, mut m) = irls(plain, &x0, options, stages, ws)?;
    if plain.whitened(&s.x).iter().any(|v| !(v.abs() <= OUTLIER_GATE)) {
        let mut solution = s;
        let mut keep = vec![1.0; n];
        let mut pruned = plain.clone();
        let mut kept = n;
        while kept > l {
            let e = plain.whitened(&solution.x);
            let worst = (0..n)
                .filter(|&i| keep[i] > SET_ASIDE)
                .max_by(|&a, &b| e[a].abs().total_cmp(&e[b].abs()));
            let Some(i) = worst.filter(|&i| e[i].abs() > OUTLIER_GATE) else {
                break;
            };
            keep[i] = SET_ASIDE;
            kept -= 1;
            pruned.reweigh(plain, &keep);
            solution = solve(&pruned, &solution.x, &options.pipeline.solver, ws)?;
            record(stages, &solution.report);
            if let Some((x0, _)) = pseudo_linear_start(&pruned, false, Loss::Linear, ws) {
                let fresh = solve(&pruned, &x0, &options.pipeline.solver, ws)?;
                record(stages, &fresh.report);
                if fresh.cost < solution.cost {
                    solution = fresh;
                }
            }
        }
        if super::guard::is_misfit(solution.cost, kept - l) {
            solution = restart(&pruned, solution, stages, options, ws)?;
        }
        (s, m) = irls(plain, &solution.x, options, stages, ws)?;
    }
    // A target the search left with too few good rows may fit what is
    // left far from where it is: with the biases now held from the
    // others, each target with a row beyond the gate is fitted again
    // under the robust cost from its measured rays and its reflection,
    // and IRLS runs once more if one fits better.
    let plane = crate::model::sensors::sensors_plane(case);
    let rx = *case.receiver();
    let mut x = s.x.clone();
    let mut moved = false;
    let e = plain.whitened(&x);
    for p in 0..u.targets() {
        let rows = plain.row_start(p)..plain.row_start(p) + plain.target_rows(p).len();
        let suspect = e[rows].iter().any(|v| !(v.abs() <= OUTLIER_GATE));
        if !suspect || u.position_count(p) == 0 || case.targets()[p].reference.is_some() {
            continue;
        }
        let r = u.position(p, &x);
        let here = plain.target_robust_cost(p, &r, &x, options.loss);
        let mut starts = candidates(model, p);
        starts.push(crate::model::sensors::reflect(&r, &rx, plane).0);
        // Huber on the linear equations: a convex problem, one minimum.
        starts.extend(plain.linear_target_start(p, &x, Loss::Huber(1.5)));
        starts.extend(plain.minimal_sets_start(p, &x, options.loss).map(|(r, _)| r));
        let best = starts
            .into_iter()
            .flat_map(|c| {
                [
                    plain.fit_target_robust(p, c, &x, options.loss),
                    plain.fit_target_search(p, c, &x, OUTLIER_GATE, options.loss),
                ]
            })
            .min_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((other, cost)) = best
            && cost < here - 1e-6 * (1.0 + here)
        {
            for (k, i) in u.position_indices(p).enumerate() {
                x[i] = other[k];
            }
            moved = true;
        }
    }
    if moved {
        (s, m) = irls(plain, &x, options, stages, ws)?;
    }
    Ok((s, m))
}
