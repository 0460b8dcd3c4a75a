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

use ctls_radar::{RandomScenario, Scenario, io as json};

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
    /// Also the P = 100, 1000, 5000 and 10 000 cases (M = 10).
    pub large: bool,
    /// Also count instructions (callgrind, whole process, one thread) on
    /// the first [`COUNTED_CASES`] paper cases, by stage.
    pub instructions: bool,
}

/// The entries of [`STAGES`] that do not nest in another: reading, the
/// estimator, the result's fields.
const TOP_LEVEL: [usize; 3] = [0, 1, 8];

/// Paper cases whose instructions are counted.
pub const COUNTED_CASES: usize = 200;

/// The stages counted, by the function that runs each (inclusive counts;
/// the stages of the pipeline nest inside it).
const STAGES: [(&str, &str); 9] = [
    ("reading the case (JSON to a case)", "ctls_radar::io::read::parse"),
    ("the default estimator", "ctls_radar::estimate::plan::locate_in"),
    (
        "· the paper's pipeline",
        "ctls_radar::estimate::pipeline::PipelinePlan::run",
    ),
    ("· · LS start", "ctls_radar::estimate::start::LsStart::run"),
    ("· · CTLS Newton", "ctls_radar::estimate::ctls::CtlsStep::run"),
    ("· · dependent LS", "ctls_radar::estimate::dls::DependentLs::run"),
    ("· the ML solves", "ctls_radar::estimate::ml::solve"),
    (
        "· · the covariance",
        "ctls_core::solver::system::NormalSystem>::into_covariance",
    ),
    (
        "the result's fields (estimate to JSON values)",
        "ctls_radar::io::write::result_json",
    ),
];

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

