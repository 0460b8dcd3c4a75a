//! Time and memory of the default estimator against the number of targets
//! and transmitters, dense against structured linear algebra.
//!
//! Each configuration runs in a child process (`ctls-bench scale-one`), so
//! that its peak resident memory (`VmHWM`) is its own.

use std::fmt::Write as _;
use std::process::Command;
use std::time::Instant;

use ctls_core::LinearSolver;
use ctls_radar::{LocateOptions, RandomScenario, Scenario, io as json, locate};
use serde::{Deserialize, Serialize};

use crate::BoxResult;

/// One measured configuration.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Measurement {
    /// Targets.
    pub targets: usize,
    /// Transmitters.
    pub transmitters: usize,
    /// `dense` or `schur`.
    pub solver: String,
    /// Whether JSON parsing and writing were included.
    pub json: bool,
    /// Mean wall time per solve (s).
    pub seconds: f64,
    /// Solves timed.
    pub repetitions: usize,
    /// Solver iterations of one solve.
    pub iterations: usize,
    /// Whether the solve converged.
    pub converged: bool,
    /// Peak resident memory of the process (kB).
    pub peak_kb: u64,
    /// Resident memory before the first solve (kB).
    pub baseline_kb: u64,
    /// 2, or 3 for the detections estimator on the scene lifted to 3D.
    #[serde(default = "two")]
    pub dimension: usize,
}

fn two() -> usize {
    2
}

/// Measures the detections estimator on a random scenario lifted to 3D
/// (illuminators on masts, targets at 1.5–11 km, elevations).
pub fn measure_one_3d(targets: usize, transmitters: usize) -> BoxResult<Measurement> {
    let scenario = Scenario::random(
        &RandomScenario {
            transmitters,
            targets,
            ..Default::default()
        },
        1,
    )?;
    let lifted = scenario.clone().lifted_to_3d();
    let case = lifted.observe(1)?;
    let options = LocateOptions::default();
    let baseline_kb = status_kb("VmRSS:");
    let solve = || -> BoxResult<(usize, bool)> {
        let est = locate(&case, &options)?;
        Ok((est.report.iterations, est.report.converged))
    };
    let (iterations, converged) = solve()?;
    let (mut reps, t0) = (0usize, Instant::now());
    while reps < 3 || (t0.elapsed().as_secs_f64() < 0.5 && reps < 2000) {
        std::hint::black_box(solve()?);
        reps += 1;
    }
    Ok(Measurement {
        targets,
        transmitters,
        solver: "schur".into(),
        json: false,
        seconds: t0.elapsed().as_secs_f64() / reps as f64,
        repetitions: reps,
        iterations,
        converged,
        peak_kb: status_kb("VmHWM:"),
        baseline_kb,
        dimension: 3,
    })
}

pub(crate) fn status_kb(field: &str) -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with(field))
                .and_then(|l| l.split_whitespace().nth(1).and_then(|v| v.parse().ok()))
        })
        .unwrap_or(0)
}

/// Measures one configuration in this process (the `scale-one` command).
pub fn measure_one(
    targets: usize,
    transmitters: usize,
    dense: bool,
    with_json: bool,
) -> BoxResult<Measurement> {
    let scenario = Scenario::random(
        &RandomScenario {
            transmitters,
            targets,
            ..Default::default()
        },
        1,
    )?;
    let obs = scenario.observe(1)?;
    let mut options = LocateOptions::default();
    options.pipeline.solver.linear_solver = if dense {
        LinearSolver::Dense
    } else {
        LinearSolver::Schur
    };
    let ids: Vec<Option<String>> = (0..targets).map(|p| Some(format!("t{p}"))).collect();
    let text = serde_json::to_string(&json::case_json(&obs, &ids, json::RangeForm::RangeSums))?;
    let baseline_kb = status_kb("VmRSS:");
    let solve = || -> BoxResult<(usize, bool, usize)> {
        if with_json {
            let json::Parsed {
                case: o,
                ids,
                presentation,
                ..
            } = json::parse(&text)?;
            let est = locate(&o, &options)?;
            let out = serde_json::to_string(&json::result_json(&o, &ids, &est, &presentation, false))?;
            Ok((est.report.iterations, est.report.converged, out.len()))
        } else {
            let est = locate(&obs, &options)?;
            Ok((
                est.report.iterations,
                est.report.converged,
                est.state.positions.len(),
            ))
        }
    };
    let (iterations, converged, _) = solve()?;
    let (mut reps, t0) = (0usize, Instant::now());
    while reps < 3 || (t0.elapsed().as_secs_f64() < 0.5 && reps < 2000) {
        std::hint::black_box(solve()?);
        reps += 1;
    }
    Ok(Measurement {
        targets,
        transmitters,
        solver: if dense { "dense" } else { "schur" }.into(),
        json: with_json,
        seconds: t0.elapsed().as_secs_f64() / reps as f64,
        repetitions: reps,
        iterations,
        converged,
        peak_kb: status_kb("VmHWM:"),
        baseline_kb,
        dimension: 2,
    })
}

