//! `ctls-radar`: passive-radar localisation with bias registration from
//! the command line. The contract is `docs/cli.md`.

use std::io::{BufRead, Read, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand, ValueEnum};
use ctls_radar::ctls_core::{Weighting, Workspace};
use ctls_radar::json::ParsedCase;
use ctls_radar::json::{self, CaseJson};
use ctls_radar::{
    AltitudeMode, DetectionOptions, DetectionScenario, Detections, Dimension, DoaForm, LocateOptions, Loss,
    NoiseLevels, PipelineOptions, RadarError, RandomScenario, ReferenceMode, Refinement, Scenario,
    locate_detections, locate_in,
};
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
}

#[derive(Clone, Copy, ValueEnum)]
enum Estimator {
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
    estimator: Estimator,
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

/// Everything a solve needs from the command line.
struct Run {
    options: LocateOptions,
    loss: Loss,
    residuals: bool,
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

impl SimulateArgs {
    /// Whether the case needs version 2 of the contract.
    fn version_2(&self) -> bool {
        self.dim != 2
            || self.no_azimuth
            || self.altitude != AltitudeArg::None
            || self.missing_rate > 0.0
            || self.noise_spread.is_some()
            || self.elevation_std.is_some()
            || self.coplanar
            || self.scans != 1
            || self.references > 0
            || self.reference_std.is_some()
            || self.ghost_rate > 0.0
            || self.geodetic.is_some()
            || self.degrees
            || self.compass
    }
}

/// Outcome of one case, ordered by severity (the exit code).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Outcome {
    Converged = 0,
    NotConverged = 1,
    Invalid = 2,
}

fn run_options(args: &LocateArgs) -> Result<Run, String> {
    let loss = match (args.loss, args.loss_scale) {
        (LossArg::Linear, None) => Loss::Linear,
        (LossArg::Linear, Some(_)) => return Err("--loss-scale: needs --loss huber or cauchy".into()),
        (LossArg::Huber, k) => Loss::Huber(k.unwrap_or(1.5)),
        (LossArg::Cauchy, k) => Loss::Cauchy(k.unwrap_or(2.4)),
    };
    if let Loss::Huber(k) | Loss::Cauchy(k) = loss
        && !(k.is_finite() && k > 0.0)
    {
        return Err(format!("--loss-scale: must be a positive number of σ, got {k}"));
    }
    Ok(Run {
        options: options(args),
        loss,
        residuals: args.residuals,
    })
}

fn options(args: &LocateArgs) -> LocateOptions {
    let pipeline = if args.paper {
        PipelineOptions::paper()
    } else {
        let mut pipeline = PipelineOptions::default();
        pipeline.doa_form = match args.doa_form {
            DoaFormArg::Robust => DoaForm::Robust,
            DoaFormArg::Tan => DoaForm::Tan,
        };
        pipeline.weighting = match args.weighting {
            WeightingArg::Ml => Weighting::MaximumLikelihood,
            WeightingArg::Frobenius => Weighting::Frobenius,
        };
        pipeline.refinement = match args.refinement {
            RefinementArg::DependentLs => Refinement::DependentLs,
            RefinementArg::EliminateRange => Refinement::EliminateRange,
        };
        pipeline
    };
    let (use_pipeline, ml_refinement) = match (args.estimator, args.paper) {
        (_, true) | (Estimator::Pipeline, _) => (true, false),
        (Estimator::Default, false) => (true, true),
        (Estimator::Ml, false) => (false, true),
    };
    let mut options = LocateOptions::default();
    options.pipeline = pipeline;
    options.use_pipeline = use_pipeline;
    options.ml_refinement = ml_refinement;
    options.fallback = !args.no_fallback;
    options.allow_ambiguous = args.allow_ambiguous;
    options
}

fn estimator_name(args: &LocateArgs) -> &'static str {
    match (args.paper, args.estimator) {
        (true, _) => "paper",
        (false, Estimator::Default) => "pipeline+ml",
        (false, Estimator::Pipeline) => "pipeline",
        (false, Estimator::Ml) => "ml",
    }
}

