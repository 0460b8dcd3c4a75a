//! How far the command line's results are determined by their inputs, and
//! how two builds' results differ, on the golden test's cases.
//!
//! A result that moves by more than a tolerance when every input number is
//! moved by one unit in the last place is not determined to that
//! tolerance by its data: no implementation that rounds differently can be
//! held to it there. The runner nudges each case's inputs one ulp up and
//! one ulp down and calls a case *rounding-sensitive* when either nudge
//! moves its result beyond the tolerance. Given a second build, it
//! compares the two builds' results on the unnudged inputs: every case
//! beyond the tolerance should be one that rounding alone moves. The same
//! question for the paper study (`ctls-bench paper --nudge up`) is
//! answered cell by cell by [`compare_summaries`].

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use serde_json::Value;

use crate::BoxResult;

/// One family of cases of the golden test (`ctls-radar/tests/golden.rs`):
/// how `simulate` makes them and which `locate` options solve them.
struct CaseSet {
    name: &'static str,
    simulate: &'static [&'static str],
    seeds: std::ops::RangeInclusive<u64>,
    estimators: &'static [(&'static str, &'static [&'static str])],
}

const SETS: &[CaseSet] = &[
    CaseSet {
        name: "paper",
        simulate: &["--scenario", "paper"],
        seeds: 1..=200,
        estimators: &[
            ("default", &[]),
            ("pipeline", &["--estimator", "pipeline"]),
            ("ml", &["--estimator", "ml"]),
            ("--paper", &["--paper"]),
            (
                "eliminate-range",
                &["--estimator", "pipeline", "--refinement", "eliminate-range"],
            ),
        ],
    },
    CaseSet {
        name: "noisy (σ_τ = 10 µs)",
        simulate: &["--scenario", "paper", "--tdoa-std", "1e-5"],
        seeds: 1..=50,
        estimators: &[("default", &[]), ("pipeline", &["--estimator", "pipeline"])],
    },
    CaseSet {
        name: "random (M = 6, P = 12)",
        simulate: &["--scenario", "random", "--transmitters", "6", "--targets", "12"],
        seeds: 1..=30,
        estimators: &[("default", &[])],
    },
    CaseSet {
        name: "3D",
        simulate: &["--scenario", "paper", "--dim", "3"],
        seeds: 1..=20,
        estimators: &[("default", &[])],
    },
    CaseSet {
        name: "3D ground sites, no elevation",
        simulate: &[
            "--scenario",
            "paper",
            "--dim",
            "3",
            "--coplanar",
            "--no-elevation",
        ],
        seeds: 1..=10,
        estimators: &[("default", &[]), ("--allow-ambiguous", &["--allow-ambiguous"])],
    },
    CaseSet {
        name: "missing, σ per illuminator",
        simulate: &[
            "--scenario",
            "paper",
            "--missing-rate",
            "0.2",
            "--noise-spread",
            "3",
        ],
        seeds: 1..=20,
        estimators: &[("default", &[])],
    },
    CaseSet {
        name: "geodetic, compass degrees",
        simulate: &[
            "--scenario",
            "paper",
            "--dim",
            "3",
            "--geodetic",
            "52.2,21.0,110",
            "--degrees",
            "--compass",
        ],
        seeds: 1..=10,
        estimators: &[("--residuals", &["--residuals"])],
    },
    CaseSet {
        name: "tracks and references",
        simulate: &[
            "--scenario",
            "paper",
            "--scans",
            "4",
            "--references",
            "2",
            "--reference-std",
            "20",
        ],
        seeds: 1..=5,
        estimators: &[("default", &[])],
    },
    CaseSet {
        name: "3D tracks, exact altitudes",
        simulate: &[
            "--scenario",
            "paper",
            "--dim",
            "3",
            "--altitude",
            "exact",
            "--scans",
            "3",
            "--references",
            "1",
        ],
        seeds: 1..=5,
        estimators: &[("default", &[])],
    },
    CaseSet {
        name: "ghosts",
        simulate: &["--scenario", "paper", "--ghost-rate", "0.05"],
        seeds: 1..=10,
        estimators: &[("huber", &["--loss", "huber"]), ("cauchy", &["--loss", "cauchy"])],
    },
    CaseSet {
        name: "large (P = 1000)",
        simulate: &["--scenario", "random", "--targets", "1000"],
        seeds: 7..=7,
        estimators: &[("default", &[]), ("pipeline", &["--estimator", "pipeline"])],
    },
];