fn child(targets: usize, transmitters: usize, dense: bool, with_json: bool) -> BoxResult<Measurement> {
    child_of(targets, transmitters, dense, with_json, 2)
}

fn child_of(
    targets: usize,
    transmitters: usize,
    dense: bool,
    with_json: bool,
    dimension: usize,
) -> BoxResult<Measurement> {
    let exe = std::env::current_exe()?;
    let mut cmd = Command::new(exe);
    cmd.args([
        "scale-one",
        "--targets",
        &targets.to_string(),
        "--transmitters",
        &transmitters.to_string(),
        "--solver",
        if dense { "dense" } else { "schur" },
    ]);
    if with_json {
        cmd.arg("--json");
    }
    cmd.args(["--dim", &dimension.to_string()]);
    let out = cmd.output()?;
    if !out.status.success() {
        return Err(format!("scale-one failed: {}", String::from_utf8_lossy(&out.stderr)).into());
    }
    Ok(serde_json::from_slice(&out.stdout)?)
}

pub(crate) fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into())
}

/// Runs the study and returns its markdown table.
pub fn run(quick: bool) -> BoxResult<String> {
    let targets: &[usize] = if quick {
        &[10, 100, 1000]
    } else {
        &[10, 100, 1000, 10_000]
    };
    let transmitters: &[usize] = &[10, 50];
    // A dense L × L system at P = 1000 (L ≈ 4000) takes seconds per
    // factorisation; at P = 10 000 it would need 12.8 GB.
    let dense_max = if quick { 100 } else { 1000 };
    let mut rows = Vec::new();
    for &m in transmitters {
        for &p in targets {
            for dense in [false, true] {
                if dense && p > dense_max {
                    continue;
                }
                eprintln!(
                    "measuring P = {p}, M = {m}, {}",
                    if dense { "dense" } else { "schur" }
                );
                rows.push(child(p, m, dense, false)?);
            }
        }
    }
    let json_rows = [child(5000, 10, false, true)?, child(8, 10, false, true)?];
    let three: Vec<Measurement> = [8, 100, 1000, 10_000]
        .iter()
        .filter(|&&p| !quick || p <= 1000)
        .map(|&p| {
            eprintln!("measuring P = {p}, M = 10, 3D");
            child_of(p, 10, false, false, 3)
        })
        .collect::<BoxResult<_>>()?;
    let mut md = String::new();
    let _ = writeln!(
        md,
        "Default estimator (pipeline + ML refinement) on random scenarios with the paper's settings, one \
         thread, {} ({} cores).\n",
        cpu_model(),
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    md.push_str(
        "| P | M | linear algebra | time per solve | per target | iterations | converged | peak memory (MB) |\n\
         |---|---|---|---|---|---|---|---|\n",
    );
    for r in &rows {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {:.3} ms | {:.2} µs | {} | {} | {:.1} |",
            r.targets,
            r.transmitters,
            r.solver,
            1e3 * r.seconds,
            1e6 * r.seconds / r.targets as f64,
            r.iterations,
            r.converged,
            r.peak_kb as f64 / 1024.0
        );
    }
    md.push_str(
        "\nThe detections estimator on the same scenarios lifted to 3D (illuminators on masts, targets at \
         1.5–11 km, elevations):\n\n| P | M | time per solve | per target | iterations | converged | peak memory (MB) |\n\
         |---|---|---|---|---|---|---|\n",
    );
    for r in &three {
        let _ = writeln!(
            md,
            "| {} | {} | {:.3} ms | {:.2} µs | {} | {} | {:.1} |",
            r.targets,
            r.transmitters,
            1e3 * r.seconds,
            1e6 * r.seconds / r.targets as f64,
            r.iterations,
            r.converged,
            r.peak_kb as f64 / 1024.0
        );
    }
    md.push_str(
        "\nRegistration: time per (scan, target) of a window of scans of 50 tracks against one scan, and the \
         Huber loss against the plain one, side by side in this process (medians):\n\n",
    );
    md.push_str(&crate::registration::speed_table(quick)?);
    md.push_str("\nIncluding JSON parsing and writing (the `locate` path):\n\n| P | M | time per case |\n|---|---|---|\n");
    for r in &json_rows {
        let _ = writeln!(
            md,
            "| {} | {} | {:.3} ms |",
            r.targets,
            r.transmitters,
            1e3 * r.seconds
        );
    }
    Ok(md)
}
