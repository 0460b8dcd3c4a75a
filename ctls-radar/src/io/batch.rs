//! The batch driver of `locate --batch`: JSON Lines in, one result line
//! out per input line in input order, the lines solved in parallel and
//! streamed a chunk at a time so that memory does not grow with the
//! batch.

use std::io::{BufRead, Write};

use ctls_core::Workspace;
use rayon::prelude::*;
use serde::Serialize;

/// Outcome of one line, ordered by severity: the batch's exit code is the
/// worst line's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Outcome {
    /// Solved and converged (exit 0).
    Converged = 0,
    /// Solved, not converged (exit 1).
    NotConverged = 1,
    /// Refused: invalid or not identifiable (exit 2).
    Invalid = 2,
}

/// Lines solved between two writes: enough to keep every core busy, few
/// enough that memory stays small and is reused (a batch held whole costs
/// its size in fresh pages, a tenth of the run in the kernel).
pub const BATCH_CHUNK: usize = 256;

/// One line of a batch: its input, its result line, and the outcome.
#[derive(Debug)]
struct Slot {
    input: Vec<u8>,
    output: Vec<u8>,
    outcome: Result<Outcome, String>,
}

impl Default for Slot {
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

/// `{"error": msg}`, the line of a refused case.
pub fn error_line(msg: &str) -> String {
    #[derive(Serialize)]
    struct ErrorLine<'a> {
        error: &'a str,
    }
    serde_json::to_string(&ErrorLine { error: msg })
        .unwrap_or_else(|_| "{\"error\":\"unprintable error\"}".into())
}

/// Solves every line of `input` with `solve` (which writes the result
/// into its buffer, or returns the one-line error) on `pool` (the global
/// pool when `None`), and writes one line per input line to `out`; each
/// refused line is also reported as `line N: …` on standard error.
/// Returns the worst outcome.
///
/// # Errors
/// The input cannot be read or the output written (a reader that closed
/// the pipe early is not an error).
pub fn run<R, W, S>(
    mut input: R,
    out: &mut W,
    pool: Option<&rayon::ThreadPool>,
    solve: S,
) -> std::io::Result<Outcome>
where
    R: BufRead,
    W: Write,
    S: Fn(&str, &mut Workspace, &mut Vec<u8>) -> Result<Outcome, String> + Sync,
{
    let mut worst = Outcome::Converged;
    let mut line_no = 0usize;
    // Each slot keeps its input line and its result line from chunk to
    // chunk: after the first chunk, reading and writing allocate nothing.
    let mut slots: Vec<Slot> = (0..BATCH_CHUNK).map(|_| Slot::default()).collect();
    loop {
        let mut filled = 0;
        while filled < BATCH_CHUNK {
            let raw = &mut slots[filled].input;
            raw.clear();
            if input.read_until(b'\n', raw)? == 0 {
                break;
            }
            for end in [b'\n', b'\r'] {
                if raw.last() == Some(&end) {
                    raw.pop();
                }
            }
            filled += 1;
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
                    slot.outcome =
                        batch_line(&slot.input).and_then(|line| solve(line, workspace, &mut slot.output));
                });
        };
        match pool {
            Some(pool) => pool.install(work),
            None => work(),
        }
        for slot in &mut slots[..filled] {
            line_no += 1;
            match std::mem::replace(&mut slot.outcome, Ok(Outcome::Converged)) {
                Ok(outcome) => worst = worst.max(outcome),
                Err(e) => {
                    worst = Outcome::Invalid;
                    eprintln!("line {line_no}: {e}");
                    slot.output.clear();
                    slot.output.extend_from_slice(error_line(&e).as_bytes());
                }
            }
            match out.write_all(&slot.output).and_then(|()| out.write_all(b"\n")) {
                Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => return Ok(worst),
                other => other?,
            }
        }
    }
    match out.flush() {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(worst),
        other => other.map(|()| worst),
    }
}