/// The runner's configuration.
pub struct RoundingConfig {
    /// The build whose sensitivity is measured.
    pub cli: PathBuf,
    /// A reference build to compare `cli` with (its sensitivity is
    /// measured too).
    pub base: Option<PathBuf>,
    /// The relative tolerance.
    pub tolerance: f64,
}

/// Runs every set through the builds; returns the markdown table.
pub fn run(cfg: &RoundingConfig) -> BoxResult<String> {
    let tol = cfg.tolerance;
    let mut md = String::new();
    let _ = writeln!(
        md,
        "Relative tolerance {tol:.0e} (normwise over each array of numbers in a result, elementwise \
         otherwise; any other change counts as beyond it). *Sensitive*: one of the two one-ulp nudges of \
         every input number moves the result beyond the tolerance{}.\n",
        if cfg.base.is_some() {
            " under either build"
        } else {
            ""
        }
    );
    if cfg.base.is_some() {
        md.push_str(
            "| cases | estimator | n | sensitive | identical | within tolerance (largest) | beyond | beyond, not sensitive | fields beyond |\n\
             |---|---|---|---|---|---|---|---|---|\n",
        );
    } else {
        md.push_str(
            "| cases | estimator | n | sensitive | largest move of the rest | fields moved (per nudge) |\n\
             |---|---|---|---|---|---|\n",
        );
    }
    for set in SETS {
        let input = simulate(&cfg.cli, set)?;
        let nudged = [
            nudge_lines(&input, f64::next_up)?,
            nudge_lines(&input, f64::next_down)?,
        ];
        for &(label, options) in set.estimators {
            let mut builds = vec![cfg.cli.as_path()];
            builds.extend(cfg.base.as_deref());
            let mut moved_fields = BTreeMap::new();
            // The largest move under a nudge, per case, over the builds.
            let mut moves: Vec<f64> = Vec::new();
            let mut outputs = Vec::new();
            for build in &builds {
                let out = locate(build, options, &input)?;
                for n in &nudged {
                    let diffs = compare_lines(&out, &locate(build, options, n)?)?;
                    moves.resize(diffs.len(), 0.0);
                    for (m, d) in moves.iter_mut().zip(&diffs) {
                        *m = m.max(d.largest);
                        if d.beyond(tol) {
                            *moved_fields.entry(d.field.clone()).or_insert(0usize) += 1;
                        }
                    }
                }
                outputs.push(out);
            }
            let sensitive: Vec<bool> = moves.iter().map(|&m| !(m <= tol)).collect();
            let n = sensitive.len();
            let count = sensitive.iter().filter(|&&s| s).count();
            match outputs.as_slice() {
                [new, base] => {
                    let diffs = compare_lines(base, new)?;
                    let identical = diffs.iter().filter(|d| d.identical).count();
                    let beyond: Vec<usize> = (0..diffs.len()).filter(|&i| diffs[i].beyond(tol)).collect();
                    let unexplained = beyond.iter().filter(|&&i| !sensitive[i]).count();
                    let largest_within = diffs
                        .iter()
                        .filter(|d| !d.beyond(tol))
                        .fold(0.0f64, |m, d| m.max(d.largest));
                    let mut fields = BTreeMap::new();
                    for &i in &beyond {
                        *fields.entry(diffs[i].field.clone()).or_insert(0usize) += 1;
                    }
                    let _ = writeln!(
                        md,
                        "| {} | {label} | {n} | {count} | {identical} | {} ({largest_within:.1e}) | {} | **{unexplained}** | {} |",
                        set.name,
                        diffs.len() - identical - beyond.len(),
                        beyond.len(),
                        field_list(&fields)
                    );
                }
                _ => {
                    let rest = moves.iter().filter(|&&m| m <= tol).fold(0.0f64, |a, &m| a.max(m));
                    let _ = writeln!(
                        md,
                        "| {} | {label} | {n} | {count} | {rest:.1e} | {} |",
                        set.name,
                        field_list(&moved_fields)
                    );
                }
            }
        }
    }
    Ok(md)
}

