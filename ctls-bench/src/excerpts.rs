//! The tables `docs/results.md` quotes, in the form it quotes them.
//!
//! The study writes them to `excerpts.md`, each between
//! `<!-- excerpt NAME -->` and `<!-- /excerpt -->`; the document holds the
//! same blocks, and `.ci/check-excerpts.py` fails CI when a block in the
//! document differs from the study's (`--write` copies them in).

use std::fmt::Write as _;

use crate::montecarlo::{EstimatorStats, PointStats};

/// Named markdown blocks, in the order they were added.
#[derive(Default)]
pub struct Excerpts {
    blocks: Vec<(&'static str, String)>,
}

impl Excerpts {
    /// Adds block `name`.
    pub fn add(&mut self, name: &'static str, table: String) {
        self.blocks.push((name, table));
    }

    /// The file's text: every block between its markers.
    pub fn render(&self) -> String {
        let mut s = String::new();
        for (name, table) in &self.blocks {
            let _ = write!(s, "<!-- excerpt {name} -->\n{table}<!-- /excerpt -->\n\n");
        }
        s
    }
}

/// The documents' short name of an estimator.
fn label(key: &str) -> &str {
    match key {
        "proposed_robust_ml" => "proposed (robust, ML)",
        "proposed_tan_ml" => "proposed (tan, ML)",
        "proposed_robust_frobenius" => "proposed (robust, Frobenius)",
        "paper_as_printed" => "paper as printed",
        "proposed_eliminate_range" => "proposed, R eliminated",
        "ml_refined" => "default (+ ML refinement)",
        "ignore_biases" => "without bias correction",
        "two_step_wls" => "two-step WLS",
        "dp_ils" => "dependent posterior ILS",
        "ctls_only" => "LS start + CTLS",
        "ctls_dls" => "LS start + CTLS + dependent LS",
        "proposed_gauss_newton" => "proposed, Gauss–Newton",
        other => other,
    }
}

fn failures(e: &EstimatorStats) -> usize {
    e.errors + e.not_converged + e.outliers
}

/// A length in the unit that gives it one to three integer digits.
pub(crate) fn length(metres: f64) -> String {
    let (v, unit) = match metres.abs() {
        m if m >= 1e3 => (metres / 1e3, "km"),
        m if m >= 1.0 => (metres, "m"),
        m if m >= 1e-2 => (metres * 1e2, "cm"),
        m if m >= 1e-3 => (metres * 1e3, "mm"),
        _ => (metres * 1e6, "µm"),
    };
    format!("{v:.2} {unit}")
}

/// A ratio to three significant digits, powers of ten from 1000 on.
fn ratio(r: f64) -> String {
    if !r.is_finite() {
        return "∞".into();
    }
    if r < 10.0 {
        return format!("{r:.2}");
    }
    if r < 100.0 {
        return format!("{r:.1}");
    }
    if r < 1000.0 {
        return format!("{r:.0}");
    }
    let e = r.log10().floor();
    // The mantissa's one significant digit, 1..=10 (10 carries).
    let mut m = (r / 10f64.powf(e)).round() as u32;
    let mut e = e as i32;
    if m >= 10 {
        m = 1;
        e += 1;
    }
    let sup = superscript(e);
    if m == 1 {
        format!("10{sup}")
    } else {
        format!("{m}·10{sup}")
    }
}

/// A ratio with its failure count in brackets when there are any.
fn ratio_failures(e: &EstimatorStats, crlb: f64) -> String {
    let r = ratio(e.rmse / crlb);
    match failures(e) {
        0 => r,
        n => format!("{r} ({n})"),
    }
}

fn find<'a>(p: &'a PointStats, key: &str) -> Option<&'a EstimatorStats> {
    p.estimators.iter().find(|e| e.key == key)
}

fn header(s: &mut String, first: &str, columns: impl IntoIterator<Item = String>) {
    let columns: Vec<String> = columns.into_iter().collect();
    let _ = writeln!(s, "| {first} | {} |", columns.join(" | "));
    let _ = writeln!(s, "{}|", "|---".repeat(columns.len() + 1));
}

