//! The command line against scipy, side by side in one run: the same cases
//! solved by `ctls-radar locate` (whole process, `--jobs 1`) and by
//! `scipy.optimize.least_squares` on the exact-model ML cost with an
//! analytic Jacobian (`ctls-bench/scipy/ml_locate.py`, timed in process),
//! from the same first guess. scipy is installed into a virtual environment
//! under `target/` on first use.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use ctls_radar::{RandomScenario, Scenario, json};

use crate::BoxResult;
use crate::batch::{default_cli, median, write_cases};

/// The scipy rendering of the ML localisation.
const SCRIPT: &str = include_str!("../scipy/ml_locate.py");

/// What to run.
#[derive(Debug, Clone)]
pub struct ScipyConfig {
    /// The `ctls-radar` binary (default: the one beside this executable).
    pub cli: Option<PathBuf>,
    /// Paper cases (seeds 1 to `cases`).
    pub cases: usize,
    /// Rounds of each measurement; medians are reported.
    pub rounds: usize,
    /// Also the P = 1000 and P = 5000 cases.
    pub large: bool,
}

/// The virtual environment's Python, created with numpy and scipy if
/// missing.
fn python(dir: &Path) -> BoxResult<PathBuf> {
    let py = dir.join("bin").join("python");
    if !py.is_file() {
        eprintln!("creating {} with numpy and scipy", dir.display());
        let ok = Command::new("python3")
            .args(["-m", "venv"])
            .arg(dir)
            .status()?
            .success()
            && Command::new(dir.join("bin").join("pip"))
                .args(["install", "--quiet", "numpy", "scipy"])
                .status()?
                .success();
        if !ok {
            return Err(format!("could not install numpy and scipy into {}", dir.display()).into());
        }
    }
    Ok(py)
}

/// Each case's target positions.
type Positions = Vec<Vec<[f64; 2]>>;

/// scipy's per-case solve times and positions for the cases in `input`.
fn run_scipy(py: &Path, script: &Path, input: &Path) -> BoxResult<(Vec<f64>, Positions)> {
    let out = Command::new(py)
        .arg(script)
        .stdin(std::fs::File::open(input)?)
        .stderr(Stdio::inherit())
        .output()?;
    if !out.status.success() {
        return Err(format!("{} failed ({})", script.display(), out.status).into());
    }
    #[derive(serde::Deserialize)]
    struct Out {
        times: Vec<f64>,
        positions: Positions,
    }
    let o: Out = serde_json::from_slice(&out.stdout)?;
    Ok((o.times, o.positions))
}

/// One timed `locate` (`--batch --jobs 1` for several cases) as a child
/// process, with its positions.
fn run_cli(cli: &Path, input: &Path, batch: bool) -> BoxResult<(f64, Positions)> {
    let mut cmd = Command::new(cli);
    cmd.arg("locate");
    if batch {
        cmd.args(["--batch", "--jobs", "1"]);
    }
    let start = Instant::now();
    let out = cmd.arg(input).stderr(Stdio::null()).output()?;
    let seconds = start.elapsed().as_secs_f64();
    if !matches!(out.status.code(), Some(0 | 1)) {
        return Err(format!("{} locate failed ({})", cli.display(), out.status).into());
    }
    let mut positions = Vec::new();
    for line in String::from_utf8(out.stdout)?.lines() {
        let v: serde_json::Value = serde_json::from_str(line)?;
        let targets = v["targets"].as_array().ok_or("no targets in the output")?;
        positions.push(
            targets
                .iter()
                .map(|t| {
                    [
                        t["position"][0].as_f64().unwrap_or(f64::NAN),
                        t["position"][1].as_f64().unwrap_or(f64::NAN),
                    ]
                })
                .collect(),
        );
    }
    Ok((seconds, positions))
}

/// Largest distance between the two solvers' positions.
fn largest_difference(a: &[Vec<[f64; 2]>], b: &[Vec<[f64; 2]>]) -> f64 {
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| x.iter().zip(y))
        .map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]))
        .fold(0.0, f64::max)
}

/// Runs the comparison; returns a Markdown report.
pub fn run(cfg: &ScipyConfig) -> BoxResult<String> {
    let cli = match &cfg.cli {
        Some(c) => c.clone(),
        None => default_cli()?,
    };
    let work = PathBuf::from("target").join("scipy-bench");
    std::fs::create_dir_all(&work)?;
    let py = python(&PathBuf::from("target").join("scipy-venv"))?;
    let script = work.join("ml_locate.py");
    std::fs::write(&script, SCRIPT)?;
    let rounds = cfg.rounds.max(1);
    let mut md = String::new();
    let _ = writeln!(
        md,
        "The same cases through `ctls-radar locate` (whole process, one thread: process start, reading, \
         writing included) and scipy `least_squares` on the exact-model ML cost with an analytic Jacobian \
         (in process, from the same first guess), {rounds} rounds, medians.\n\n\
         | case | scipy | ctls-radar | ratio | largest position difference |\n|---|---|---|---|---|"
    );
    // The paper cases: per case, over the batch.
    let paper = work.join("paper.jsonl");
    write_cases(&paper, cfg.cases)?;
    let (mut scipy_t, mut ours_t) = (Vec::new(), Vec::new());
    let (mut scipy_pos, mut ours_pos) = (Vec::new(), Vec::new());
    for _ in 0..rounds {
        let (mut t, p) = run_scipy(&py, &script, &paper)?;
        scipy_t.push(median(&mut t));
        scipy_pos = p;
        let (s, p) = run_cli(&cli, &paper, true)?;
        ours_t.push(s / cfg.cases as f64);
        ours_pos = p;
    }
    let (s, o) = (median(&mut scipy_t), median(&mut ours_t));
    let _ = writeln!(
        md,
        "| paper (P = 8, M = 10), per case of {} | {:.3} ms | {:.1} µs | {:.0}× | {:.1e} m |",
        cfg.cases,
        1e3 * s,
        1e6 * o,
        s / o,
        largest_difference(&scipy_pos, &ours_pos)
    );
    if cfg.large {
        for targets in [1000usize, 5000] {
            let sc = Scenario::random(
                &RandomScenario {
                    targets,
                    ..Default::default()
                },
                7,
            )?;
            let obs = sc.observe(7)?;
            let ids: Vec<Option<String>> = (0..targets).map(|p| Some(format!("t{p}"))).collect();
            let case = serde_json::to_string(&json::case_json(&obs, &ids, json::RangeForm::RangeSums))?;
            let path = work.join(format!("p{targets}.json"));
            std::fs::write(&path, case + "\n")?;
            let (mut st, mut ot) = (Vec::new(), Vec::new());
            let (mut sp, mut op) = (Vec::new(), Vec::new());
            for _ in 0..rounds {
                let (t, p) = run_scipy(&py, &script, &path)?;
                st.push(t[0]);
                sp = p;
                let (s, p) = run_cli(&cli, &path, false)?;
                ot.push(s);
                op = p;
            }
            let (s, o) = (median(&mut st), median(&mut ot));
            let _ = writeln!(
                md,
                "| P = {targets}, M = 10 | {:.1} ms | {:.1} ms | {:.1}× | {:.1e} m |",
                1e3 * s,
                1e3 * o,
                s / o,
                largest_difference(&sp, &op)
            );
        }
    }
    Ok(md)
}
