//! The near-ambiguity rule measured: how often it refuses a case as the
//! illuminators move off a line through the receiver, whether an answered
//! case is ever on the wrong image, and how often it refuses the paper's
//! cases as their noise grows.

use std::fmt::Write as _;

use rayon::prelude::*;

use ctls_radar::{LocateOptions, RadarError, Scenario, locate};

use crate::montecarlo::Nudge;

/// The outcomes of `runs` seeded draws of one scenario under the default
/// estimator.
#[derive(Debug, Clone, Default)]
pub struct Counts {
    /// Draws refused as ambiguous.
    pub flagged: usize,
    /// Draws refused because a target's position is not bounded by its
    /// measurements (a fit far beyond every sensor).
    pub unbounded: usize,
    /// Draws answered.
    pub answered: usize,
    /// Answered targets nearer to the truth's mirror image than to the
    /// truth: confidently wrong answers.
    pub wrong_image: usize,
    /// Other errors.
    pub errors: usize,
    /// Mean over answered draws of the mean over targets of
    /// ‖error‖² / trace(CRLB) (NaN without a CRLB or two answers).
    pub error_over_crlb: f64,
    /// Its standard error (from the spread of the draws).
    pub standard_error: f64,
}

/// One draw's outcome.
enum Draw {
    Flagged,
    Unbounded,
    Error,
    /// Targets on the wrong image, and the mean ‖error‖²/trace(CRLB).
    Answered(usize, Option<f64>),
}

/// Runs draw `base_seed + r`, `r < runs`, of `scenario`.
pub fn count(scenario: &Scenario, runs: usize, base_seed: u64, nudge: Nudge) -> Counts {
    let crlb = scenario.crlb().ok();
    let truth = &scenario.truth.positions;
    let draws: Vec<Draw> = (0..runs)
        .into_par_iter()
        .map(|r| {
            let Ok(obs) = scenario
                .observe(base_seed + r as u64)
                .and_then(|obs| nudge.apply(obs))
            else {
                return Draw::Error;
            };
            match locate(&obs, &LocateOptions::default()) {
                Ok(est) => {
                    let pairs = || est.state.positions.iter().zip(truth);
                    let wrong = pairs()
                        .filter(|(e, t)| (*e - scenario.mirror_image(t)).norm() < (*e - *t).norm())
                        .count();
                    let ratio = crlb.as_ref().map(|b| {
                        pairs()
                            .enumerate()
                            .map(|(p, (e, t))| (e - t).norm_squared() / b.position(p).trace())
                            .sum::<f64>()
                            / truth.len() as f64
                    });
                    Draw::Answered(wrong, ratio)
                }
                Err(RadarError::Ambiguous { .. }) => Draw::Flagged,
                Err(RadarError::Unbounded { .. }) => Draw::Unbounded,
                Err(_) => Draw::Error,
            }
        })
        .collect();
    let mut c = Counts::default();
    let mut ratios = Vec::new();
    for d in &draws {
        match d {
            Draw::Flagged => c.flagged += 1,
            Draw::Unbounded => c.unbounded += 1,
            Draw::Error => c.errors += 1,
            Draw::Answered(wrong, ratio) => {
                c.answered += 1;
                c.wrong_image += wrong;
                ratios.extend(*ratio);
            }
        }
    }
    let n = ratios.len() as f64;
    (c.error_over_crlb, c.standard_error) = if ratios.len() > 1 {
        let mean = ratios.iter().sum::<f64>() / n;
        let variance = ratios.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / (n - 1.0);
        (mean, (variance / n).sqrt())
    } else {
        (f64::NAN, f64::NAN)
    };
    c
}

/// Offsets of the illuminators from the line (m) the study sweeps.
pub const OFFSETS: [f64; 9] = [0.0, 0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0, 300.0];

/// The table of [`Scenario::near_line`] against the offset, at range-sum
/// noise σ_u = c·σ_τ for each `tdoa_ns` (a row group each).
pub fn offset_table(runs: usize, tdoa_ns: &[f64], nudge: Nudge) -> String {
    let mut s = String::from(
        "| σ_τ (ns) | offset (m) | refused as ambiguous | answered | targets on the wrong image | mean ‖e‖²/tr CRLB ± s.e. |\n\
         |---|---|---|---|---|---|\n",
    );
    for (k, &t) in tdoa_ns.iter().enumerate() {
        for (i, &offset) in OFFSETS.iter().enumerate() {
            let line = Scenario::near_line(offset);
            let scenario = line.with_noise(line.azimuth_std.unwrap_or(0.0), line.speed_of_light * t * 1e-9);
            let seed = 80_000_000 + 100_000_000 * k as u64 + 1_000_000 * i as u64;
            offset_row(
                &mut s,
                &format!("{t}"),
                offset,
                &count(&scenario, runs, seed, nudge),
            );
        }
    }
    s
}

fn offset_row(s: &mut String, tau: &str, offset: f64, c: &Counts) {
    let ratio = if c.error_over_crlb.is_finite() {
        format!("{:.2} ± {:.2}", c.error_over_crlb, c.standard_error)
    } else {
        "—".into()
    };
    let _ = writeln!(
        s,
        "| {tau} | {offset} | {} | {} | {} | {ratio} |",
        c.flagged, c.answered, c.wrong_image
    );
}

/// The paper's scenario at each σ_τ of `tau_ns` (the draws of Fig. 5,
/// seeds `base_seed + 10⁶·i + r`): draws refused as ambiguous.
pub fn paper_table(base: &Scenario, tau_ns: &[f64], runs: usize, base_seed: u64, nudge: Nudge) -> String {
    let mut s = String::from("| σ_τ (ns) | refused as ambiguous | refused as not bounded |\n|---|---|---|\n");
    for (i, &t) in tau_ns.iter().enumerate() {
        let scenario = base.with_noise(base.azimuth_std.unwrap_or(0.0), base.speed_of_light * t * 1e-9);
        let c = count(&scenario, runs, base_seed + 1_000_000 * i as u64, nudge);
        let _ = writeln!(
            s,
            "| {t:.0e} | {} of {runs} | {} of {runs} |",
            c.flagged, c.unbounded
        );
    }
    s
}
