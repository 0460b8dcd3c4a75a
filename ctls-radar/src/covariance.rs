//! The covariance of an estimate (or the Cramér–Rao bound), by target and
//! by bias.

use ctls_core::Covariance;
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
}

impl RadarCovariance {
    pub(crate) fn new(inner: Covariance, unknowns: Unknowns, scale: Option<Vec<f64>>) -> Self {
        let scale = scale.unwrap_or_else(|| vec![1.0; inner.dim()]);
        Self {
            inner,
            unknowns,
            scale,
        }
    }

    fn entry(&self, i: usize, j: usize) -> f64 {
        self.scale[i] * self.inner.get(i, j) * self.scale[j]
    }

    /// The 2×2 covariance of target `p`'s position.
    pub fn position(&self, p: usize) -> Matrix2<f64> {
        let [ix, iy] = self.unknowns.position_indices(p);
        Matrix2::new(
            self.entry(ix, ix),
            self.entry(ix, iy),
            self.entry(iy, ix),
            self.entry(iy, iy),
        )
    }

    /// `√trace` of target `p`'s position covariance: its RMS position
    /// error (m).
    pub fn position_rms(&self, p: usize) -> f64 {
        self.position(p).trace().sqrt()
    }

    /// Standard deviation of the azimuth bias that applies to target `p`
    /// (0 when there is none).
    pub fn azimuth_bias_std(&self, p: usize) -> f64 {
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
    /// after the dependent LS, of the squared coordinates).
    pub fn core(&self) -> &Covariance {
        &self.inner
    }
}
