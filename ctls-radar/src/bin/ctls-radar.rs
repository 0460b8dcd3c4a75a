//! `ctls-radar`: passive-radar localisation with bias registration from
//! the command line. The contract is `docs/cli.md`.

use std::io::{BufRead, Read, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand, ValueEnum};
use ctls_radar::command::{
    LocateSettings, Locator, LossKind, ScenarioKind, SimulateAltitude, SimulateSettings, crlb, one_line,
    simulate,
};
use ctls_radar::ctls_core::{Weighting, Workspace};
use ctls_radar::io::ResultJson;
use ctls_radar::{DoaForm, Estimator, Refinement};
use rayon::prelude::*;
use serde::Serialize;

// The estimators allocate many small, short-lived vectors; mimalloc serves
// them faster than the system allocator (about 4 % of a paper case).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(
    name = "ctls-radar",
    version,
    about = "Passive-radar DOA/TDOA localisation with bias registration (CTLS)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Estimate positions and biases: one JSON case in, one result out.
    Locate(LocateArgs),
    /// Write one noisy case of a scenario (a valid `locate` input).
    Simulate(SimulateArgs),
    /// The Cramér–Rao bound of a case at its truth (a case written by
    /// `simulate --truth`).
    Crlb(CrlbArgs),
}

#[derive(Args)]
struct CrlbArgs {
    /// The case with its `truth` (JSON), or `-` / nothing for standard
    /// input.
    file: Option<PathBuf>,
    /// Indent the output.
    #[arg(long)]
    pretty: bool,
}

#[derive(Clone, Copy, ValueEnum)]
enum EstimatorArg {
    /// The paper's pipeline, then the exact-model ML refinement (with the
    /// azimuth-ray fallback).
    Default,
    /// The paper's pipeline only (posterior CTLS + dependent LS).
    Pipeline,
    /// The azimuth-ray start, then the ML refinement (no pseudo-linear
    /// stage).
    Ml,
}

#[derive(Clone, Copy, ValueEnum)]
enum DoaFormArg {
    /// sin(θ − Δθ)x − cos(θ − Δθ)y = 0: no singularity.
    Robust,
    /// The paper's eq. 6: singular at azimuth ±π/2.
    Tan,
}

#[derive(Clone, Copy, ValueEnum)]
enum WeightingArg {
    /// W = Q, the noise covariance (maximum likelihood).
    Ml,
    /// The paper's Frobenius weighting W = G⁻¹.
    Frobenius,
}

#[derive(Clone, Copy, ValueEnum)]
enum RefinementArg {
    /// The paper's dependent LS with the sign choice.
    DependentLs,
    /// CTLS with R = ‖r‖ substituted.
    EliminateRange,
}