/// A result of either kind of case.
#[derive(Serialize)]
#[serde(untagged)]
enum Written {
    Planar(json::ResultJson),
    Detections(json::DetectionsResultJson),
}

/// Solves one case; the error is the one-line message.
fn solve(text: &str, run: &Run, name: &str, workspace: &mut Workspace) -> Result<(Written, Outcome), String> {
    let options = &run.options;
    let (case, ids, presentation) = json::parse_presented(text).map_err(|e| e.to_string())?;
    // A robust loss and the residuals are the detections estimator's.
    let case = match case {
        ParsedCase::Planar(obs) if !run.loss.is_linear() || run.residuals => {
            ParsedCase::Detections(Detections::from_observations(&obs))
        }
        other => other,
    };
    let (out, converged) = match case {
        ParsedCase::Planar(obs) => {
            let est = locate_in(&obs, options, workspace).map_err(|e: RadarError| e.to_string())?;
            let out = json::result_json(&obs, &ids, &est, name);
            let converged = out.diagnostics.converged;
            (Written::Planar(out), converged)
        }
        ParsedCase::Detections(case) => {
            if options.use_pipeline && !options.ml_refinement {
                return Err(format!(
                    "the paper's pipeline needs a 2D case with every azimuth and range sum present and one \
                     noise level per kind; this case has {}: use --estimator default or ml",
                    version_2_features(&case)
                ));
            }
            let mut o = DetectionOptions::default();
            o.solver = options.pipeline.solver.clone();
            o.allow_ambiguous = options.allow_ambiguous;
            o.loss = run.loss;
            let est = locate_detections(&case, &o).map_err(|e| e.to_string())?;
            let out = json::detections_result_json_in(&case, &ids, &est, "ml", &presentation, run.residuals);
            let converged = out.diagnostics.converged;
            (Written::Detections(out), converged)
        }
    };
    let outcome = if converged {
        Outcome::Converged
    } else {
        Outcome::NotConverged
    };
    Ok((out, outcome))
}

