//! Seeded, parallel Monte Carlo of several estimators on one scenario.

use indicatif::ProgressBar;
use rayon::prelude::*;

use ctls_radar::{Altitude, Case, Measured, Scenario, Sighting, Target};

use crate::estimators::Estimator;

/// One estimator on one run.
#[derive(Debug, Clone)]
enum Outcome {
    /// The estimator returned an error.
    Error,
    /// An estimate: squared position error per target, convergence, work.
    Estimate {
        squared_errors: Vec<f64>,
        converged: bool,
        iterations: usize,
    },
}

/// Aggregates of one estimator over the runs of one point.
#[derive(Debug, Clone)]
pub struct EstimatorStats {
    /// The estimator's key.
    pub key: &'static str,
    /// Its label.
    pub label: &'static str,
    /// Runs.
    pub runs: usize,
    /// Runs that returned an error.
    pub errors: usize,
    /// Runs that returned an estimate that did not converge.
    pub not_converged: usize,
    /// Converged runs with some target more than 20 √CRLB off.
    pub outliers: usize,
    /// RMSE over every run that returned an estimate, all targets (eq. 27
    /// pooled over targets), m.
    pub rmse: f64,
    /// RMSE over the runs that are not failures, m.
    pub rmse_inliers: f64,
    /// RMSE per target over the runs that returned an estimate, m.
    pub rmse_per_target: Vec<f64>,
    /// Mean solver iterations.
    pub mean_iterations: f64,
}

impl EstimatorStats {
    /// Errors, non-convergence and outliers together.
    pub fn failures(&self) -> usize {
        self.errors + self.not_converged + self.outliers
    }
}

/// The bound and the estimators at one point.
#[derive(Debug, Clone)]
pub struct PointStats {
    /// √(mean over targets of tr CRLB_p), m (NaN if the bound is singular).
    pub crlb_rms: f64,
    /// √tr CRLB_p per target, m.
    pub crlb_per_target: Vec<f64>,
    /// One entry per estimator, in the order given.
    pub estimators: Vec<EstimatorStats>,
}

/// A one-ulp move of every measurement of a draw (angles, measured
/// heights, range sums), to see which results rounding alone decides.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Nudge {
    /// The draws as simulated.
    #[default]
    None,
    /// Every measurement one ulp up.
    Up,
    /// Every measurement one ulp down.
    Down,
}

impl Nudge {
    fn step(self) -> Option<fn(f64) -> f64> {
        match self {
            Self::None => None,
            Self::Up => Some(f64::next_up),
            Self::Down => Some(f64::next_down),
        }
    }

    /// `obs` with every measurement moved (the paper's cases: the same as
    /// [`apply_detections`](Self::apply_detections)).
    pub fn apply(self, obs: Case) -> ctls_radar::Result<Case> {
        self.apply_detections(obs)
    }

    /// `case` with every measured value moved (angles, measured heights,
    /// range sums; not their standard deviations, exact heights or
    /// reference positions).
    pub fn apply_detections(self, case: Case) -> ctls_radar::Result<Case> {
        let Some(step) = self.step() else {
            return Ok(case);
        };
        let moved = |m: Measured| Measured::new(step(m.value), m.std);
        let targets = case
            .targets()
            .iter()
            .map(|t| Target {
                sightings: t
                    .sightings
                    .iter()
                    .map(|s| Sighting {
                        azimuth: s.azimuth.map(moved),
                        elevation: s.elevation.map(moved),
                        bistatic_range: s.bistatic_range.iter().map(|u| u.map(moved)).collect(),
                    })
                    .collect(),
                altitude: t.altitude.map(|a| match a {
                    Altitude::Measured(m) => Altitude::Measured(moved(m)),
                    exact => exact,
                }),
                ..t.clone()
            })
            .collect();
        Case::new(
            case.dimension(),
            case.receivers().to_vec(),
            case.transmitters().to_vec(),
            targets,
            case.biases(),
        )
    }
}

