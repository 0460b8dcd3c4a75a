//! Registration measured: bias and position RMSE against √CRLB as the
//! window of scans grows and reference tracks are added, the robust losses
//! against the plain one under multipath ghosts, and the time per
//! (scan, target) of a long window.

use std::fmt::Write as _;
use std::time::Instant;

use rayon::prelude::*;

use ctls_radar::ctls_core::SolverOptions;
use ctls_radar::{
    Covariance, LocateOptions, Loss, RandomScenario, ReferenceMode, Scenario, State, locate, ml_refine,
};

use crate::BoxResult;

/// Pooled squared errors and bounds of one draw: positions, range biases,
/// azimuth biases.
#[derive(Debug, Clone, Copy, Default)]
struct Pooled {
    error: [f64; 3],
    bound: [f64; 3],
}

fn pooled(est: &State, truth: &State, c: &Covariance) -> Pooled {
    let np = truth.positions.len();
    let mut o = Pooled::default();
    for p in 0..np {
        o.error[0] += (est.positions[p] - truth.positions[p]).norm_squared();
        o.bound[0] += c.position(p).trace();
        o.error[2] += (est.azimuth_bias[p] - truth.azimuth_bias[p]).powi(2);
        o.bound[2] += c.azimuth_bias_std(p).powi(2);
    }
    for (m, b) in truth.range_bias.iter().enumerate() {
        if let (Some(b), Some(e), Some(s)) = (b, est.range_bias[m], c.range_bias_std(m)) {
            o.error[1] += (e - b).powi(2);
            o.bound[1] += s * s;
        }
    }
    o
}

/// The 3D paper scene at range-sum noise `c·σ_τ`.
fn scene(tau_ns: f64) -> Scenario {
    let mut s = Scenario::paper_3d();
    for v in &mut s.range_std {
        *v = 3e8 * tau_ns * 1e-9;
    }
    s
}

/// Window lengths of the table.
pub const SCANS: [usize; 4] = [1, 5, 20, 100];

/// Bias and position RMSE over √CRLB for windows of 1–100 scans of the 8
/// tracks (1 s apart) with 0–3 exact reference tracks.
pub fn window_table(runs: usize, tau_ns: f64, seed: u64) -> String {
    let mut s = String::from(
        "| scans | reference tracks | targets | positions: RMSE/√CRLB | range biases: RMSE (√CRLB) | RMSE/√CRLB | \
         azimuth biases: RMSE/√CRLB | failures |\n|---|---|---|---|---|---|---|---|\n",
    );
    for (i, &scans) in SCANS.iter().enumerate() {
        for refs in 0..=3 {
            let sc = scene(tau_ns).tracks(scans, 1.0, seed + i as u64);
            let sc = if refs > 0 {
                sc.with_references(refs, ReferenceMode::Exact)
            } else {
                sc
            };
            let Ok(crlb) = sc.crlb() else {
                let _ = writeln!(s, "| {scans} | {refs} | | not identifiable | | | | |");
                continue;
            };
            let truth = sc.effective_truth();
            let draws: Vec<Option<Pooled>> = (0..runs as u64)
                .into_par_iter()
                .map(|r| {
                    let case = sc.observe(seed + 1000 * (10 * i as u64 + refs as u64) + r).ok()?;
                    let est = locate(&case, &LocateOptions::default()).ok()?;
                    let from_truth = ml_refine(&case, &truth, &SolverOptions::default())
                        .map_or(f64::INFINITY, |e| e.report.cost);
                    let at_minimum = est.report.cost <= from_truth + ctls_radar::MIRROR_COST_THRESHOLD;
                    (est.report.converged && at_minimum).then(|| pooled(&est.state, &truth, &crlb))
                })
                .collect();
            let ok: Vec<Pooled> = draws.iter().flatten().copied().collect();
            let n = ok.len().max(1) as f64;
            let sum = |k: usize, bound: bool| {
                ok.iter()
                    .map(|d| if bound { d.bound[k] } else { d.error[k] })
                    .sum::<f64>()
                    / n
            };
            let ratio = |k: usize| (sum(k, false) / sum(k, true)).sqrt();
            let nm = truth.range_bias.iter().flatten().count().max(1) as f64;
            let _ = writeln!(
                s,
                "| {scans} | {refs} | {} | {:.3} | {} ({}) | {:.3} | {:.3} | {} |",
                truth.positions.len(),
                ratio(0),
                crate::excerpts::length((sum(1, false) / nm).sqrt()),
                crate::excerpts::length((sum(1, true) / nm).sqrt()),
                ratio(1),
                ratio(2),
                runs - ok.len()
            );
        }
    }
    s
}

/// Ghost rates of the robust-loss table.
pub const GHOSTS: [f64; 4] = [0.0, 0.02, 0.05, 0.1];