#[derive(Args)]
struct LocateArgs {
    /// The case (JSON), or `-` / nothing for standard input; with
    /// `--batch`, a JSON Lines file.
    file: Option<PathBuf>,
    /// Solve every line of a JSON Lines file independently.
    #[arg(long)]
    batch: bool,
    /// Which estimator.
    #[arg(long, value_enum, default_value = "default")]
    estimator: EstimatorArg,
    /// Form of the DOA equation in the pipeline.
    #[arg(long, value_enum, default_value = "robust")]
    doa_form: DoaFormArg,
    /// Weighting of the pipeline's CTLS cost.
    #[arg(long, value_enum, default_value = "ml")]
    weighting: WeightingArg,
    /// How the pipeline re-imposes R = ‖r‖.
    #[arg(long, value_enum, default_value = "dependent-ls")]
    refinement: RefinementArg,
    /// The paper as printed: tan form, Frobenius weighting, unweighted LS
    /// start, no ML refinement (overrides the three options above).
    #[arg(long)]
    paper: bool,
    /// Do not fall back to the azimuth-ray start when the pipeline fails.
    #[arg(long)]
    no_fallback: bool,
    /// Answer for a target whose mirror image fits almost as well (the
    /// better image, `ambiguous` and `alternative` in the output) instead
    /// of exit 2.
    #[arg(long)]
    allow_ambiguous: bool,
    /// Worker threads for `--batch` (default: all cores; each case is
    /// solved on one thread).
    #[arg(long)]
    jobs: Option<usize>,
    /// Indent the output (single case only).
    #[arg(long)]
    pretty: bool,
    /// Loss on the whitened residuals in the ML refinement (robust ones
    /// for multipath ghosts).
    #[arg(long, value_enum, default_value = "linear")]
    loss: LossArg,
    /// Scale of a robust loss, in σ (default 1.5 for Huber, 2.4 for
    /// Cauchy).
    #[arg(long)]
    loss_scale: Option<f64>,
    /// Add each target's whitened residuals to the output.
    #[arg(long)]
    residuals: bool,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum LossArg {
    /// e²: maximum likelihood under Gaussian noise.
    Linear,
    /// Huber's loss.
    Huber,
    /// Cauchy's loss.
    Cauchy,
}

#[derive(Clone, Copy, ValueEnum)]
enum ScenarioArg {
    /// The paper's §4 scenario (`ctls-radar/data/paper.json`).
    Paper,
    /// A random scenario with the paper's settings and the given sizes.
    Random,
}

#[derive(Args)]
struct SimulateArgs {
    /// Which scenario.
    #[arg(long, value_enum)]
    scenario: ScenarioArg,
    /// Seed of the noise (and, for `random`, of the geometry).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Azimuth noise standard deviation (rad).
    #[arg(long)]
    azimuth_std: Option<f64>,
    /// Delay noise standard deviation (s).
    #[arg(long)]
    tdoa_std: Option<f64>,
    /// Transmitters of a random scenario.
    #[arg(long, default_value_t = 10)]
    transmitters: usize,
    /// Targets of a random scenario.
    #[arg(long, default_value_t = 8)]
    targets: usize,
    /// Write range sums (`bistatic_range`) instead of delays (`tdoa`).
    #[arg(long)]
    ranges: bool,
    /// Also write the truth (an extra `truth` field `locate` ignores).
    #[arg(long)]
    truth: bool,
    /// Dimension of the case: 3 puts the illuminators on masts (15–540 m)
    /// and the targets at 1.5–11 km, with elevations.
    #[arg(long, default_value_t = 2)]
    dim: u8,
    /// Elevation noise σ in 3D (rad; default the azimuth's).
    #[arg(long)]
    elevation_std: Option<f64>,
    /// No elevations in 3D.
    #[arg(long)]
    no_elevation: bool,
    /// No azimuths.
    #[arg(long)]
    no_azimuth: bool,
    /// Heights in 3D: not given, known exactly, or measured with
    /// `--altitude-std`.
    #[arg(long, value_enum, default_value = "none")]
    altitude: AltitudeArg,
    /// σ of a measured altitude (m).
    #[arg(long, default_value_t = 30.0)]
    altitude_std: f64,
    /// Probability that a range sum is missing (pattern drawn from the seed).
    #[arg(long, default_value_t = 0.0)]
    missing_rate: f64,
    /// Range-sum σ differs by illuminator, from σ/K to σ·K.
    #[arg(long)]
    noise_spread: Option<f64>,
    /// In 3D, every sensor on the ground plane z = 0.
    #[arg(long)]
    coplanar: bool,
    /// Scans of the targets as tracks flying level at constant velocity
    /// (angle biases then per track).
    #[arg(long, default_value_t = 1)]
    scans: usize,
    /// Time between scans (s).
    #[arg(long, default_value_t = 10.0)]
    interval: f64,
    /// The first K targets (tracks) are references of known position.
    #[arg(long, default_value_t = 0)]
    references: usize,
    /// σ of a reference's reported position (m; default exact).
    #[arg(long)]
    reference_std: Option<f64>,
    /// Probability that a range sum is a multipath ghost (300–3000 m of
    /// extra path).
    #[arg(long, default_value_t = 0.0)]
    ghost_rate: f64,
    /// Write positions as [lat, lon, h] on WGS84, the receiver at
    /// `LAT,LON,H` (3D only).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    geodetic: Option<Vec<f64>>,
    /// Write angles in degrees.
    #[arg(long)]
    degrees: bool,
    /// Write azimuths clockwise from north.
    #[arg(long)]
    compass: bool,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum AltitudeArg {
    /// Not given.
    None,
    /// Known exactly.
    Exact,
    /// Measured with `--altitude-std`.
    Measured,
}

/// Outcome of one case, ordered by severity (the exit code).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Outcome {
    Converged = 0,
    NotConverged = 1,
    Invalid = 2,
}

fn locate_settings(args: &LocateArgs) -> LocateSettings {
    let mut s = LocateSettings::default();
    s.estimator = match args.estimator {
        EstimatorArg::Default => Estimator::Default,
        EstimatorArg::Pipeline => Estimator::Pipeline,
        EstimatorArg::Ml => Estimator::Ml,
    };
    s.doa_form = match args.doa_form {
        DoaFormArg::Robust => DoaForm::Robust,
        DoaFormArg::Tan => DoaForm::Tan,
    };
    s.weighting = match args.weighting {
        WeightingArg::Ml => Weighting::MaximumLikelihood,
        WeightingArg::Frobenius => Weighting::Frobenius,
    };
    s.refinement = match args.refinement {
        RefinementArg::DependentLs => Refinement::DependentLs,
        RefinementArg::EliminateRange => Refinement::EliminateRange,
    };
    s.paper = args.paper;
    s.fallback = !args.no_fallback;
    s.allow_ambiguous = args.allow_ambiguous;
    s.loss = match args.loss {
        LossArg::Linear => LossKind::Linear,
        LossArg::Huber => LossKind::Huber,
        LossArg::Cauchy => LossKind::Cauchy,
    };
    s.loss_scale = args.loss_scale;
    s.residuals = args.residuals;
    s
}

/// Solves one case; the error is the one-line message.
fn solve(text: &str, locator: &Locator, workspace: &mut Workspace) -> Result<(ResultJson, Outcome), String> {
    let located = locator.locate(text, workspace).map_err(|e| e.to_string())?;
    let outcome = if located.converged {
        Outcome::Converged
    } else {
        Outcome::NotConverged
    };
    Ok((located.result, outcome))
}

fn read_input(file: Option<&PathBuf>) -> Result<String, String> {
    let mut text = String::new();
    match file {
        Some(p) if p.as_os_str() != "-" => {
            text = std::fs::read_to_string(p).map_err(|e| format!("cannot read {}: {e}", p.display()))?;
        }
        _ => {
            std::io::stdin()
                .read_to_string(&mut text)
                .map_err(|e| format!("cannot read standard input: {e}"))?;
        }
    }
    Ok(text)
}

fn run_locate(args: &LocateArgs) -> Outcome {
    let locator = match Locator::new(&locate_settings(args)) {
        Ok(l) => l,
        Err(e) => {
            eprintln!("error: {e}");
            return Outcome::Invalid;
        }
    };
    if args.batch {
        return run_batch(args, &locator);
    }
    let text = match read_input(args.file.as_ref()) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("error: {}", one_line(&e));
            return Outcome::Invalid;
        }
    };
    match solve(&text, &locator, &mut Workspace::new()) {
        Ok((out, outcome)) => {
            let written = if args.pretty {
                serde_json::to_string_pretty(&out)
            } else {
                serde_json::to_string(&out)
            };
            match written.map_err(|e| e.to_string()).and_then(|s| write_stdout(&s)) {
                Ok(()) => outcome,
                Err(e) => {
                    eprintln!("error: cannot write the result: {e}");
                    Outcome::Invalid
                }
            }
        }
        Err(e) => {
            eprintln!("error: {}", one_line(&e));
            Outcome::Invalid
        }
    }
}

