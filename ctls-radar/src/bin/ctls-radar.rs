//! `ctls-radar`: passive-radar localisation with bias registration from
//! the command line. The contract is `docs/cli.md`.

use std::io::{BufRead, Read, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};
use ctls_radar::command::{LocateSettings, Locator, SimulateSettings, crlb, one_line, simulate};
use ctls_radar::ctls_core::Workspace;
use ctls_radar::io::ResultJson;
use ctls_radar::io::batch::{self, Outcome};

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

#[derive(Args)]
struct LocateArgs {
    /// The case (JSON), or `-` / nothing for standard input; with
    /// `--batch`, a JSON Lines file.
    file: Option<PathBuf>,
    /// Solve every line of a JSON Lines file independently.
    #[arg(long)]
    batch: bool,
    /// Worker threads for `--batch` (default: all cores; each case is
    /// solved on one thread).
    #[arg(long)]
    jobs: Option<usize>,
    /// Indent the output (single case only).
    #[arg(long)]
    pretty: bool,
    #[command(flatten)]
    settings: LocateSettings,
}

#[derive(Args)]
struct SimulateArgs {
    #[command(flatten)]
    settings: SimulateSettings,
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
    let locator = match Locator::new(&args.settings) {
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

fn run_batch(args: &LocateArgs, locator: &Locator) -> Outcome {
    let input: Box<dyn BufRead> = match args.file.as_ref() {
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
    let solved = batch::run(input, &mut out, pool.as_ref(), |line, workspace, output| {
        let (res, outcome) = solve(line, locator, workspace).map_err(|e| one_line(&e))?;
        if let Err(e) = serde_json::to_writer(&mut *output, &res) {
            output.clear();
            output.extend_from_slice(batch::error_line(&format!("cannot write the result: {e}")).as_bytes());
        }
        Ok(outcome)
    });
    match solved {
        Ok(worst) => worst,
        Err(e) => {
            eprintln!("error: cannot read the input or write the output: {e}");
            Outcome::Invalid
        }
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

fn run_simulate(args: &SimulateArgs) -> Result<(), String> {
    let text = simulate(&args.settings).map_err(|e| e.to_string())?;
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

/// A bad option in one line, like a bad field: `--loss: 'l1' is not one
/// of linear, huber, cauchy`.
fn usage_error(e: &clap::Error) -> String {
    use clap::error::{ContextKind, ContextValue, ErrorKind};
    let context = |k| e.get(k);
    // `--loss <LOSS>` names the option as `--loss`.
    let option = match context(ContextKind::InvalidArg) {
        Some(ContextValue::String(s)) => s.split_whitespace().next().unwrap_or(s).to_string(),
        _ => String::new(),
    };
    let value = match context(ContextKind::InvalidValue) {
        Some(ContextValue::String(s)) => s.clone(),
        _ => String::new(),
    };
    match e.kind() {
        ErrorKind::InvalidValue => match context(ContextKind::ValidValue) {
            Some(ContextValue::Strings(valid)) if !value.is_empty() => {
                format!("{option}: '{value}' is not one of {}", valid.join(", "))
            }
            _ if value.is_empty() => format!("{option}: needs a value"),
            _ => format!("{option}: invalid value '{value}'"),
        },
        ErrorKind::ValueValidation => match std::error::Error::source(e).map(|w| w.to_string()) {
            Some(why) if why.contains(&value) => format!("{option}: {why}"),
            Some(why) => format!("{option}: {why} (got '{value}')"),
            None => format!("{option}: invalid value '{value}'"),
        },
        _ => {
            // clap's first line, without its `error: ` and its tips.
            let text = e.render().to_string();
            let first = text.lines().next().unwrap_or("invalid command line");
            let first = first.strip_prefix("error: ").unwrap_or(first).to_string();
            match context(ContextKind::SuggestedArg) {
                Some(ContextValue::String(s)) => format!("{first}; did you mean '{s}'?"),
                _ => first,
            }
        }
    }
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) if e.use_stderr() => {
            eprintln!("error: {}", usage_error(&e));
            return ExitCode::from(2);
        }
        Err(e) => {
            // --help and --version.
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
    };
    match &cli.command {
        Command::Locate(args) => ExitCode::from(run_locate(args) as u8),
        Command::Simulate(args) => exit_2_on_error(run_simulate(args)),
        Command::Crlb(args) => exit_2_on_error(run_crlb(args)),
    }
}
