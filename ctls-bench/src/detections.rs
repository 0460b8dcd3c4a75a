//! Case in 3D measured: RMSE against √CRLB for every combination of
//! elevation and altitude, against the fraction of missed detections, and
//! what a 2D model costs a user who ignores the altitude.

use std::fmt::Write as _;
use std::path::Path;

use rayon::prelude::*;

use ctls_radar::ctls_core::SolverOptions;
use ctls_radar::{AltitudeMode, BiasModel, Case, LocateOptions, RadarError, Scenario, locate, ml_refine};

use crate::BoxResult;
use crate::montecarlo::Nudge;
use crate::plot::{Series, line_chart};

/// A solve is a failure when it does not converge, or ends this far above
/// the minimum a solve from the truth reaches (another basin): the
/// mirror rule's threshold.
const FAILURE_COST: f64 = ctls_radar::MIRROR_COST_THRESHOLD;

/// Pooled outcomes of seeded draws of one configuration.
#[derive(Debug, Clone, Default)]
pub struct Outcome {
    /// Draws answered at the minimum of the truth's basin.
    pub answered: usize,
    /// Draws refused (not identifiable).
    pub refused: usize,
    /// Draws not converged, or in another basin than the truth's (more
    /// than [`FAILURE_COST`] above its minimum).
    pub failed: usize,
    /// RMSE over answered draws and targets (m).
    pub rmse: f64,
    /// √(mean trace of the per-draw bound) (m).
    pub crlb_rms: f64,
    /// Horizontal and vertical RMSE (m).
    pub horizontal: f64,
    /// Vertical RMSE (m).
    pub vertical: f64,
    /// `√(mean over answered draws and targets of ‖e‖² / tr CRLB)`: the
    /// RMSE in units of the bound, each draw against its own (a pooled
    /// ratio would be one unlucky pattern's).
    pub ratio: f64,
    /// Answered targets outside the 99.9 % ellipsoid of their reported
    /// covariance: a precision claimed that the data do not have (0.1 %
    /// of them by chance).
    pub overconfident: usize,
    /// Answered targets in all.
    pub targets: usize,
}

enum Draw {
    Refused,
    Failed,
    /// `(‖e‖², horizontal², vertical², tr CRLB, ‖e‖²/tr CRLB)` summed
    /// over targets, and the targets outside their 99.9 % ellipsoid.
    Answered([f64; 5], usize),
}

/// Runs draws `seed + r`, `r < runs`; with `missing_rate`, each draw has
/// its own pattern of missed range sums (and its own bound).
pub fn run(s: &Scenario, runs: usize, seed: u64, missing_rate: Option<f64>, nudge: Nudge) -> Outcome {
    run_with(s, runs, seed, missing_rate, &LocateOptions::default(), nudge)
}

/// [`run`] with these options; without the ML solve a draw fails only by
/// not converging (the start is not meant to be at the minimum).
pub fn run_with(
    s: &Scenario,
    runs: usize,
    seed: u64,
    missing_rate: Option<f64>,
    options: &LocateOptions,
    nudge: Nudge,
) -> Outcome {
    let draws: Vec<Draw> = (0..runs as u64)
        .into_par_iter()
        .map(|r| {
            let scenario = match missing_rate {
                Some(rate) => s.clone().with_missing_pattern(rate, seed + r),
                None => s.clone(),
            };
            let Ok(crlb) = scenario.crlb() else {
                return Draw::Refused;
            };
            let Ok(case) = scenario.observe(seed + r).and_then(|c| nudge.apply_detections(c)) else {
                return Draw::Refused;
            };
            let est = match locate(&case, options) {
                Ok(e) => e,
                Err(RadarError::Stage { .. }) => return Draw::Failed,
                Err(_) => return Draw::Refused,
            };
            let truth = scenario.effective_truth();
            let from_truth =
                ml_refine(&case, &truth, &SolverOptions::default()).map_or(f64::INFINITY, |e| e.report.cost);
            let elsewhere = options.ml_refinement && est.report.cost > from_truth + FAILURE_COST;
            if !est.report.converged || elsewhere {
                return Draw::Failed;
            }
            let mut sums = [0.0; 5];
            let mut outside = 0;
            let cov = est.covariance.as_ref().ok();
            for (p, t) in truth.positions.iter().enumerate() {
                let e = est.state.positions[p] - t;
                let bound = crlb.position(p).trace();
                if let Some(c) = cov {
                    // A known coordinate has no variance and no error.
                    let mut c = c.position(p);
                    for k in 0..3 {
                        if c[(k, k)] == 0.0 {
                            c[(k, k)] = 1.0;
                        }
                    }
                    if c.try_inverse().is_some_and(|ci| e.dot(&(ci * e)) > 16.27) {
                        outside += 1;
                    }
                }
                sums[0] += e.norm_squared();
                sums[1] += e.x * e.x + e.y * e.y;
                sums[2] += e.z * e.z;
                sums[3] += bound;
                sums[4] += e.norm_squared() / bound;
            }
            Draw::Answered(sums, outside)
        })
        .collect();
    let mut o = Outcome::default();
    let mut total = [0.0; 5];
    for d in &draws {
        match d {
            Draw::Refused => o.refused += 1,
            Draw::Failed => o.failed += 1,
            Draw::Answered(v, outside) => {
                o.answered += 1;
                o.overconfident += outside;
                o.targets += s.truth.positions.len();
                for (t, x) in total.iter_mut().zip(v) {
                    *t += x;
                }
            }
        }
    }
    let n = (o.answered * s.truth.positions.len()).max(1) as f64;
    o.rmse = (total[0] / n).sqrt();
    o.horizontal = (total[1] / n).sqrt();
    o.vertical = (total[2] / n).sqrt();
    o.crlb_rms = (total[3] / n).sqrt();
    o.ratio = (total[4] / n).sqrt();
    o
}