/// The plain, Huber and Cauchy losses on the 3D scene with a fraction of
/// the range sums replaced by multipath ghosts (300–3000 m of extra
/// path): position RMSE over the ghost-free √CRLB, the median run's, and
/// the runs more than 10 √CRLB off.
pub fn ghost_table(runs: usize, tau_ns: f64, seed: u64) -> String {
    let clean = scene(tau_ns);
    let truth = clean.effective_truth();
    let Ok(crlb) = clean.crlb() else {
        return "not identifiable\n".into();
    };
    let bound: f64 = (0..truth.positions.len()).map(|p| crlb.position(p).trace()).sum();
    let mut s = String::from(
        "| ghosts | loss | RMSE/√CRLB | median run's | runs off by > 10 √CRLB |\n|---|---|---|---|---|\n",
    );
    for (i, &rate) in GHOSTS.iter().enumerate() {
        let sc = clean.clone().with_ghosts(rate);
        for (name, loss) in [
            ("plain", Loss::Linear),
            ("Huber 1.5", Loss::Huber(1.5)),
            ("Cauchy 2.4", Loss::Cauchy(2.4)),
        ] {
            let mut o = LocateOptions::default();
            o.loss = loss;
            let mut errors: Vec<f64> = (0..runs as u64)
                .into_par_iter()
                .map(|r| {
                    let Ok(case) = sc.observe(seed + 1000 * i as u64 + r) else {
                        return f64::INFINITY;
                    };
                    locate(&case, &o).map_or(f64::INFINITY, |est| {
                        est.state
                            .positions
                            .iter()
                            .zip(&truth.positions)
                            .map(|(a, b)| (a - b).norm_squared())
                            .sum::<f64>()
                            / bound
                    })
                })
                .collect();
            let off = errors.iter().filter(|&&e| !(e <= 100.0)).count();
            let mean = errors.iter().sum::<f64>() / runs as f64;
            errors.sort_by(f64::total_cmp);
            let median = errors[errors.len() / 2];
            let _ = writeln!(
                s,
                "| {:.0} % | {name} | {} | {:.3} | {off} of {runs} |",
                100.0 * rate,
                ratio_text(mean.sqrt()),
                median.sqrt()
            );
        }
    }
    s
}

fn ratio_text(v: f64) -> String {
    if !v.is_finite() {
        "∞".into()
    } else if v < 100.0 {
        format!("{v:.3}")
    } else {
        format!("{v:.2e}")
    }
}

/// Median wall times of `reps` solves of `case` under each of `options`,
/// the solves alternating so that the machine's drift hits all alike (s).
fn median_times(case: &ctls_radar::Case, options: &[&LocateOptions], reps: usize) -> BoxResult<Vec<f64>> {
    let mut t = vec![Vec::with_capacity(reps); options.len()];
    for o in options {
        locate(case, o)?;
    }
    for _ in 0..reps {
        for (k, o) in options.iter().enumerate() {
            let t0 = Instant::now();
            let r = locate(case, o);
            std::hint::black_box(&r);
            t[k].push(t0.elapsed().as_secs_f64());
        }
    }
    Ok(t.into_iter()
        .map(|mut v| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        })
        .collect())
}

/// Time per (scan, target): one scan of the 3D paper case, one scan of 50
/// targets with M = 10, and a window of 100 scans of those 50 tracks; the
/// robust loss against the plain one on each. Measured side by side in
/// this process, one thread, medians.
pub fn speed_table(quick: bool) -> BoxResult<String> {
    let big = Scenario::random(
        &RandomScenario {
            transmitters: 10,
            targets: 50,
            ..Default::default()
        },
        1,
    )?;
    let one = big.clone().lifted_to_3d();
    let scans = if quick { 20 } else { 100 };
    let window = one.tracks(scans, 1.0, 7);
    let cases = [
        (
            "paper case, 1 scan × 8 targets, M = 10",
            Scenario::paper_3d(),
            201,
        ),
        ("1 scan × 50 targets, M = 10", one, 51),
        (
            "window, scans × 50 tracks, M = 10",
            window,
            if quick { 5 } else { 9 },
        ),
    ];
    let mut huber = LocateOptions::default();
    huber.loss = Loss::Huber(1.5);
    let mut s = String::from(
        "| case | targets | plain: per solve | per (scan, target) | Huber: per solve | Huber / plain |\n|---|---|---|---|---|---|\n",
    );
    let mut base = None;
    for (name, sc, reps) in cases {
        let case = sc.observe(3)?;
        let np = case.target_count() as f64;
        let t = median_times(&case, &[&LocateOptions::default(), &huber], reps)?;
        let (plain, robust) = (t[0], t[1]);
        let per = plain / np;
        let base_per = *base.get_or_insert(per);
        let _ = writeln!(
            s,
            "| {} | {} | {:.3} ms | {:.2} µs ({:.2}×) | {:.3} ms | {:.2} |",
            name.replace("scans", &scans.to_string()),
            case.target_count(),
            1e3 * plain,
            1e6 * per,
            per / base_per,
            1e3 * robust,
            robust / plain
        );
    }
    Ok(s)
}