/// What a detections case has that the paper's pipeline cannot take.
fn version_2_features(case: &Detections) -> String {
    let mut v = Vec::new();
    if case.dimension() == Dimension::Three {
        v.push("3D positions");
    }
    let ts = case.targets();
    if ts.iter().any(|t| t.azimuth.is_none()) {
        v.push("targets without azimuth");
    }
    if ts.iter().any(|t| t.bistatic_range.iter().any(Option::is_none)) {
        v.push("missing range sums");
    }
    if ts.iter().any(|t| t.elevation.is_some() || t.altitude.is_some()) {
        v.push("elevations or altitudes");
    }
    if v.is_empty() {
        v.push("per-measurement noise");
    }
    v.join(", ")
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

fn one_line(msg: &str) -> String {
    msg.split_whitespace().collect::<Vec<_>>().join(" ")
}

fn run_locate(args: &LocateArgs) -> Outcome {
    let options = match run_options(args) {
        Ok(o) => o,
        Err(e) => {
            eprintln!("error: {}", one_line(&e));
            return Outcome::Invalid;
        }
    };
    let name = estimator_name(args);
    if args.batch {
        return run_batch(args, &options, name);
    }
    let text = match read_input(args.file.as_ref()) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("error: {}", one_line(&e));
            return Outcome::Invalid;
        }
    };
    match solve(&text, &options, name, &mut Workspace::new()) {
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

fn run_batch(args: &LocateArgs, options: &Run, name: &str) -> Outcome {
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
                        .and_then(|line| solve(line, options, name, workspace))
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

#[derive(Serialize)]
struct TruthJson {
    positions: Vec<[f64; 2]>,
    azimuth_bias: Vec<f64>,
    range_bias: Vec<f64>,
}

#[derive(Serialize)]
struct SimulatedCase {
    #[serde(flatten)]
    case: CaseJson,
    #[serde(skip_serializing_if = "Option::is_none")]
    truth: Option<TruthJson>,
}

fn run_simulate(args: &SimulateArgs) -> Result<(), String> {
    let positive = |name: &str, v: Option<f64>| -> Result<Option<f64>, String> {
        match v {
            Some(x) if !(x.is_finite() && x > 0.0) => {
                Err(format!("--{name} must be a positive finite number"))
            }
            other => Ok(other),
        }
    };
    let azimuth_std = positive("azimuth-std", args.azimuth_std)?;
    let tdoa_std = positive("tdoa-std", args.tdoa_std)?;
    let mut scenario = match args.scenario {
        ScenarioArg::Paper => Scenario::paper(),
        ScenarioArg::Random => {
            if args.transmitters == 0 || args.targets == 0 {
                return Err("--transmitters and --targets must be at least 1".into());
            }
            let mut s = Scenario::random(
                &RandomScenario {
                    transmitters: args.transmitters,
                    targets: args.targets,
                    ..Default::default()
                },
                args.seed,
            )
            .map_err(|e| e.to_string())?;
            s.speed_of_light = 3e8;
            s
        }
    };
    let c = scenario.speed_of_light;
    scenario = scenario.with_noise(NoiseLevels {
        azimuth_std: azimuth_std.unwrap_or(scenario.noise.azimuth_std),
        bistatic_range_std: tdoa_std.map_or(scenario.noise.bistatic_range_std, |t| c * t),
    });
    if args.version_2() {
        return simulate_detections(args, &scenario);
    }
    let obs = scenario.observe(args.seed).map_err(|e| e.to_string())?;
    let ids: Vec<Option<String>> = (0..obs.target_count())
        .map(|p| Some(format!("t{}", p + 1)))
        .collect();
    let case = SimulatedCase {
        case: json::case_json(
            &obs,
            &ids,
            if args.ranges {
                json::RangeForm::RangeSums
            } else {
                json::RangeForm::Delays { speed_of_light: c }
            },
        ),
        truth: args.truth.then(|| TruthJson {
            positions: scenario.truth.positions.iter().map(|r| [r.x, r.y]).collect(),
            azimuth_bias: (0..obs.target_count())
                .map(|p| scenario.truth.azimuth_bias_of(p))
                .collect(),
            range_bias: scenario.truth.range_bias.clone(),
        }),
    };
    let s = serde_json::to_string(&case).map_err(|e| format!("cannot write the case: {e}"))?;
    write_stdout(&s)
}

#[derive(Serialize)]
struct DetectionTruthJson {
    positions: Vec<Vec<f64>>,
    azimuth_bias: Vec<f64>,
    elevation_bias: Vec<f64>,
    range_bias: Vec<Option<f64>>,
}

#[derive(Serialize)]
struct SimulatedDetections {
    #[serde(flatten)]
    case: CaseJson,
    #[serde(skip_serializing_if = "Option::is_none")]
    truth: Option<DetectionTruthJson>,
}

/// `simulate` for a case with version-2 features.
fn simulate_detections(args: &SimulateArgs, scenario: &Scenario) -> Result<(), String> {
    let mut s = DetectionScenario::from_scenario(scenario);
    match args.dim {
        2 => {
            if args.altitude != AltitudeArg::None
                || args.elevation_std.is_some()
                || args.no_elevation
                || args.coplanar
            {
                return Err("--altitude, --elevation-std, --no-elevation and --coplanar need --dim 3".into());
            }
        }
        3 => {
            s = s.lifted_to_3d();
            if args.coplanar {
                s = s.with_coplanar_sensors();
            }
        }
        d => return Err(format!("--dim must be 2 or 3, got {d}")),
    }
    if !(0.0..1.0).contains(&args.missing_rate) {
        return Err("--missing-rate must lie in [0, 1)".into());
    }
    if let Some(e) = args.elevation_std {
        if !(e.is_finite() && e > 0.0) {
            return Err("--elevation-std must be a positive finite number".into());
        }
        s.elevation_std = Some(e);
    }
    if args.no_elevation {
        s.elevation_std = None;
    }
    if args.no_azimuth {
        s.azimuth_std = None;
    }
    if !(args.altitude_std.is_finite() && args.altitude_std > 0.0) {
        return Err("--altitude-std must be a positive finite number".into());
    }
    s.altitude = match args.altitude {
        AltitudeArg::None => AltitudeMode::Absent,
        AltitudeArg::Exact => AltitudeMode::Exact,
        AltitudeArg::Measured => AltitudeMode::Measured(args.altitude_std),
    };
    if let Some(k) = args.noise_spread {
        if !(k.is_finite() && k >= 1.0) {
            return Err("--noise-spread must be a finite number >= 1".into());
        }
        s = s.with_noise_spread(k);
    }
    s = s.with_missing_pattern(args.missing_rate, args.seed);
    if args.scans == 0 || !(args.interval.is_finite() && args.interval > 0.0) {
        return Err("--scans must be at least 1 and --interval a positive number of seconds".into());
    }
    if args.scans > 1 {
        s = s.tracks(args.scans, args.interval, args.seed);
    }
    if args.references > 0 {
        let mode = match args.reference_std {
            None => ReferenceMode::Exact,
            Some(v) if v.is_finite() && v > 0.0 => ReferenceMode::Prior(v),
            Some(_) => return Err("--reference-std must be a positive finite number".into()),
        };
        s = s.with_references(args.references, mode);
    }
    if !(0.0..1.0).contains(&args.ghost_rate) {
        return Err("--ghost-rate must lie in [0, 1)".into());
    }
    s = s.with_ghosts(args.ghost_rate);
    let mut presentation = json::Presentation::default();
    if args.degrees {
        presentation.angles.unit = json::AngleUnit::Deg;
    }
    if args.compass {
        presentation.angles.azimuth = json::AzimuthZero::CwFromNorth;
    }
    if let Some(g) = &args.geodetic {
        if args.dim != 3 {
            return Err("--geodetic needs --dim 3".into());
        }
        if !(g.len() == 3 && g.iter().all(|v| v.is_finite()) && (-90.0..=90.0).contains(&g[0])) {
            return Err("--geodetic: LAT,LON,H with the latitude in [−90, 90]".into());
        }
        let origin = ctls_radar::geodesy::Geodetic::new(g[0], g[1], g[2]);
        // The scenario's frame becomes ENU at the receiver.
        let shift = s.receiver;
        s.receiver -= shift;
        s.transmitters.iter_mut().for_each(|q| *q -= shift);
        s.truth.positions.iter_mut().for_each(|r| *r -= shift);
        let enu = ctls_radar::geodesy::Enu::at(&origin);
        presentation.geodetic = Some(json::GeodeticFrame {
            solve: enu,
            output: enu,
        });
    }
    let case = s.observe(args.seed).map_err(|e| e.to_string())?;
    let ids: Vec<Option<String>> = (0..case.target_count())
        .map(|p| Some(format!("t{}", p + 1)))
        .collect();
    let form = if args.ranges {
        json::RangeForm::RangeSums
    } else {
        json::RangeForm::Delays {
            speed_of_light: scenario.speed_of_light,
        }
    };
    let dim = case.dimension().count();
    let truth = s.effective_truth();
    let a = presentation.angles;
    let out = SimulatedDetections {
        case: json::present_case(json::detections_case_json(&case, &ids, form), &presentation)
            .map_err(|e| e.to_string())?,
        truth: args.truth.then(|| DetectionTruthJson {
            positions: truth
                .positions
                .iter()
                .map(|r| match presentation.geodetic {
                    Some(g) => {
                        let p = g.solve.to_geodetic(r);
                        vec![p.latitude, p.longitude, p.height]
                    }
                    None => r.iter().take(dim).copied().collect(),
                })
                .collect(),
            azimuth_bias: truth
                .azimuth_bias
                .iter()
                .map(|&b| a.azimuth_bias_out(b))
                .collect(),
            elevation_bias: truth.elevation_bias.iter().map(|&b| a.magnitude_out(b)).collect(),
            range_bias: truth.range_bias.clone(),
        }),
    };
    let text = serde_json::to_string(&out).map_err(|e| format!("cannot write the case: {e}"))?;
    write_stdout(&text)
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
        Command::Simulate(args) => match run_simulate(args) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: {}", one_line(&e));
                ExitCode::from(2)
            }
        },
    }
}
