//! The `structured` runner: ctls-core on problems outside radar, the
//! sparse path against the dense one. For each problem class and size,
//! one child process per (problem, n, path) measures the median time per
//! solve, its peak resident memory (`VmHWM`), the iterations, and a
//! seeded Monte Carlo RMSE over the Cramér–Rao bound (trace over the
//! unknowns) of CTLS and of least squares.

use std::process::Command;
use std::time::Instant;

use ctls_core::{CtlsSolver, SolverOptions, Storage};
use serde::{Deserialize, Serialize};

use crate::BoxResult;

#[path = "../../ctls-core/examples/problems/mod.rs"]
mod problems;

/// One row of the table.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Row {
    /// `arx`, `hankel`, `line` (EIV straight line: diagonal `Σ`), `circle`
    /// (two noise terms per row), `circle-1`
    /// (the same circle with only `x` noisy: one term per row) or
    /// `experiments` (ARX experiments of 20 samples with an offset each:
    /// noise coupled within an experiment, the coefficients shared).
    pub problem: String,
    /// Samples (ARX, Hankel), points (circle) or experiments.
    pub n: usize,
    /// `dense`, `sparse`, `separable` or `auto` (the storage asked for),
    /// or `coupled` (the experiments stated by blocks, on the
    /// block-arrowhead path).
    pub path: String,
    /// Median milliseconds per solve.
    pub ms: f64,
    /// Peak resident memory of the measuring process, MB.
    pub peak_mb: f64,
    /// Median Newton iterations.
    pub iterations: f64,
    /// Monte Carlo runs behind the ratios.
    pub runs: usize,
    /// CTLS RMSE over √CRLB.
    pub rmse_over_crlb: f64,
    /// LS RMSE over √CRLB.
    pub ls_over_crlb: f64,
}

const SIGMA_ARX: (f64, f64) = (0.5, 0.3);
const SIGMA_HANKEL: f64 = 0.1;
const SIGMA_CIRCLE: f64 = 0.3;
const SIGMA_EXPERIMENTS: (f64, f64) = (0.3, 0.2);

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn trace(c: &ctls_core::Covariance) -> f64 {
    (0..c.dim()).map(|j| c.get(j, j)).sum()
}

/// Measures one configuration in this process (the hidden
/// `structured-one` command): `runs` seeded instances, each solved once
/// (timed), from its LS start.
pub fn measure_one(problem: &str, n: usize, path: &str, runs: usize) -> BoxResult<Row> {
    let mut options = SolverOptions::default();
    options.storage = match path {
        "dense" => Storage::Dense,
        "separable" => Storage::Separable,
        "auto" => Storage::Auto,
        _ => Storage::Sparse,
    };
    let solver = CtlsSolver::new(options)?;
    let (mut ms, mut its, mut ctls, mut ls) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (rmse_over_crlb, ls_over_crlb) = match problem {
        "arx" | "hankel" | "line" => {
            let make = |seed| match problem {
                "arx" => problems::arx(n, SIGMA_ARX.0, SIGMA_ARX.1, seed),
                "line" => problems::line(n, seed),
                _ => problems::harmonic(n, SIGMA_HANKEL, seed),
            };
            let first = make(0);
            let bound = trace(&solver.cramer_rao_bound(&first.exact, &first.truth)?);
            for seed in 0..runs as u64 {
                let inst = make(seed);
                // The Hankel problem starts from TLS (LS is biased far off),
                // and the time includes the start.
                let t = Instant::now();
                let start = match problem {
                    "hankel" => inst.noisy.total_least_squares()?,
                    _ => inst.noisy.least_squares()?,
                };
                let s = solver.solve(&inst.noisy, &start)?;
                ms.push(t.elapsed().as_secs_f64() * 1e3);
                its.push(s.report.iterations as f64);
                ls.push(inst.noisy.least_squares()?);
                ctls.push(s.x);
            }
            (
                problems::rmse_over_bound(&ctls, &first.truth, bound),
                problems::rmse_over_bound(&ls, &first.truth, bound),
            )
        }
        "circle" | "circle-1" => {
            let single = problem == "circle-1";
            let (_, exact, truth) = problems::circle(n, SIGMA_CIRCLE, false, single, 0);
            let bound = trace(&solver.cramer_rao_bound_separable(&exact, &truth)?);
            for seed in 0..runs as u64 {
                let (noisy, _, _) = problems::circle(n, SIGMA_CIRCLE, false, single, seed);
                let start = problems::circle_least_squares(&noisy);
                let t = Instant::now();
                let s = solver.solve_separable(&noisy, &start)?;
                ms.push(t.elapsed().as_secs_f64() * 1e3);
                its.push(s.report.iterations as f64);
                ls.push(start);
                ctls.push(s.x);
            }
            (
                problems::rmse_over_bound(&ctls, &truth, bound),
                problems::rmse_over_bound(&ls, &truth, bound),
            )
        }
        "experiments" => {
            // Each draw its own bound (its offsets and inputs are its own):
            // the ratios are over θ, summed squared errors to summed bounds.
            let (sy, su) = SIGMA_EXPERIMENTS;
            let (mut bound, mut sq, mut sq_ls) = (0.0, 0.0, 0.0);
            for seed in 0..runs as u64 {
                let (noisy, exact, truth) = problems::experiments(n, sy, su, seed);
                let crb = solver.cramer_rao_bound_coupled(&exact, &truth)?;
                bound += (n..n + 4).map(|j| crb.get(j, j)).sum::<f64>();
                let whole = (path != "coupled").then(|| noisy.whole());
                let t = Instant::now();
                let start = noisy.least_squares();
                let s = match &whole {
                    None => solver.solve_coupled(&noisy, &start)?,
                    Some(w) => solver.solve(w, &start)?,
                };
                ms.push(t.elapsed().as_secs_f64() * 1e3);
                its.push(s.report.iterations as f64);
                sq += (n..n + 4).map(|j| (s.x[j] - truth[j]).powi(2)).sum::<f64>();
                sq_ls += (n..n + 4).map(|j| (start[j] - truth[j]).powi(2)).sum::<f64>();
            }
            ((sq / bound).sqrt(), (sq_ls / bound).sqrt())
        }
        other => return Err(format!("unknown problem {other}").into()),
    };
    Ok(Row {
        problem: problem.into(),
        n,
        path: path.into(),
        ms: median(&mut ms),
        peak_mb: crate::scale::status_kb("VmHWM:") as f64 / 1024.0,
        iterations: median(&mut its),
        runs,
        rmse_over_crlb,
        ls_over_crlb,
    })
}

