//! The near-ambiguity rule measured: how often it refuses a case as the
//! illuminators move off a line through the receiver, whether an answered
//! case is ever on the wrong image, and how often it refuses the paper's
//! cases as their noise grows.

use std::fmt::Write as _;

use rayon::prelude::*;

use ctls_radar::{LocateOptions, MirrorAxis, NoiseLevels, RadarError, Scenario, locate};

/// The outcomes of `runs` seeded draws of one scenario under the default
/// estimator.
#[derive(Debug, Clone, Default)]
pub struct Counts {
    /// Draws refused as ambiguous.
    pub flagged: usize,
    /// Draws answered.
    pub answered: usize,
    /// Answered targets nearer to the truth's mirror image than to the
    /// truth: confidently wrong answers.
    pub wrong_image: usize,
    /// Other errors.
    pub errors: usize,
    /// Mean over answered draws of the mean over targets of
    /// ‖error‖² / trace(CRLB).
    pub error_over_crlb: f64,
    /// Its standard error (from the spread of the draws).
    pub standard_error: f64,
}

/// Runs draw `base_seed + r`, `r < runs`, of `scenario`.
pub fn count(scenario: &Scenario, runs: usize, base_seed: u64) -> Counts {
    let axis = MirrorAxis::of(&scenario.geometry);
    let crlb = scenario.crlb().ok();
    let truth = &scenario.truth.positions;
    let per_run: Vec<Counts> = (0..runs)
        .into_par_iter()
        .map(|r| {
            let mut c = Counts::default();
            let Ok(obs) = scenario.observe(base_seed + r as u64) else {
                c.errors = 1;
                return c;
            };
            match locate(&obs, &LocateOptions::default()) {
                Ok(est) => {
                    c.answered = 1;
                    for (p, (e, t)) in est.state.positions.iter().zip(truth).enumerate() {
                        if (e - axis.reflect(t)).norm() < (e - t).norm() {
                            c.wrong_image += 1;
                        }
                        if let Some(b) = &crlb {
                            c.error_over_crlb +=
                                (e - t).norm_squared() / b.position(p).trace() / truth.len() as f64;
                        }
                    }
                }
                Err(RadarError::Ambiguous { .. }) => c.flagged = 1,
                Err(_) => c.errors = 1,
            }
            c
        })
        .collect();
    let mut total = per_run.iter().fold(Counts::default(), |mut a, c| {
        a.flagged += c.flagged;
        a.answered += c.answered;
        a.wrong_image += c.wrong_image;
        a.errors += c.errors;
        a.error_over_crlb += c.error_over_crlb;
        a.standard_error += c.error_over_crlb * c.error_over_crlb;
        a
    });
    let n = total.answered as f64;
    if crlb.is_some() && total.answered > 1 {
        let mean = total.error_over_crlb / n;
        let variance = (total.standard_error / n - mean * mean).max(0.0) * n / (n - 1.0);
        total.error_over_crlb = mean;
        total.standard_error = (variance / n).sqrt();
    } else {
        total.error_over_crlb = f64::NAN;
        total.standard_error = f64::NAN;
    }
    total
}

/// Offsets of the illuminators from the line (m) the study sweeps.
pub const OFFSETS: [f64; 9] = [0.0, 0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0, 300.0];

/// The table of [`Scenario::near_line`] against the offset, at range-sum
/// noise σ_u = c·σ_τ for each `tdoa_ns` (a row group each).
pub fn offset_table(runs: usize, tdoa_ns: &[f64]) -> String {
    let mut s = String::from(
        "| σ_τ (ns) | offset (m) | refused as ambiguous | answered | targets on the wrong image | mean ‖e‖²/tr CRLB ± s.e. |\n\
         |---|---|---|---|---|---|\n",
    );
    for (k, &t) in tdoa_ns.iter().enumerate() {
        for (i, &offset) in OFFSETS.iter().enumerate() {
            let line = Scenario::near_line(offset);
            let scenario = line.with_noise(NoiseLevels {
                azimuth_std: line.noise.azimuth_std,
                bistatic_range_std: line.speed_of_light * t * 1e-9,
            });
            let seed = 80_000_000 + 100_000_000 * k as u64 + 1_000_000 * i as u64;
            offset_row(&mut s, &format!("{t}"), offset, &count(&scenario, runs, seed));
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
pub fn paper_table(base: &Scenario, tau_ns: &[f64], runs: usize, base_seed: u64) -> String {
    let mut s = String::from("| σ_τ (ns) | refused as ambiguous |\n|---|---|\n");
    for (i, &t) in tau_ns.iter().enumerate() {
        let scenario = base.with_noise(NoiseLevels {
            azimuth_std: base.noise.azimuth_std,
            bistatic_range_std: base.speed_of_light * t * 1e-9,
        });
        let c = count(&scenario, runs, base_seed + 1_000_000 * i as u64);
        let _ = writeln!(s, "| {t:.0e} | {} of {runs} |", c.flagged);
    }
    s
}