/// The 3D scene at range-sum noise `c·σ_τ`.
fn scene(tau_ns: f64) -> Scenario {
    let mut s = Scenario::paper_3d();
    let sigma = 3e8 * tau_ns * 1e-9;
    for v in &mut s.range_std {
        *v = sigma;
    }
    s
}

/// The measurement combinations of the table.
fn combinations() -> Vec<(&'static str, Option<f64>, AltitudeMode)> {
    vec![
        ("elevation", Some(0.02), AltitudeMode::Absent),
        ("elevation + exact altitude", Some(0.02), AltitudeMode::Exact),
        (
            "elevation + altitude (σ 30 m)",
            Some(0.02),
            AltitudeMode::Measured(30.0),
        ),
        ("no elevation", None, AltitudeMode::Absent),
        ("exact altitude", None, AltitudeMode::Exact),
        ("altitude (σ 30 m)", None, AltitudeMode::Measured(30.0)),
    ]
}

fn cell(o: &Outcome) -> String {
    format!(
        "{} ({}) | {:.3} | {}",
        crate::excerpts::length(o.rmse),
        crate::excerpts::length(o.crlb_rms),
        o.ratio,
        o.refused + o.failed
    )
}

/// RMSE (√CRLB), their ratio and the failures for every combination at
/// each σ_τ.
pub fn combinations_table(runs: usize, tau_ns: &[f64], seed: u64, nudge: Nudge) -> String {
    let mut s = String::from("| measurements |");
    for t in tau_ns {
        let _ = write!(s, " σ_τ {t} ns: RMSE (√CRLB) | RMSE/√CRLB | failures |");
    }
    s.push_str("\n|---|");
    s.push_str(&"---|---|---|".repeat(tau_ns.len()));
    s.push('\n');
    for (i, (name, el, alt)) in combinations().into_iter().enumerate() {
        let _ = write!(s, "| {name} |");
        for (k, &t) in tau_ns.iter().enumerate() {
            let sc = scene(t).with_heights(el, alt);
            let o = run(&sc, runs, seed + 1_000_000 * (10 * i + k) as u64, None, nudge);
            let _ = write!(s, " {} |", cell(&o));
        }
        s.push('\n');
    }
    s
}

/// The paper's steps on the 3D scene with elevations: the pseudo-linear
/// LS start alone, with the CTLS step, and each followed by the ML solve.
pub fn pipeline_table(runs: usize, tau_ns: &[f64], seed: u64, nudge: Nudge) -> String {
    let mut s = String::from("| estimator |");
    for t in tau_ns {
        let _ = write!(s, " σ_τ {t} ns: RMSE (√CRLB) | RMSE/√CRLB | failures |");
    }
    s.push_str("\n|---|");
    s.push_str(&"---|---|---|".repeat(tau_ns.len()));
    s.push('\n');
    let variants = [
        ("pseudo-linear LS (step 1)", false, false),
        ("LS + CTLS (steps 1–2)", true, false),
        ("LS + CTLS + ML", true, true),
        ("LS + ML (the default)", false, true),
    ];
    for (i, (name, ctls, ml)) in variants.into_iter().enumerate() {
        let mut o = LocateOptions::default();
        o.ctls_step = ctls;
        o.ml_refinement = ml;
        let _ = write!(s, "| {name} |");
        for (k, &t) in tau_ns.iter().enumerate() {
            let out = run_with(
                &scene(t),
                runs,
                seed + 1_000_000 * (10 * i + k) as u64,
                None,
                &o,
                nudge,
            );
            let _ = write!(s, " {} |", cell(&out));
        }
        s.push('\n');
    }
    s
}

/// Missing fractions of the sweep.
pub const MISSING: [f64; 6] = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5];