/// Lines solved between two writes: enough to keep every core busy, few
/// enough that memory stays small and is reused (a batch held whole costs
/// its size in fresh pages, a tenth of the run in the kernel).
const BATCH_CHUNK: usize = 256;

/// One line of a batch: its input, its result line, and the outcome.
#[derive(Debug)]
struct BatchSlot {
    input: Vec<u8>,
    output: Vec<u8>,
    outcome: Result<Outcome, String>,
}

impl Default for BatchSlot {
    fn default() -> Self {
        Self {
            input: Vec::new(),
            output: Vec::new(),
            outcome: Ok(Outcome::Converged),
        }
    }
}

/// One JSON Lines input line: `Err` for a blank line or invalid UTF-8, so
/// that it still gets its output line.
fn batch_line(raw: &[u8]) -> Result<&str, String> {
    let line = std::str::from_utf8(raw).map_err(|e| format!("input: the line is not UTF-8 ({e})"))?;
    if line.trim().is_empty() {
        Err("empty line".to_string())
    } else {
        Ok(line)
    }
}

fn run_batch(args: &LocateArgs, locator: &Locator) -> Outcome {
    let mut input: Box<dyn BufRead> = match args.file.as_ref() {
        Some(p) if p.as_os_str() != "-" => match std::fs::File::open(p) {
            Ok(f) => Box::new(std::io::BufReader::new(f)),
            Err(e) => {
                eprintln!("error: cannot read {}: {e}", p.display());
                return Outcome::Invalid;
            }
        },
        _ => Box::new(std::io::stdin().lock()),
    };
    let pool = match args.jobs {
        Some(n) => match rayon::ThreadPoolBuilder::new().num_threads(n.max(1)).build() {
            Ok(pool) => Some(pool),
            Err(e) => {
                eprintln!("error: cannot start {n} worker threads: {e}");
                return Outcome::Invalid;
            }
        },
        None => None,
    };
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let mut worst = Outcome::Converged;
    let mut line_no = 0usize;
    // Each slot keeps its input line and its result line from chunk to
    // chunk: after the first chunk, reading and writing allocate nothing.
    let mut slots: Vec<BatchSlot> = (0..BATCH_CHUNK).map(|_| BatchSlot::default()).collect();
    loop {
        let mut filled = 0;
        while filled < BATCH_CHUNK {
            let raw = &mut slots[filled].input;
            raw.clear();
            match input.read_until(b'\n', raw) {
                Ok(0) => break,
                Ok(_) => {
                    for end in [b'\n', b'\r'] {
                        if raw.last() == Some(&end) {
                            raw.pop();
                        }
                    }
                    filled += 1;
                }
                Err(e) => {
                    eprintln!("error: cannot read the input: {e}");
                    return Outcome::Invalid;
                }
            }
        }
        if filled == 0 {
            break;
        }
        // Each worker also writes its result line: serialising afterwards on
        // one thread would leave the other cores idle for a tenth of the run.
        let mut work = || {
            // One workspace per worker: the solves of its cases share it.
            slots[..filled]
                .par_iter_mut()
                .for_each_init(Workspace::new, |workspace, slot| {
                    slot.output.clear();
                    let output = &mut slot.output;
                    slot.outcome = batch_line(&slot.input)
                        .and_then(|line| solve(line, locator, workspace))
                        .map(|(res, outcome)| {
                            if let Err(e) = serde_json::to_writer(&mut *output, &res) {
                                output.clear();
                                output.extend_from_slice(
                                    error_line(&format!("cannot write the result: {e}")).as_bytes(),
                                );
                            }
                            outcome
                        });
                })
        };
        match &pool {
            Some(pool) => pool.install(work),
            None => work(),
        }
        for slot in &mut slots[..filled] {
            line_no += 1;
            match std::mem::replace(&mut slot.outcome, Ok(Outcome::Converged)) {
                Ok(outcome) => worst = worst.max(outcome),
                Err(e) => {
                    worst = Outcome::Invalid;
                    let e = one_line(&e);
                    eprintln!("line {line_no}: {e}");
                    slot.output.clear();
                    slot.output.extend_from_slice(error_line(&e).as_bytes());
                }
            }
            if let Err(e) = out.write_all(&slot.output).and_then(|()| out.write_all(b"\n")) {
                return write_failure(&e, worst);
            }
        }
    }
    if let Err(e) = out.flush() {
        return write_failure(&e, worst);
    }
    worst
}