/// An outlier is an estimate more than this many √CRLB off.
pub const OUTLIER_SIGMAS: f64 = 20.0;

/// Runs every estimator on `runs` draws of `scenario`, draw `r` seeded by
/// `base_seed + r` (the same draw for every estimator). Results do not
/// depend on the number of threads: each draw is independent and the
/// reduction runs in draw order.
pub fn run_point(
    scenario: &Scenario,
    estimators: &[Estimator],
    runs: usize,
    base_seed: u64,
    nudge: Nudge,
    progress: &ProgressBar,
) -> PointStats {
    let np = scenario.truth.positions.len();
    let (crlb_rms, crlb_per_target) = match scenario.crlb() {
        Ok(c) => {
            let per: Vec<f64> = (0..np).map(|p| c.position_rms(p)).collect();
            let rms = (per.iter().map(|v| v * v).sum::<f64>() / np as f64).sqrt();
            (rms, per)
        }
        Err(_) => (f64::NAN, vec![f64::NAN; np]),
    };
    let outcomes: Vec<Vec<Outcome>> = (0..runs)
        .into_par_iter()
        .map(|r| {
            let draw = scenario
                .observe(base_seed + r as u64)
                .and_then(|obs| nudge.apply(obs));
            let row = estimators
                .iter()
                .map(|e| match draw.as_ref().ok().map(|obs| (e.run)(obs)) {
                    Some(Ok(est)) if est.state.is_finite() => Outcome::Estimate {
                        squared_errors: est
                            .state
                            .positions
                            .iter()
                            .zip(&scenario.truth.positions)
                            .map(|(a, b)| (a - b).norm_squared())
                            .collect(),
                        converged: est.report.converged,
                        iterations: est.report.iterations,
                    },
                    _ => Outcome::Error,
                })
                .collect();
            progress.inc(1);
            row
        })
        .collect();
    let stats = estimators
        .iter()
        .enumerate()
        .map(|(k, e)| {
            let (mut errors, mut not_converged, mut outliers) = (0, 0, 0);
            let (mut sum, mut n, mut sum_in, mut n_in) = (0.0, 0usize, 0.0, 0usize);
            let mut per = vec![0.0; np];
            let mut iterations = 0usize;
            for row in &outcomes {
                match &row[k] {
                    Outcome::Error => errors += 1,
                    Outcome::Estimate {
                        squared_errors,
                        converged,
                        iterations: it,
                    } => {
                        iterations += it;
                        let s: f64 = squared_errors.iter().sum();
                        sum += s;
                        n += 1;
                        for (acc, v) in per.iter_mut().zip(squared_errors) {
                            *acc += v;
                        }
                        let outlier = squared_errors
                            .iter()
                            .zip(&crlb_per_target)
                            .any(|(e, b)| e.sqrt() > OUTLIER_SIGMAS * b);
                        if !converged {
                            not_converged += 1;
                        } else if outlier {
                            outliers += 1;
                        } else {
                            sum_in += s;
                            n_in += 1;
                        }
                    }
                }
            }
            let rms = |s: f64, n: usize| {
                if n > 0 {
                    (s / (n * np) as f64).sqrt()
                } else {
                    f64::NAN
                }
            };
            EstimatorStats {
                key: e.key,
                label: e.label,
                runs,
                errors,
                not_converged,
                outliers,
                rmse: rms(sum, n),
                rmse_inliers: rms(sum_in, n_in),
                rmse_per_target: per
                    .iter()
                    .map(|s| if n > 0 { (s / n as f64).sqrt() } else { f64::NAN })
                    .collect(),
                mean_iterations: if n > 0 {
                    iterations as f64 / n as f64
                } else {
                    f64::NAN
                },
            }
        })
        .collect();
    PointStats {
        crlb_rms,
        crlb_per_target,
        estimators: stats,
    }
}
