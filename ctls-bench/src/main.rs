//! `ctls-bench`: the seed paper's experiments (`paper`), the scaling
//! study (`scale`) and the command line's batch time (`batch`).
//!
//! `cargo run --release -p ctls-bench -- paper [--quick] [--out DIR]`

mod ambiguity;
mod batch;
mod detections;
mod estimators;
mod excerpts;
mod inprocess;
mod montecarlo;
mod paper;
mod plot;
mod registration;
mod rounding;
mod scale;
mod scipy;
mod structured;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// The runners' result: any error ends the command with its message.
type BoxResult<T> = Result<T, Box<dyn std::error::Error>>;

// The allocator the `ctls-radar` tool ships with, so that the timings are
// the tool's (the estimators' many short-lived vectors, and at large P the
// megabyte-sized systems of every stage, are served faster than by the
// system allocator: 79 against 88 ms at P = 5000 with JSON).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(
    name = "ctls-bench",
    about = "The seed paper's experiments and the solver benchmarks"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Reproduce the paper's §4: CSV, SVG figures and summary.md.
    Paper {
        /// A smoke-sized run (20 runs, fewer sweep points).
        #[arg(long)]
        quick: bool,
        /// Output directory.
        #[arg(long, default_value = "out/paper")]
        out: PathBuf,
        /// Monte Carlo runs per point (default 200, or 20 with --quick).
        #[arg(long)]
        runs: Option<usize>,
        /// Move every measurement of every draw one ulp (to see which
        /// results rounding alone decides).
        #[arg(long, value_enum, default_value_t)]
        nudge: montecarlo::Nudge,
    },
    /// Registration speed: time per (scan, target) of a window of 100
    /// scans of 50 tracks against one scan, the robust loss against the
    /// plain one (one thread, medians).
    Registration {
        /// A 20-scan window instead of 100.
        #[arg(long)]
        quick: bool,
    },
    /// Time and peak memory against P and M, dense against structured.
    Scale {
        /// Fewer sizes (P up to 1000).
        #[arg(long)]
        quick: bool,
    },
    /// The command-line tool's batch time per paper case (`ctls-radar
    /// locate --batch` as a child process; build it first, e.g. `cargo
    /// build --profile dist -p ctls-radar`).
    Batch {
        /// `ctls-radar` binaries to time, alternately (default: the one
        /// beside this executable).
        #[arg(long)]
        cli: Vec<PathBuf>,
        /// Paper cases in the batch.
        #[arg(long, default_value_t = 2000)]
        cases: usize,
        /// Timed rounds per binary and thread count.
        #[arg(long, default_value_t = 20)]
        rounds: usize,
        /// Worker threads to time (`--jobs`; repeat for several).
        #[arg(long, default_values_t = [1, 2])]
        jobs: Vec<usize>,
    },
    /// The command line against scipy `least_squares`, side by side on the
    /// same cases (installs numpy and scipy into `target/scipy-venv`).
    Scipy {
        /// The `ctls-radar` binary (default: the one beside this executable).
        #[arg(long)]
        cli: Option<PathBuf>,
        /// Paper cases (in one batch: the process start is amortised).
        #[arg(long, default_value_t = 2000)]
        cases: usize,
        /// Rounds of each measurement (medians are reported).
        #[arg(long, default_value_t = 3)]
        rounds: usize,
        /// Only the paper cases (not P = 1000 and 5000).
        #[arg(long)]
        small: bool,
        /// Also count the CLI's instructions by stage (callgrind, 200
        /// paper cases).
        #[arg(long)]
        instructions: bool,
    },
    /// How far the golden cases' results are determined by their inputs
    /// (one-ulp nudges of every input number), and how a build's results
    /// differ from a reference build's there.
    Rounding {
        /// The `ctls-radar` binary (default: the one beside this executable).
        #[arg(long)]
        cli: Option<PathBuf>,
        /// A reference `ctls-radar` binary to compare with.
        #[arg(long)]
        base: Option<PathBuf>,
        /// The relative tolerance.
        #[arg(long, default_value_t = 1e-9)]
        tolerance: f64,
    },
    /// The table cells of a study summary that differ in other summaries
    /// (e.g. of runs with `paper --nudge up` and `--nudge down`).
    CompareSummaries {
        /// The reference `summary.md`.
        base: PathBuf,
        /// The summaries to compare with it (named by their directories).
        others: Vec<PathBuf>,
    },
    /// ctls-core beyond radar: errors-in-variables ARX and Hankel linear
    /// prediction at n = 10²…10⁵ (sparse against dense), the circle fit
    /// with two noise terms per row against one.
    Structured {
        /// Sizes up to 10³ and fewer runs.
        #[arg(long)]
        quick: bool,
        /// One JSON object per row instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// One configuration of `structured` (run in a child process).
    #[command(hide = true)]
    StructuredOne {
        #[arg(long)]
        problem: String,
        #[arg(long)]
        n: usize,
        #[arg(long)]
        path: String,
        #[arg(long)]
        runs: usize,
    },
    /// The in-process solve time of one planar case (JSON file): the
    /// baseline of the Python package's `locate_arrays` (`ctls-py/bench.py`).
    #[command(hide = true)]
    InProcess {
        /// The case.
        #[arg(long)]
        case: PathBuf,
        /// Timed solves.
        #[arg(long, default_value_t = 10)]
        rounds: usize,
    },
    /// One configuration of `scale` (run in a child process).
    #[command(hide = true)]
    ScaleOne {
        #[arg(long)]
        targets: usize,
        #[arg(long)]
        transmitters: usize,
        #[arg(long)]
        solver: String,
        #[arg(long)]
        json: bool,
        #[arg(long, default_value_t = 2)]
        dim: usize,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Paper {
            quick,
            out,
            runs,
            nudge,
        } => {
            let cfg = paper::PaperConfig {
                runs: runs.unwrap_or(if quick { 20 } else { 200 }),
                quick,
                out: out.clone(),
                nudge,
            };
            match paper::run(&cfg) {
                Ok(summary) => {
                    println!("{summary}");
                    eprintln!("wrote {}", out.join("summary.md").display());
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::from(2)
                }
            }
        }
        Command::Scale { quick } => print_or_fail(scale::run(quick)),
        Command::Rounding { cli, base, tolerance } => print_or_fail(
            cli.map_or_else(batch::default_cli, Ok)
                .and_then(|cli| rounding::run(&rounding::RoundingConfig { cli, base, tolerance })),
        ),
        Command::CompareSummaries { base, others } => {
            print_or_fail(rounding::compare_summaries(&base, &others))
        }
        Command::Structured { quick, json } => print_or_fail(structured::run(quick, json)),
        Command::StructuredOne {
            problem,
            n,
            path,
            runs,
        } => print_or_fail(
            structured::measure_one(&problem, n, &path, runs).and_then(|m| Ok(serde_json::to_string(&m)?)),
        ),
        Command::InProcess { case, rounds } => print_or_fail(inprocess::time_case(&case, rounds)),
        Command::Registration { quick } => print_or_fail(registration::speed_table(quick)),
        Command::Batch {
            cli,
            cases,
            rounds,
            jobs,
        } => print_or_fail(batch::run(&batch::BatchConfig {
            cli,
            cases,
            rounds,
            jobs,
        })),
        Command::Scipy {
            cli,
            cases,
            rounds,
            small,
            instructions,
        } => print_or_fail(scipy::run(&scipy::ScipyConfig {
            cli,
            cases,
            rounds,
            large: !small,
            instructions,
        })),
        Command::ScaleOne {
            targets,
            transmitters,
            solver,
            json,
            dim,
        } => print_or_fail(
            if dim == 3 {
                scale::measure_one_3d(targets, transmitters)
            } else {
                scale::measure_one(targets, transmitters, solver == "dense", json)
            }
            .and_then(|m| Ok(serde_json::to_string(&m)?)),
        ),
    }
}

/// Prints a command's output, or its error (exit code 2).
fn print_or_fail(result: BoxResult<String>) -> ExitCode {
    match result {
        Ok(text) => {
            println!("{text}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
