//! What the command-line tests share: running the tool, reading its JSON,
//! editing a base case, and the shape of a refused input.

// Each test file uses some of these.
#![allow(dead_code)]

use std::process::Output;

use assert_cmd::Command;
use serde_json::Value;

/// Runs `ctls-radar` with `args` and `stdin`.
pub fn run(args: &[&str], stdin: &str) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ctls-radar"))
        .args(args)
        .write_stdin(stdin.to_string())
        .output()
        .expect("runs")
}

/// The JSON a successful run wrote.
pub fn ok_json(out: &Output) -> Value {
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("json")
}

/// A JSON array of numbers.
pub fn numbers(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

/// `base` with its first `from` replaced by `to` (which must be there).
pub fn with(base: &str, from: &str, to: &str) -> String {
    assert!(base.contains(from), "{from:?} not in the base case");
    base.replacen(from, to, 1)
}

/// `locate` refuses `input`: exit 2, nothing on standard output, one line
/// `error: …` on standard error containing `expected`.
pub fn assert_invalid(input: &str, expected: &str) {
    let out = run(&["locate"], input);
    let stderr = String::from_utf8(out.stderr.clone()).expect("utf-8");
    assert_eq!(out.status.code(), Some(2), "input {input}: {stderr}");
    assert!(out.stdout.is_empty(), "input {input} wrote to stdout");
    assert_eq!(stderr.lines().count(), 1, "input {input}: {stderr}");
    assert!(stderr.starts_with("error: "), "{stderr}");
    assert!(
        stderr.contains(expected),
        "input {input}:\n{stderr} should contain\n{expected}"
    );
}