/// RMSE, RMSE/√CRLB and failures of `keys` at one point, then √CRLB.
pub fn point(p: &PointStats, keys: &[&str]) -> String {
    let mut s = String::new();
    header(
        &mut s,
        "estimator",
        ["RMSE", "RMSE/√CRLB", "failures"].map(String::from),
    );
    for e in keys.iter().filter_map(|k| find(p, k)) {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} |",
            label(e.key),
            length(e.rmse),
            ratio(e.rmse / p.crlb_rms),
            failures(e)
        );
    }
    let _ = writeln!(s, "| √CRLB | {} | 1 | |", length(p.crlb_rms));
    s
}

/// RMSE/√CRLB to three digits and the mean iterations of `keys` at one point.
pub fn iterations(p: &PointStats, keys: &[&str]) -> String {
    let mut s = String::new();
    header(
        &mut s,
        "estimator",
        ["RMSE/√CRLB", "mean iterations"].map(String::from),
    );
    for e in keys.iter().filter_map(|k| find(p, k)) {
        let _ = writeln!(
            s,
            "| {} | {:.3} | {:.1} |",
            label(e.key),
            e.rmse / p.crlb_rms,
            e.mean_iterations
        );
    }
    s
}

/// RMSE/√CRLB (failures) of every estimator of a sweep at the abscissae
/// `at` (those the sweep has), one row per estimator.
pub fn sweep(x_name: &str, xs: &[f64], points: &[PointStats], at: &[f64]) -> String {
    let cols: Vec<usize> = at
        .iter()
        .filter_map(|a| xs.iter().position(|x| (x / a - 1.0).abs() < 1e-9))
        .collect();
    let mut s = String::new();
    header(&mut s, x_name, cols.iter().map(|&i| power_of_ten(xs[i])));
    let Some(first) = points.first() else {
        return s;
    };
    for k in 0..first.estimators.len() {
        let _ = write!(s, "| {} |", label(first.estimators[k].key));
        for &i in &cols {
            let p = &points[i];
            let _ = write!(s, " {} |", ratio_failures(&p.estimators[k], p.crlb_rms));
        }
        s.push('\n');
    }
    s
}

/// `x` as `10ⁿ` when it is a power of ten, else as a plain number.
fn power_of_ten(x: f64) -> String {
    let e = x.log10().round();
    if (x / 10f64.powf(e) - 1.0).abs() < 1e-9 {
        format!("10{}", superscript(e as i32))
    } else {
        format!("{x}")
    }
}

fn superscript(e: i32) -> String {
    const DIGITS: [char; 10] = ['⁰', '¹', '²', '³', '⁴', '⁵', '⁶', '⁷', '⁸', '⁹'];
    e.to_string()
        .chars()
        .map(|c| c.to_digit(10).map_or('⁻', |d| DIGITS[d as usize]))
        .collect()
}

/// Mean iterations of every estimator of a sweep, one row per estimator.
pub fn sweep_iterations(x_name: &str, xs: &[f64], points: &[PointStats]) -> String {
    let mut s = String::new();
    header(&mut s, x_name, xs.iter().map(|&x| power_of_ten(x)));
    let Some(first) = points.first() else {
        return s;
    };
    for k in 0..first.estimators.len() {
        let _ = write!(s, "| {} |", label(first.estimators[k].key));
        for p in points {
            let _ = write!(s, " {:.1} |", p.estimators[k].mean_iterations);
        }
        s.push('\n');
    }
    s
}

/// Rows of `(RMSE, √CRLB)` pairs in metres against `xs`, as `RMSE (√CRLB)`.
pub fn pairs(x_name: &str, xs: &[f64], rows: &[(&str, Vec<(f64, f64)>)]) -> String {
    let mut s = String::new();
    header(&mut s, x_name, xs.iter().map(|&x| power_of_ten(x)));
    for (name, cells) in rows {
        let _ = write!(s, "| {name} |");
        for (rmse, crlb) in cells {
            let _ = write!(s, " {rmse:.1} ({crlb:.1}) |");
        }
        s.push('\n');
    }
    s
}