fn field_list(fields: &BTreeMap<String, usize>) -> String {
    if fields.is_empty() {
        return "—".into();
    }
    fields
        .iter()
        .map(|(f, n)| format!("`{f}` {n}"))
        .collect::<Vec<_>>()
        .join(", ")
}

fn simulate(cli: &Path, set: &CaseSet) -> BoxResult<Vec<u8>> {
    let mut lines = Vec::new();
    for seed in set.seeds.clone() {
        let out = Command::new(cli)
            .arg("simulate")
            .args(set.simulate)
            .args(["--seed", &seed.to_string()])
            .output()?;
        if !out.status.success() {
            return Err(format!(
                "simulate {:?}: {}",
                set.simulate,
                String::from_utf8_lossy(&out.stderr)
            )
            .into());
        }
        lines.extend_from_slice(out.stdout.trim_ascii_end());
        lines.push(b'\n');
    }
    Ok(lines)
}

fn locate(cli: &Path, options: &[&str], input: &[u8]) -> BoxResult<Vec<u8>> {
    let mut child = Command::new(cli)
        .args(["locate", "--batch"])
        .args(options)
        .arg("-")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()?;
    child.stdin.take().ok_or("no stdin")?.write_all(input)?;
    let out = child.wait_with_output()?;
    // 0: all converged, 1: some did not, 2: some case was refused (its
    // line says why): all results, compared line by line.
    if !matches!(out.status.code(), Some(0..=2)) || out.stdout.is_empty() {
        return Err(format!(
            "{} locate {options:?}: {}",
            cli.display(),
            String::from_utf8_lossy(&out.stderr)
        )
        .into());
    }
    Ok(out.stdout)
}

/// Every line of a JSON Lines text with each non-integral number moved by
/// `step` (one ulp up or down).
pub fn nudge_lines(text: &[u8], step: fn(f64) -> f64) -> BoxResult<Vec<u8>> {
    let mut out = Vec::with_capacity(text.len());
    for line in text.split(|&b| b == b'\n').filter(|l| !l.trim_ascii().is_empty()) {
        let mut v: Value = serde_json::from_slice(line)?;
        nudge(&mut v, step);
        serde_json::to_writer(&mut out, &v)?;
        out.push(b'\n');
    }
    Ok(out)
}

fn nudge(v: &mut Value, step: fn(f64) -> f64) {
    match v {
        Value::Number(n) => {
            if let Some(x) = n.as_f64().filter(|x| n.is_f64() && x.fract() != 0.0)
                && let Some(moved) = serde_json::Number::from_f64(step(x))
            {
                *n = moved;
            }
        }
        Value::Array(a) => a.iter_mut().for_each(|x| nudge(x, step)),
        Value::Object(o) => o.values_mut().for_each(|x| nudge(x, step)),
        _ => {}
    }
}

/// How one result line differs from another.
#[derive(Debug, Clone, PartialEq)]
pub struct LineDiff {
    /// The lines are the same bytes.
    pub identical: bool,
    /// The largest relative difference (`∞` for a change that is not a
    /// number's).
    pub largest: f64,
    /// Where it is: the path of object keys, without array indices.
    pub field: String,
}

impl LineDiff {
    /// Whether the lines differ by more than `tol`.
    pub fn beyond(&self, tol: f64) -> bool {
        !(self.largest <= tol)
    }
}