/// The largest over the smallest time per unit of `n` of a problem's rows
/// on one path from `from` up, if there are two.
fn spread(rows: &[Row], problem: &str, path: &str, from: usize) -> Option<f64> {
    let per: Vec<f64> = rows
        .iter()
        .filter(|r| r.problem == problem && r.path == path && r.n >= from)
        .map(|r| r.ms / r.n as f64)
        .collect();
    let (lo, hi) = per
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), v| (a.min(*v), b.max(*v)));
    (per.len() > 1).then_some(hi / lo)
}

fn child(problem: &str, n: usize, path: &str, runs: usize) -> BoxResult<Row> {
    let out = Command::new(std::env::current_exe()?)
        .args([
            "structured-one",
            "--problem",
            problem,
            "--n",
            &n.to_string(),
            "--path",
            path,
        ])
        .args(["--runs", &runs.to_string()])
        .output()?;
    if !out.status.success() {
        return Err(format!("structured-one failed: {}", String::from_utf8_lossy(&out.stderr)).into());
    }
    Ok(serde_json::from_slice(&out.stdout)?)
}

/// The configurations: sizes 10²–10⁵ on the sparse path (fewer runs where
/// a solve is long), the dense path where it fits (≤ 10³, a few runs),
/// and the circle with two noise terms per row against one.
fn plan(quick: bool) -> Vec<(&'static str, usize, &'static str, usize)> {
    let mut plan = Vec::new();
    for problem in ["arx", "hankel"] {
        for (n, runs) in [(100, 200), (1000, 100), (10_000, 20), (100_000, 5)] {
            if quick && n > 1000 {
                continue;
            }
            plan.push((problem, n, "sparse", if quick { runs / 10 } else { runs }));
        }
        plan.push((problem, 100, "dense", if quick { 10 } else { 50 }));
        plan.push((problem, 1000, "dense", if quick { 1 } else { 3 }));
    }
    // A LinearCtls with a diagonal Σ on each path.
    for path in ["dense", "sparse", "separable"] {
        plan.push((
            "line",
            1000,
            path,
            if quick {
                2
            } else {
                if path == "dense" { 3 } else { 100 }
            },
        ));
    }
    // Noise coupled within blocks: by blocks, and stated whole (the sparse
    // path's normal equations are dense in the offsets; the dense path's Σ
    // only fits the smallest).
    for (n, runs) in [(10, 100), (100, 50), (1000, 20), (10_000, 5)] {
        if quick && n > 100 {
            continue;
        }
        plan.push(("experiments", n, "coupled", if quick { runs / 5 } else { runs }));
    }
    for (n, runs) in [(10, 50), (100, 10), (1000, 1)] {
        if quick && n > 100 {
            continue;
        }
        plan.push(("experiments", n, "sparse", if quick { 2 } else { runs }));
    }
    plan.push(("experiments", 10, "dense", if quick { 2 } else { 10 }));
    // Stated whole with the default storage: routed by blocks from 32
    // local unknowns.
    for (n, runs) in [(100, 50), (1000, 20)] {
        if quick && n > 100 {
            continue;
        }
        plan.push(("experiments", n, "auto", if quick { 5 } else { runs }));
    }
    for (n, runs) in [(20, 400), (200, 200)] {
        for problem in ["circle", "circle-1"] {
            plan.push((problem, n, "separable", if quick { runs / 10 } else { runs }));
        }
    }
    plan
}