/// One timed `locate` (`--batch --jobs <jobs>` for several cases) as a
/// child process, with its positions.
fn run_cli(cli: &Path, input: &Path, batch: Option<usize>) -> BoxResult<(f64, Positions)> {
    let mut cmd = Command::new(cli);
    cmd.arg("locate");
    if let Some(jobs) = batch {
        cmd.args(["--batch", "--jobs", &jobs.to_string()]);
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

/// Instructions of one `ctls-radar locate --batch --jobs 1` of `input`
/// under callgrind: the whole process and, per entry of [`STAGES`], the
/// inclusive count of its function. `None` without valgrind.
fn count_instructions(cli: &Path, input: &Path, out: &Path) -> BoxResult<Option<(u64, Vec<u64>)>> {
    let status = Command::new("valgrind")
        .arg("--tool=callgrind")
        .arg(format!("--callgrind-out-file={}", out.display()))
        .arg(cli)
        .args(["locate", "--batch", "--jobs", "1"])
        .arg(input)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status();
    match status {
        Ok(s) if matches!(s.code(), Some(0 | 1)) => {}
        Ok(s) => return Err(format!("valgrind {} locate failed ({s})", cli.display()).into()),
        Err(_) => return Ok(None),
    }
    let annotated = Command::new("callgrind_annotate")
        .args(["--inclusive=yes", "--threshold=100"])
        .arg(out)
        .output()?;
    if !annotated.status.success() {
        return Err("callgrind_annotate failed".into());
    }
    let text = String::from_utf8_lossy(&annotated.stdout);
    // Lines `   1,234 (12.3%)  file:function [binary]`: the count of a
    // function is the largest of the lines that name it (the others are
    // the parts of it inlined from other files).
    let count_of = |line: &str| -> Option<u64> {
        let first = line.split_whitespace().next()?;
        first.replace(',', "").parse().ok()
    };
    let total = text
        .lines()
        .find(|l| l.contains("PROGRAM TOTALS"))
        .and_then(count_of)
        .ok_or("no total in the callgrind output")?;
    let stages = STAGES
        .iter()
        .map(|(_, function)| {
            text.lines()
                .filter(|l| l.contains(function))
                .filter_map(count_of)
                .max()
                .unwrap_or(0)
        })
        .collect();
    Ok(Some((total, stages)))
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
    // The paper cases: per case, over the batch, on one thread and on two
    // (scipy on one either way).
    let paper = work.join("paper.jsonl");
    write_cases(&paper, cfg.cases)?;
    let (mut scipy_t, mut ours_t, mut ours_t2) = (Vec::new(), Vec::new(), Vec::new());
    let (mut scipy_pos, mut ours_pos) = (Vec::new(), Vec::new());
    for _ in 0..rounds {
        let (mut t, p) = run_scipy(&py, &script, &paper)?;
        scipy_t.push(median(&mut t));
        scipy_pos = p;
        let (s, p) = run_cli(&cli, &paper, Some(1))?;
        ours_t.push(s / cfg.cases as f64);
        ours_pos = p;
        let (s, _) = run_cli(&cli, &paper, Some(2))?;
        ours_t2.push(s / cfg.cases as f64);
    }
    let s = median(&mut scipy_t);
    for (threads, ours) in [("one thread", &mut ours_t), ("two threads", &mut ours_t2)] {
        let o = median(ours);
        let _ = writeln!(
            md,
            "| paper (P = 8, M = 10), per case of {}, {threads} | {:.3} ms | {:.1} µs | {:.0}× | {:.1e} m |",
            cfg.cases,
            1e3 * s,
            1e6 * o,
            s / o,
            largest_difference(&scipy_pos, &ours_pos)
        );
    }
    if cfg.large {
        let (mut per_target, mut instructions) = (Vec::new(), Vec::new());
        for targets in [100usize, 1000, 5000, 10_000] {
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
                // A single process of tens of milliseconds: three per round,
                // so that one disturbed start does not make the median.
                for _ in 0..3 {
                    let (s, p) = run_cli(&cli, &path, None)?;
                    ot.push(s);
                    op = p;
                }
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
            per_target.push((targets, o / targets as f64));
            if cfg.instructions
                && let Some((total, _)) = count_instructions(&cli, &path, &work.join("callgrind-large.out"))?
            {
                instructions.push((targets, total as f64 / targets as f64));
            }
        }
        let (lo, hi) = per_target
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(a, b), &(_, v)| (a.min(v), b.max(v)));
        let list: Vec<String> = per_target
            .iter()
            .map(|&(p, v)| format!("{:.1} µs at P = {p}", 1e6 * v))
            .collect();
        let _ = writeln!(
            md,
            "\nctls-radar's whole-process time per target: {}; the largest over the smallest {:.2}×.",
            list.join(", "),
            hi / lo
        );
        if !instructions.is_empty() {
            let (lo, hi) = instructions
                .iter()
                .fold((f64::INFINITY, 0.0f64), |(a, b), &(_, v)| (a.min(v), b.max(v)));
            let list: Vec<String> = instructions
                .iter()
                .map(|&(p, v)| format!("{:.0}k at P = {p}", v / 1e3))
                .collect();
            let _ = writeln!(
                md,
                "Its instructions per target (callgrind, whole process): {}; the largest over the smallest {:.2}×.",
                list.join(", "),
                hi / lo
            );
        }
    }
    if cfg.instructions {
        let counted = work.join("counted.jsonl");
        write_cases(&counted, COUNTED_CASES)?;
        match count_instructions(&cli, &counted, &work.join("callgrind.out"))? {
            None => md.push_str("\n(valgrind not found: no instruction counts.)\n"),
            Some((total, stages)) => {
                let per = |n: u64| n as f64 / COUNTED_CASES as f64;
                let _ = writeln!(
                    md,
                    "\nInstructions per paper case (callgrind, `locate --batch --jobs 1`, {COUNTED_CASES} cases, whole \
                     process): **{:.0}k**.\n\n| stage | k instructions per case | share |\n|---|---|---|",
                    per(total) / 1e3
                );
                // A stage whose function the build inlined away (whole-program
                // optimisation: the `dist` profile) has no count of its own.
                for ((name, _), &n) in STAGES.iter().zip(&stages) {
                    if n == 0 {
                        let _ = writeln!(md, "| {name} | — (inlined) | — |");
                    } else {
                        let _ = writeln!(
                            md,
                            "| {name} | {:.1} | {:.1} % |",
                            per(n) / 1e3,
                            100.0 * n as f64 / total as f64
                        );
                    }
                }
                if TOP_LEVEL.iter().all(|&k| stages[k] > 0) {
                    let outside = total.saturating_sub(TOP_LEVEL.iter().map(|&k| stages[k]).sum());
                    let _ = writeln!(
                        md,
                        "| the rest (process, reading the file, writing the results) | {:.1} | {:.1} % |",
                        per(outside) / 1e3,
                        100.0 * outside as f64 / total as f64
                    );
                } else {
                    md.push_str("\n(Inlined stages: split the count on a `release` build.)\n");
                }
            }
        }
    }
    Ok(md)
}