/// Line-by-line differences of two JSON Lines results.
pub fn compare_lines(a: &[u8], b: &[u8]) -> BoxResult<Vec<LineDiff>> {
    let lines = |t: &'_ [u8]| -> Vec<Vec<u8>> {
        t.split(|&c| c == b'\n')
            .filter(|l| !l.is_empty())
            .map(<[u8]>::to_vec)
            .collect()
    };
    let (la, lb) = (lines(a), lines(b));
    if la.len() != lb.len() {
        return Err(format!("{} lines against {}", la.len(), lb.len()).into());
    }
    la.iter()
        .zip(&lb)
        .map(|(x, y)| {
            if x == y {
                return Ok(LineDiff {
                    identical: true,
                    largest: 0.0,
                    field: String::new(),
                });
            }
            let (va, vb): (Value, Value) = (serde_json::from_slice(x)?, serde_json::from_slice(y)?);
            let mut d = LineDiff {
                identical: false,
                largest: 0.0,
                field: String::new(),
            };
            diff(&va, &vb, "", &mut d);
            Ok(d)
        })
        .collect()
}

fn record(d: &mut LineDiff, rel: f64, path: &str) {
    // (A difference that is not a number is as far as it gets.)
    let rel = if rel.is_nan() { f64::INFINITY } else { rel };
    if !(rel <= d.largest) {
        d.largest = rel;
        d.field = if path.is_empty() {
            "(line)".into()
        } else {
            path.into()
        };
    }
}

fn relative(scale: f64, delta: f64) -> f64 {
    if delta == 0.0 {
        0.0
    } else if scale > 0.0 {
        delta / scale
    } else {
        f64::INFINITY
    }
}

fn diff(a: &Value, b: &Value, path: &str, d: &mut LineDiff) {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap_or(f64::NAN), y.as_f64().unwrap_or(f64::NAN));
            record(d, relative(x.abs(), (x - y).abs()), path);
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => {
            let numbers = |v: &[Value]| v.iter().map(Value::as_f64).collect::<Option<Vec<f64>>>();
            match (numbers(x), numbers(y)) {
                (Some(x), Some(y)) if !x.is_empty() => {
                    let scale = x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                    let delta = x.iter().zip(&y).fold(0.0f64, |m, (p, q)| m.max((p - q).abs()));
                    record(d, relative(scale, delta), path);
                }
                _ => x.iter().zip(y).for_each(|(p, q)| diff(p, q, path, d)),
            }
        }
        (Value::Object(x), Value::Object(y)) => {
            for (k, v) in x {
                let sub = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                match y.get(k) {
                    Some(w) => diff(v, w, &sub, d),
                    None => record(d, f64::INFINITY, &sub),
                }
            }
            for k in y.keys().filter(|k| !x.contains_key(*k)) {
                let sub = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                record(d, f64::INFINITY, &sub);
            }
        }
        _ if a == b => {}
        _ => record(d, f64::INFINITY, path),
    }
}

/// The cells of the markdown tables of a study's summary, keyed by
/// (section, row label, column).
fn summary_cells(text: &str) -> BTreeMap<(String, String, String), String> {
    let mut cells = BTreeMap::new();
    let (mut section, mut header): (String, Option<Vec<String>>) = (String::new(), None);
    for line in text.lines() {
        if let Some(h) = line.strip_prefix('#') {
            section = h.trim_start_matches('#').trim().to_string();
            header = None;
        } else if line.starts_with('|') {
            let parts: Vec<String> = line
                .trim()
                .trim_matches('|')
                .split('|')
                .map(|c| c.trim().to_string())
                .collect();
            match &header {
                None => header = Some(parts),
                Some(_)
                    if parts
                        .iter()
                        .all(|c| c.chars().all(|ch| matches!(ch, '-' | ':' | ' '))) => {}
                Some(h) => {
                    for (col, cell) in h.iter().zip(&parts).skip(1) {
                        cells.insert((section.clone(), parts[0].clone(), col.clone()), cell.clone());
                    }
                }
            }
        } else if line.trim().is_empty() {
            header = None;
        }
    }
    cells
}