/// Runs the table: markdown, or with `json` one JSON object per row.
pub fn run(quick: bool, json: bool) -> BoxResult<String> {
    let mut rows = Vec::new();
    for (problem, n, path, runs) in plan(quick) {
        let row = child(problem, n, path, runs)?;
        if json {
            println!("{}", serde_json::to_string(&row)?);
        }
        rows.push(row);
    }
    if json {
        return Ok(String::new());
    }
    let mut out = String::from(
        "| problem | n | path | ms per solve | µs per sample | peak MB | iterations | runs | CTLS RMSE/√CRLB | LS RMSE/√CRLB |\n\
         |---|---:|---|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for r in &rows {
        out += &format!(
            "| {} | {} | {} | {:.3} | {:.2} | {:.1} | {} | {} | {:.3} | {:.2} |\n",
            r.problem,
            r.n,
            r.path,
            r.ms,
            r.ms * 1e3 / r.n as f64,
            r.peak_mb,
            r.iterations,
            r.runs,
            r.rmse_over_crlb,
            r.ls_over_crlb
        );
    }
    let find =
        |p: &str, n: usize, path: &str| rows.iter().find(|r| r.problem == p && r.n == n && r.path == path);
    for p in ["arx", "hankel"] {
        if let (Some(d), Some(s)) = (find(p, 1000, "dense"), find(p, 1000, "sparse")) {
            out += &format!(
                "\n{p}, n = 1000: dense {:.0} ms, sparse {:.2} ms: {:.0}×",
                d.ms,
                s.ms,
                d.ms / s.ms
            );
        }
        if let Some(v) = spread(&rows, p, "sparse", 1000) {
            out += &format!("; time per sample from n = 10³ up varies {v:.2}×");
        }
    }
    if let (Some(d), Some(sp), Some(se)) = (
        find("line", 1000, "dense"),
        find("line", 1000, "sparse"),
        find("line", 1000, "separable"),
    ) {
        out += &format!(
            "\nline (diagonal Σ), n = 1000: dense {:.1} ms, sparse {:.3} ms, separable {:.3} ms: sparse {:.2}× separable",
            d.ms,
            sp.ms,
            se.ms,
            sp.ms / se.ms
        );
    }
    for n in [100, 1000] {
        if let (Some(w), Some(c)) = (
            find("experiments", n, "sparse"),
            find("experiments", n, "coupled"),
        ) {
            out += &format!(
                "\nexperiments, {n} of them: whole on the sparse path {:.1} ms, by blocks {:.2} ms: {:.0}×",
                w.ms,
                c.ms,
                w.ms / c.ms
            );
        }
    }
    if let Some(v) = spread(&rows, "experiments", "coupled", 100) {
        out += &format!("; time per experiment by blocks from 10² up varies {v:.2}×");
    }
    if let (Some(a), Some(c)) = (
        find("experiments", 1000, "auto"),
        find("experiments", 1000, "coupled"),
    ) {
        out += &format!(
            "\nexperiments, 1000 of them stated whole, default storage (routed by blocks): {:.2} ms, {:.2}× the statement by blocks",
            a.ms,
            a.ms / c.ms
        );
    }
    for n in [20, 200] {
        if let (Some(two), Some(one)) = (find("circle", n, "separable"), find("circle-1", n, "separable")) {
            out += &format!(
                "\ncircle, {n} points: two noise terms per row {:.3} ms ({} iterations), one {:.3} ms ({}): {:.2}×",
                two.ms,
                two.iterations,
                one.ms,
                one.iterations,
                two.ms / one.ms
            );
        }
    }
    out.push('\n');
    Ok(out)
}