/// A reader that closed the pipe early is not an error of ours.
fn write_failure(e: &std::io::Error, outcome: Outcome) -> Outcome {
    if e.kind() == std::io::ErrorKind::BrokenPipe {
        outcome
    } else {
        eprintln!("error: cannot write the output: {e}");
        Outcome::Invalid
    }
}

fn write_stdout(s: &str) -> Result<(), String> {
    let mut out = std::io::stdout().lock();
    match writeln!(out, "{s}").and_then(|()| out.flush()) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        Err(e) => Err(e.to_string()),
    }
}

fn error_line(msg: &str) -> String {
    #[derive(Serialize)]
    struct ErrorLine<'a> {
        error: &'a str,
    }
    serde_json::to_string(&ErrorLine { error: msg })
        .unwrap_or_else(|_| "{\"error\":\"unprintable error\"}".into())
}

fn simulate_settings(args: &SimulateArgs) -> SimulateSettings {
    let mut s = SimulateSettings::default();
    s.scenario = match args.scenario {
        ScenarioArg::Paper => ScenarioKind::Paper,
        ScenarioArg::Random => ScenarioKind::Random,
    };
    s.seed = args.seed;
    s.azimuth_std = args.azimuth_std;
    s.tdoa_std = args.tdoa_std;
    s.transmitters = args.transmitters;
    s.targets = args.targets;
    s.ranges = args.ranges;
    s.truth = args.truth;
    s.dim = args.dim;
    s.elevation_std = args.elevation_std;
    s.no_elevation = args.no_elevation;
    s.no_azimuth = args.no_azimuth;
    s.altitude = match args.altitude {
        AltitudeArg::None => SimulateAltitude::None,
        AltitudeArg::Exact => SimulateAltitude::Exact,
        AltitudeArg::Measured => SimulateAltitude::Measured,
    };
    s.altitude_std = args.altitude_std;
    s.missing_rate = args.missing_rate;
    s.noise_spread = args.noise_spread;
    s.coplanar = args.coplanar;
    s.scans = args.scans;
    s.interval = args.interval;
    s.references = args.references;
    s.reference_std = args.reference_std;
    s.ghost_rate = args.ghost_rate;
    s.geodetic = args.geodetic.clone();
    s.degrees = args.degrees;
    s.compass = args.compass;
    s
}

fn run_simulate(args: &SimulateArgs) -> Result<(), String> {
    let text = simulate(&simulate_settings(args)).map_err(|e| e.to_string())?;
    write_stdout(&text)
}

fn run_crlb(args: &CrlbArgs) -> Result<(), String> {
    let text = read_input(args.file.as_ref())?;
    let bound = crlb(&text).map_err(|e| e.to_string())?;
    let written = if args.pretty {
        serde_json::to_string_pretty(&bound)
    } else {
        serde_json::to_string(&bound)
    };
    write_stdout(&written.map_err(|e| format!("cannot write the bound: {e}"))?)
}

fn exit_2_on_error(r: Result<(), String>) -> ExitCode {
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", one_line(&e));
            ExitCode::from(2)
        }
    }
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    match &cli.command {
        Command::Locate(args) => ExitCode::from(run_locate(args) as u8),
        Command::Simulate(args) => exit_2_on_error(run_simulate(args)),
        Command::Crlb(args) => exit_2_on_error(run_crlb(args)),
    }
}