/// The table cells of the study summary `base` that differ in any of
/// `others` (each named by its directory), as a markdown table.
pub fn compare_summaries(base: &Path, others: &[PathBuf]) -> BoxResult<String> {
    let read = |p: &Path| -> BoxResult<_> { Ok(summary_cells(&std::fs::read_to_string(p)?)) };
    let reference = read(base)?;
    let others: Vec<(String, BTreeMap<_, _>)> = others
        .iter()
        .map(|p| {
            let name = p
                .parent()
                .and_then(Path::file_name)
                .map_or_else(|| p.display().to_string(), |n| n.to_string_lossy().into_owned());
            read(p).map(|c| (name, c))
        })
        .collect::<BoxResult<_>>()?;
    let mut md = String::from("| section | row | column | reference |");
    for (name, _) in &others {
        let _ = write!(md, " {name} |");
    }
    md.push_str("\n|---|---|---|---|");
    md.push_str(&"---|".repeat(others.len()));
    md.push('\n');
    let mut moved = 0;
    for (key, value) in &reference {
        if others.iter().all(|(_, o)| o.get(key) == Some(value)) {
            continue;
        }
        moved += 1;
        let _ = write!(md, "| {} | {} | {} | {value} |", key.0, key.1, key.2);
        for (_, o) in &others {
            match o.get(key) {
                Some(v) if v == value => md.push_str(" = |"),
                Some(v) => {
                    let _ = write!(md, " {v} |");
                }
                None => md.push_str(" (missing) |"),
            }
        }
        md.push('\n');
    }
    let _ = write!(md, "\n{moved} of {} cells differ.", reference.len());
    Ok(md)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn differences_are_relative_per_array_and_named_by_field() {
        let a = br#"{"x":[1000.0,1.0],"d":{"passes":3,"ok":true}}
{"x":[1.0,2.0],"d":{"passes":3,"ok":true}}
"#;
        let b = br#"{"x":[1000.0,1.0001],"d":{"passes":3,"ok":true}}
{"x":[1.0,2.0],"d":{"passes":4,"ok":false}}
"#;
        let d = compare_lines(a, b).expect("same line counts");
        // 1e-4 against the array's largest entry, 1000.
        assert!((d[0].largest - 1e-7).abs() < 1e-12 && d[0].field == "x");
        assert!(!d[0].beyond(1e-6) && d[0].beyond(1e-9));
        assert!(d[1].largest.is_infinite() && d[1].field == "d.ok");
        assert!(compare_lines(a, a).expect("same").iter().all(|l| l.identical));
        assert!(compare_lines(a, &a[..a.len() / 2]).is_err());
    }

    #[test]
    fn summary_cells_are_keyed_by_section_row_and_column() {
        let a = "# S\n\n| x | p | q |\n|---|---|---|\n| 1 | 2.0 | 3 |\n| 2 | 4.0 | 5 |\n";
        let b = a.replace("| 2 | 4.0 |", "| 2 | 4.1 |");
        let cells = summary_cells(&b);
        assert_eq!(cells.len(), 4);
        assert_eq!(cells[&("S".into(), "2".into(), "p".into())], "4.1");
        let dir = std::env::temp_dir().join(format!("ctls-bench-cells-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("b")).expect("temp dir");
        std::fs::write(dir.join("a.md"), a).expect("writes");
        std::fs::write(dir.join("b").join("summary.md"), &b).expect("writes");
        let md = compare_summaries(&dir.join("a.md"), &[dir.join("b").join("summary.md")]).expect("reads");
        std::fs::remove_dir_all(&dir).ok();
        assert!(
            md.contains("| S | 2 | p | 4.0 | 4.1 |") && md.contains("1 of 4 cells differ"),
            "{md}"
        );
    }

    #[test]
    fn a_nudge_moves_each_fraction_by_one_ulp_and_nothing_else() {
        let text = b"{\"a\":0.1,\"b\":[3.0,-2.5e-7],\"c\":7,\"s\":\"0.5\"}\n";
        let up = nudge_lines(text, f64::next_up).expect("valid JSON");
        let v: Value = serde_json::from_slice(&up).expect("valid JSON");
        assert_eq!(v["a"].as_f64(), Some(0.1f64.next_up()));
        assert_eq!(v["b"][0].as_f64(), Some(3.0));
        assert_eq!(v["b"][1].as_f64(), Some((-2.5e-7f64).next_up()));
        assert_eq!(v["c"].as_u64(), Some(7));
        assert_eq!(v["s"], "0.5");
    }
}
