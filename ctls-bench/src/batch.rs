//! The batch time of the command-line tool: `ctls-radar locate --batch` on
//! simulated paper cases, run as a child process (process start, reading
//! the file and writing every result included), the minimum and median of
//! several rounds.
//!
//! Builds given together are run alternately, round by round, so that they
//! share this VM's drifts; compare them in one run, not across runs.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use ctls_radar::{Scenario, io as json};

use crate::BoxResult;

/// What to run.
#[derive(Debug, Clone)]
pub struct BatchConfig {
    /// The `ctls-radar` binaries to time (empty: the one beside this
    /// executable).
    pub cli: Vec<PathBuf>,
    /// Paper cases in the batch (seeds 1 to `cases`).
    pub cases: usize,
    /// Timed rounds per binary and thread count.
    pub rounds: usize,
    /// Worker threads (`--jobs`), each timed.
    pub jobs: Vec<usize>,
}

/// Writes `cases` paper cases as JSON Lines, one per seed from 1: the
/// lines `ctls-radar simulate --scenario paper --seed s` prints.
pub fn write_cases(path: &Path, cases: usize) -> BoxResult<()> {
    let scenario = Scenario::paper();
    let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
    for seed in 1..=cases as u64 {
        let obs = scenario.observe(seed)?;
        let ids: Vec<Option<String>> = (0..obs.target_count())
            .map(|p| Some(format!("t{}", p + 1)))
            .collect();
        let case = json::case_json(
            &obs,
            &ids,
            json::RangeForm::Delays {
                speed_of_light: scenario.speed_of_light,
            },
        );
        serde_json::to_writer(&mut out, &case)?;
        out.write_all(b"\n")?;
    }
    out.flush()?;
    Ok(())
}

pub(crate) fn default_cli() -> BoxResult<PathBuf> {
    let exe = std::env::current_exe()?;
    let cli = exe.with_file_name(format!("ctls-radar{}", std::env::consts::EXE_SUFFIX));
    if cli.is_file() {
        Ok(cli)
    } else {
        Err(format!(
            "no ctls-radar beside {}: build it first (cargo build --profile dist -p ctls-radar) \
             and pass --cli target/dist/ctls-radar",
            exe.display()
        )
        .into())
    }
}

/// One timed `locate --batch` run (s).
fn time_once(cli: &Path, input: &Path, jobs: usize) -> BoxResult<f64> {
    let start = Instant::now();
    let status = Command::new(cli)
        .args(["locate", "--batch", "--jobs", &jobs.to_string()])
        .arg(input)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()?;
    let seconds = start.elapsed().as_secs_f64();
    // 1: a case did not converge, which is a result, not a failure.
    match status.code() {
        Some(0 | 1) => Ok(seconds),
        _ => Err(format!("{} locate --batch failed ({status})", cli.display()).into()),
    }
}

/// The median (sorts `v`).
pub(crate) fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Runs the measurement and returns its markdown table.
pub fn run(cfg: &BatchConfig) -> BoxResult<String> {
    if cfg.cases == 0 || cfg.rounds == 0 || cfg.jobs.is_empty() || cfg.jobs.contains(&0) {
        return Err("--cases, --rounds and every --jobs must be at least 1".into());
    }
    let clis = if cfg.cli.is_empty() {
        vec![default_cli()?]
    } else {
        cfg.cli.clone()
    };
    let input = std::env::temp_dir().join(format!("ctls-bench-batch-{}.jsonl", std::process::id()));
    write_cases(&input, cfg.cases)?;
    let result = measure(&clis, &input, cfg);
    let _ = std::fs::remove_file(&input);
    result
}

fn measure(clis: &[PathBuf], input: &Path, cfg: &BatchConfig) -> BoxResult<String> {
    // One untimed run each: the file in the page cache, the binary loaded.
    for cli in clis {
        time_once(cli, input, cfg.jobs[0])?;
    }
    let mut times = vec![vec![Vec::with_capacity(cfg.rounds); cfg.jobs.len()]; clis.len()];
    for _ in 0..cfg.rounds {
        for (b, cli) in clis.iter().enumerate() {
            for (k, &jobs) in cfg.jobs.iter().enumerate() {
                times[b][k].push(time_once(cli, input, jobs)?);
            }
        }
    }
    let mut s = String::new();
    writeln!(
        s,
        "`ctls-radar locate --batch` on {} paper cases (seeds 1–{}), whole process, {} rounds \
         run alternately, {}.\n",
        cfg.cases,
        cfg.cases,
        cfg.rounds,
        crate::scale::cpu_model()
    )?;
    writeln!(
        s,
        "| binary | threads | min | median | per case (min) | per case (median) |"
    )?;
    writeln!(s, "|---|---|---|---|---|---|")?;
    for (b, cli) in clis.iter().enumerate() {
        for (k, &jobs) in cfg.jobs.iter().enumerate() {
            let t = &mut times[b][k];
            let min = t.iter().copied().fold(f64::INFINITY, f64::min);
            let med = median(t);
            let per = |v: f64| 1e6 * v / cfg.cases as f64;
            writeln!(
                s,
                "| {} | {jobs} | {:.1} ms | {:.1} ms | {:.1} µs | {:.1} µs |",
                cli.display(),
                1e3 * min,
                1e3 * med,
                per(min),
                per(med)
            )?;
        }
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The runner's cases are the command line's own `simulate` output, so
    /// that its timings are of the documented input.
    #[test]
    fn cases_are_the_simulated_paper_cases() {
        let dir = std::env::temp_dir().join(format!("ctls-bench-batch-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let path = dir.join("cases.jsonl");
        write_cases(&path, 3).expect("written");
        let text = std::fs::read_to_string(&path).expect("read");
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3);
        for (seed, line) in (1..).zip(&lines) {
            let json::Parsed { case: obs, ids, .. } = json::parse(line).expect("a valid case");
            let expected = Scenario::paper().observe(seed).expect("valid scenario");
            assert_eq!(obs.target_count(), expected.target_count());
            assert_eq!(ids[0].as_deref(), Some("t1"));
            for (a, b) in obs.targets().iter().zip(expected.targets()) {
                // Delays in seconds and back (u = c·τ + d, τ printed to the
                // shortest round trip, read back within an ulp): a few
                // roundings of u, d and c·τ, 10⁻¹² relative at most.
                let (a, b) = (a.sighting(), b.sighting());
                for (u, v) in a
                    .bistatic_range
                    .iter()
                    .flatten()
                    .zip(b.bistatic_range.iter().flatten())
                {
                    let (u, v) = (u.value, v.value);
                    assert!((u - v).abs() <= 1e-12 * v.abs(), "{u} against {v}");
                }
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn median_of_even_and_odd_counts() {
        // Exact: the middle values themselves, and a half-sum of two.
        assert_eq!(median(&mut [3.0, 1.0, 2.0]).to_bits(), 2.0f64.to_bits());
        assert_eq!(median(&mut [4.0, 1.0, 2.0, 3.0]).to_bits(), 2.5f64.to_bits());
    }
}
