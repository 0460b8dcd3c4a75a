//! The covariance of an estimate (or the Cramér–Rao bound), by target and
//! by bias.

use ctls_core::Covariance;
use std::sync::OnceLock;

use nalgebra::Matrix2;

use crate::state::Unknowns;

/// A covariance over positions and biases: a first-order covariance of an
/// estimate, or the Cramér–Rao bound.
///
/// Positions are in m, azimuth biases in rad, range biases in m.
#[derive(Debug, Clone)]
pub struct RadarCovariance {
    inner: Covariance,
    unknowns: Unknowns,
    /// `d(reported)/d(solved)` per unknown: 1, except after the dependent
    /// LS, which solves for squared coordinates (the paper's eq. 22).
    scale: Vec<f64>,
    /// Per-target azimuth biases left out of the solve and recovered as
    /// `Δθ_p = θ_p − φ(r̂_p)`: their variances follow from the positions'.
    recovered_azimuth: Option<RecoveredAzimuth>,
    /// Spread added to a target's position for a second image the data
    /// cannot rule out (see [`widen_position`](Self::widen_position)).
    widened: Vec<(usize, Matrix2<f64>)>,
    /// Every target's 2×2 block of `inner`, read once (the result's fields
    /// and the azimuth-bias deviations each ask for it).
    local_positions: OnceLock<Vec<Matrix2<f64>>>,
}

/// `σ_θ²` and the gradient `∇φ(r̂_p)` of each target's bearing, for
/// `Var(Δθ_p) = σ_θ² + ∇φᵀ Σ_p ∇φ` (the azimuth noise is independent of the
/// range sums that determine `r̂_p`).
#[derive(Debug, Clone)]
pub(crate) struct RecoveredAzimuth {
    pub var_theta: f64,
    pub bearing_gradient: Vec<[f64; 2]>,
}

impl RadarCovariance {
    pub(crate) fn new(inner: Covariance, unknowns: Unknowns, scale: Option<Vec<f64>>) -> Self {
        let scale = scale.unwrap_or_else(|| vec![1.0; inner.dim()]);
        Self {
            inner,
            unknowns,
            scale,
            recovered_azimuth: None,
            widened: Vec::new(),
            local_positions: OnceLock::new(),
        }
    }

    /// A covariance over positions and range biases (`unknowns` without
    /// azimuth biases) for an estimate whose per-target azimuth biases
    /// were recovered from its positions.
    pub(crate) fn with_recovered_azimuth(
        inner: Covariance,
        unknowns: Unknowns,
        recovered: RecoveredAzimuth,
    ) -> Self {
        Self {
            recovered_azimuth: Some(recovered),
            ..Self::new(inner, unknowns, None)
        }
    }

    fn entry(&self, i: usize, j: usize) -> f64 {
        self.scale[i] * self.inner.get(i, j) * self.scale[j]
    }

    /// The 2×2 covariance of target `p`'s position (about the reported
    /// position, including a second image's spread when there is one).
    pub fn position(&self, p: usize) -> Matrix2<f64> {
        let local = self.local_positions.get_or_init(|| {
            (0..self.unknowns.targets)
                .map(|q| {
                    let [ix, iy] = self.unknowns.position_indices(q);
                    Matrix2::new(
                        self.entry(ix, ix),
                        self.entry(ix, iy),
                        self.entry(iy, ix),
                        self.entry(iy, iy),
                    )
                })
                .collect()
        });
        let local = local[p];
        self.widened
            .iter()
            .filter(|(q, _)| *q == p)
            .fold(local, |c, (_, extra)| c + extra)
    }

    /// Adds `extra` to target `p`'s position covariance: the second moment
    /// `w·d dᵀ` of a second image at offset `d` with probability `w`.
    pub(crate) fn widen_position(&mut self, p: usize, extra: Matrix2<f64>) {
        self.widened.push((p, extra));
    }

    /// `√trace` of target `p`'s position covariance: its RMS position
    /// error (m).
    pub fn position_rms(&self, p: usize) -> f64 {
        self.position(p).trace().sqrt()
    }

    /// Standard deviation of the azimuth bias that applies to target `p`
    /// (0 when there is none).
    pub fn azimuth_bias_std(&self, p: usize) -> f64 {
        if let Some(r) = &self.recovered_azimuth {
            let [gx, gy] = r.bearing_gradient[p];
            let c = self.position(p);
            let v = r.var_theta + gx * gx * c[(0, 0)] + 2.0 * gx * gy * c[(0, 1)] + gy * gy * c[(1, 1)];
            return v.max(0.0).sqrt();
        }
        self.unknowns
            .azimuth_bias(p)
            .map_or(0.0, |i| self.entry(i, i).sqrt())
    }

    /// Standard deviation of transmitter `m`'s range bias (0 when there is
    /// none).
    pub fn range_bias_std(&self, m: usize) -> f64 {
        self.unknowns
            .range_bias(m)
            .map_or(0.0, |i| self.entry(i, i).sqrt())
    }

    /// The reciprocal condition number of the equilibrated information
    /// matrix (see [`Covariance::reciprocal_condition`]).
    pub fn reciprocal_condition(&self) -> f64 {
        self.inner.reciprocal_condition()
    }

    /// The covariance in the solver's unknowns (positions receiver-relative;
    /// after the dependent LS, of the squared coordinates; after the ML
    /// refinement under per-target azimuth biases, positions and range
    /// biases only, the azimuth biases being recovered from the positions).
    pub fn core(&self) -> &Covariance {
        &self.inner
    }
}