/// RMSE against the fraction of range sums missing (a new pattern per
/// draw), and the figure.
pub fn missing_table(runs: usize, tau_ns: f64, seed: u64, figure: &Path, nudge: Nudge) -> BoxResult<String> {
    let mut s = String::from(
        "| missing | RMSE | √CRLB | RMSE/√CRLB | horizontal RMSE | vertical RMSE | not identifiable | failed | outside their 99.9 % ellipsoid |\n\
         |---|---|---|---|---|---|---|---|---|\n",
    );
    let sc = scene(tau_ns);
    let mut rmse = Vec::new();
    let mut bound = Vec::new();
    for (i, &rate) in MISSING.iter().enumerate() {
        let o = run(&sc, runs, seed + 1_000_000 * i as u64, Some(rate), nudge);
        let _ = writeln!(
            s,
            "| {:.0} % | {} | {} | {:.3} | {} | {} | {} | {} | {} of {} |",
            100.0 * rate,
            crate::excerpts::length(o.rmse),
            crate::excerpts::length(o.crlb_rms),
            o.ratio,
            crate::excerpts::length(o.horizontal),
            crate::excerpts::length(o.vertical),
            o.refused,
            o.failed,
            o.overconfident,
            o.targets
        );
        rmse.push((100.0 * rate, o.rmse));
        bound.push((100.0 * rate, o.crlb_rms));
    }
    line_chart(
        figure,
        &format!("3D, elevation, σ_τ = {tau_ns} ns: RMSE against missed detections"),
        "range sums missing (%)",
        "RMSE (m)",
        &[
            Series {
                label: "detections estimator".into(),
                points: rmse,
                dashed: false,
            },
            Series {
                label: "√CRLB".into(),
                points: bound,
                dashed: true,
            },
        ],
        false,
        true,
        None,
    )?;
    Ok(s)
}

/// The same measurements as a user who ignores the altitude would state
/// them: every position projected to the plane, the 3D range sums and
/// azimuths kept, one noise level.
fn flattened(case: &Case, noise: (f64, f64), model: BiasModel) -> ctls_radar::Result<Case> {
    let flat = |p: &ctls_radar::Point| [p.x, p.y];
    let tx: Vec<[f64; 2]> = case.transmitters().iter().map(flat).collect();
    let (azimuths, ranges): (Vec<f64>, Vec<Vec<f64>>) = case
        .targets()
        .iter()
        .map(|t| {
            let s = t.sighting();
            (
                s.azimuth.map_or(0.0, |a| a.value),
                s.bistatic_range
                    .iter()
                    .map(|u| u.map_or(0.0, |u| u.value))
                    .collect(),
            )
        })
        .unzip();
    let model = BiasModel::new(model.azimuth, model.range);
    Case::planar(flat(case.receiver()), &tx, &azimuths, &ranges, noise, model)
}

/// One draw of the flat-model comparison: squared horizontal errors per
/// target of the 2D model and of the 3D estimator, the 2D model's cost and
/// degrees of freedom.
type FlatDraw = (Vec<f64>, Vec<f64>, f64, usize);

/// Per target: the horizontal error of the 2D model on 3D data against
/// the 3D estimator's, and the 2D model's cost against its degrees of
/// freedom.
pub fn flat_model_table(runs: usize, tau_ns: f64, seed: u64, nudge: Nudge) -> String {
    let sc = scene(tau_ns);
    let np = sc.truth.positions.len();
    let noise = (sc.azimuth_std.unwrap_or(0.02), sc.range_std[0]);
    let per_draw: Vec<Option<FlatDraw>> = (0..runs as u64)
        .into_par_iter()
        .map(|r| {
            let case = sc
                .observe(seed + r)
                .and_then(|c| nudge.apply_detections(c))
                .ok()?;
            let est3 = locate(&case, &LocateOptions::default()).ok()?;
            let obs = flattened(&case, noise, sc.biases).ok()?;
            let est2 = locate(&obs, &LocateOptions::default()).ok()?;
            let counts = ctls_radar::measurement_counts(&obs);
            let (m, u) = (counts.measurements, counts.unknowns);
            let h = |a: f64, b: f64| a * a + b * b;
            let e2 = (0..np)
                .map(|p| {
                    let t = sc.truth.positions[p];
                    h(est2.state.positions[p].x - t.x, est2.state.positions[p].y - t.y)
                })
                .collect();
            let e3 = (0..np)
                .map(|p| {
                    let t = sc.truth.positions[p];
                    h(est3.state.positions[p].x - t.x, est3.state.positions[p].y - t.y)
                })
                .collect();
            Some((e2, e3, est2.report.cost, m - u))
        })
        .collect();
    let ok: Vec<_> = per_draw.iter().flatten().collect();
    let n = ok.len().max(1) as f64;
    let mut s = String::from(
        "| target | altitude | horizontal RMSE, 2D model | horizontal RMSE, 3D estimator | ratio |\n|---|---|---|---|---|\n",
    );
    for p in 0..np {
        let r2 = (ok.iter().map(|d| d.0[p]).sum::<f64>() / n).sqrt();
        let r3 = (ok.iter().map(|d| d.1[p]).sum::<f64>() / n).sqrt();
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.0} |",
            p + 1,
            crate::excerpts::length(sc.truth.positions[p].z),
            crate::excerpts::length(r2),
            crate::excerpts::length(r3),
            r2 / r3
        );
    }
    let cost = ok.iter().map(|d| d.2).sum::<f64>() / n;
    let dof = ok.first().map_or(0, |d| d.3);
    let _ = writeln!(
        s,
        "\nThe 2D model's mean cost is {cost:.3e} for {dof} degrees of freedom ({} of {runs} draws solved by both).",
        ok.len()
    );
    s
}
