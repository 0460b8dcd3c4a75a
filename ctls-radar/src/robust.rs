//! Outlier-robust losses on the whitened residuals, minimised by
//! iteratively reweighted least squares, and the whitened residuals a user
//! gates with.
//!
//! With `e = (measured − model)/σ`, the cost is `Σ ρ(e)`, `ρ(e) = e²` for
//! the plain loss,
//!
//! ```text
//! Huber:  ρ(e) = e²            (|e| ≤ k),   2k|e| − k²   (|e| > k)
//! Cauchy: ρ(e) = k² ln(1 + e²/k²)
//! ```
//!
//! (scaled so that both are `e²` near zero). A stationary point of `Σ ρ`
//! is one of the weighted LS `Σ w e²` with `w = ρ′(e)/(2e)` held at its
//! own residuals — `min(1, k/|e|)` for Huber, `1/(1 + e²/k²)` for Cauchy —
//! so each IRLS step is the exact-model Newton solve with variances
//! `σ²/w`. The covariance reported under a robust loss is that weighted
//! LS's inverse information at the final weights: a ghost's row counts as
//! a measurement of variance `σ²/w`. It is what the estimator believes,
//! not the sandwich estimate of Huber's asymptotics (which for the inliers
//! is the same, and which the study checks against the Monte Carlo spread).

use crate::case::{Altitude, Case, State, wrap_angle};

/// The loss on the whitened residuals in the ML refinement.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Loss {
    /// `e²`: maximum likelihood under Gaussian noise (version 1).
    #[default]
    Linear,
    /// Huber's loss with this scale `k` (in σ; the usual 1.5).
    Huber(f64),
    /// Cauchy's loss with this scale `k` (in σ; the usual 2.4).
    Cauchy(f64),
}

impl Loss {
    /// `ρ(e)`.
    pub fn rho(self, e: f64) -> f64 {
        match self {
            Self::Linear => e * e,
            Self::Huber(k) if e.abs() <= k => e * e,
            Self::Huber(k) => 2.0 * k * e.abs() - k * k,
            Self::Cauchy(k) => k * k * (e * e / (k * k)).ln_1p(),
        }
    }

    /// The IRLS weight `ρ′(e)/(2e)` (1 at `e = 0`).
    pub fn weight(self, e: f64) -> f64 {
        match self {
            Self::Linear => 1.0,
            Self::Huber(k) if e.abs() <= k => 1.0,
            Self::Huber(k) => k / e.abs(),
            Self::Cauchy(k) => 1.0 / (1.0 + e * e / (k * k)),
        }
    }

    /// Whether this is the plain loss.
    pub fn is_linear(self) -> bool {
        self == Self::Linear
    }

    /// The scale must be a positive finite number of σ.
    pub(crate) fn check(self) -> crate::Result<()> {
        match self {
            Self::Linear => Ok(()),
            Self::Huber(k) | Self::Cauchy(k) if k.is_finite() && k > 0.0 => Ok(()),
            _ => Err(crate::error::invalid(
                "loss_scale",
                "must be a positive finite number of standard deviations",
            )),
        }
    }
}

/// One target's whitened residuals `(measured − modelled)/σ` at an
/// estimate; `None` where the measurement is not present.
#[derive(Debug, Clone, PartialEq)]
pub struct Residuals {
    /// The azimuth's (0 when it is spent on a bias of its own).
    pub azimuth: Option<f64>,
    /// The elevation's.
    pub elevation: Option<f64>,
    /// A measured altitude's.
    pub altitude: Option<f64>,
    /// The `M` range sums'.
    pub bistatic_range: Vec<Option<f64>>,
}

/// Every target's whitened residuals at `state`.
pub fn residuals(case: &Case, state: &State) -> Vec<Residuals> {
    case.targets()
        .iter()
        .enumerate()
        .map(|(p, t)| {
            let r = state.positions[p];
            let (az, el) = case.angles_of(&r);
            let s = t.sighting();
            Residuals {
                azimuth: s
                    .azimuth
                    .map(|a| wrap_angle(a.value - az - state.azimuth_bias[p]) / a.std),
                elevation: s
                    .elevation
                    .map(|e| wrap_angle(e.value - el - state.elevation_bias[p]) / e.std),
                altitude: match t.altitude {
                    Some(Altitude::Measured(a)) => Some((a.value - case.height_of(&r)) / a.std),
                    _ => None,
                },
                bistatic_range: s
                    .bistatic_range
                    .iter()
                    .enumerate()
                    .map(|(m, u)| {
                        u.map(|u| (u.value - case.bistatic_range(&r, m) - state.range_bias_of(m)) / u.std)
                    })
                    .collect(),
            }
        })
        .collect()
}
