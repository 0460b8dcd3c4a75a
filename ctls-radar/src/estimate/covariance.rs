//! The covariance of an estimate (or the Cramér–Rao bound), by target and
//! by bias.

use std::sync::OnceLock;

use nalgebra::{Matrix3, Vector3};

use crate::model::unknowns::Unknowns;

/// A covariance over positions and biases: the first-order covariance of
/// an estimate, or the Cramér–Rao bound. Positions in m, angle biases in
/// rad, range biases in m.
#[derive(Debug, Clone)]
pub struct Covariance {
    inner: ctls_core::Covariance,
    unknowns: Unknowns,
    /// `d(reported)/d(solved)` per unknown: 1, except after the dependent
    /// LS, which solves for squared coordinates (the paper's eq. 22).
    scale: Option<Vec<f64>>,
    /// Spread added to a target's position for a second image the data
    /// cannot rule out.
    widened: Vec<(usize, Matrix3<f64>)>,
    /// Per target, for a spent azimuth and elevation: `σ²` and the angle's
    /// gradient in the position, for `Var(bias) = σ² + ∇ᵀ Σ_p ∇` (the
    /// angle's noise is independent of the rows that fix the position).
    recovered: Vec<[Option<SpentAngle>; 2]>,
    /// Per target held on a surface of constant ellipsoid height: the
    /// surface's slopes `(ζ_x, ζ_y)` at the point, whose `z` varies with
    /// `(x, y)` by `J = [I; ∇ζᵀ]`.
    slopes: Vec<Option<[f64; 2]>>,
    /// The factor every entry was scaled by (the goodness-of-fit guard's
    /// `cost/dof` on a misfit), 1 otherwise.
    inflation: f64,
    /// Every target's position block, read once (the result's fields and
    /// the recovered biases' deviations each ask for it).
    blocks: OnceLock<Vec<Matrix3<f64>>>,
}

/// A spent angle's noise variance and its gradient in the position.
pub(crate) type SpentAngle = (f64, Vector3<f64>);

impl Covariance {
    pub(crate) fn new(inner: ctls_core::Covariance, unknowns: Unknowns) -> Self {
        Self {
            inner,
            unknowns,
            scale: None,
            widened: Vec::new(),
            recovered: Vec::new(),
            slopes: Vec::new(),
            inflation: 1.0,
            blocks: OnceLock::new(),
        }
    }

    /// With the dependent LS's `d(position)/d(square)` per unknown.
    pub(crate) fn with_scale(mut self, scale: Vec<f64>) -> Self {
        self.scale = Some(scale);
        self
    }

    pub(crate) fn with_recovered(mut self, recovered: Vec<[Option<SpentAngle>; 2]>) -> Self {
        self.recovered = recovered;
        self
    }

    pub(crate) fn with_slopes(mut self, slopes: Vec<Option<[f64; 2]>>) -> Self {
        self.slopes = slopes;
        self
    }

    /// Adds `extra` to target `p`'s position covariance: the second moment
    /// `w·d dᵀ` of a second image at offset `d` with probability `w`.
    pub(crate) fn widen_position(&mut self, p: usize, extra: Matrix3<f64>) {
        self.widened.push((p, extra));
    }

    /// Scales every entry by `factor` (≥ 1): a fit whose cost is far above
    /// its degrees of freedom has noise larger than stated, or a model
    /// that does not hold.
    pub(crate) fn inflate(&mut self, factor: f64) {
        self.inflation *= factor;
        self.blocks = OnceLock::new();
    }

    /// The factor the covariance was inflated by on a misfit (1 if not).
    pub fn inflation(&self) -> f64 {
        self.inflation
    }

    #[inline]
    fn entry(&self, i: usize, j: usize) -> f64 {
        let c = self.inner.get(i, j) * self.inflation;
        match &self.scale {
            Some(s) => s[i] * c * s[j],
            None => c,
        }
    }

    /// The 3×3 covariance of target `p`'s position; the rows of a known
    /// coordinate (`z` in 2D or under an exact altitude in a local frame)
    /// are zero. On a surface of constant ellipsoid height (an exact
    /// altitude in a geodetic frame) it is `J C Jᵀ` with `J = [I; ∇ζᵀ]`:
    /// singular across the surface, not along `z`. An ambiguous target's
    /// includes the spread to its other image.
    pub fn position(&self, p: usize) -> Matrix3<f64> {
        let blocks = self
            .blocks
            .get_or_init(|| (0..self.unknowns.targets()).map(|q| self.block(q)).collect());
        self.widened
            .iter()
            .filter(|(q, _)| *q == p)
            .fold(blocks[p], |c, (_, extra)| c + extra)
    }

    /// Target `p`'s position block, before any widening.
    fn block(&self, p: usize) -> Matrix3<f64> {
        let idx = self.unknowns.position_indices(p);
        let mut c = Matrix3::zeros();
        for (a, i) in idx.clone().enumerate() {
            for (b, j) in idx.clone().enumerate() {
                c[(a, b)] = self.entry(i, j);
            }
        }
        if let Some([zx, zy]) = self.slopes.get(p).copied().flatten() {
            for a in 0..2 {
                c[(2, a)] = zx * c[(0, a)] + zy * c[(1, a)];
                c[(a, 2)] = c[(2, a)];
            }
            c[(2, 2)] = zx * c[(2, 0)] + zy * c[(2, 1)];
        }
        c
    }

    /// `√trace` of target `p`'s position covariance: its RMS position
    /// error (m).
    pub fn position_rms(&self, p: usize) -> f64 {
        self.position(p).trace().max(0.0).sqrt()
    }

    /// Standard deviation of the azimuth bias that applies to target `p`
    /// (0 when there is none).
    pub fn azimuth_bias_std(&self, p: usize) -> f64 {
        self.angle_bias_std(p, 0, self.unknowns.azimuth_bias(p))
    }

    /// Standard deviation of the elevation bias that applies to target `p`.
    pub fn elevation_bias_std(&self, p: usize) -> f64 {
        self.angle_bias_std(p, 1, self.unknowns.elevation_bias(p))
    }

    fn angle_bias_std(&self, p: usize, k: usize, unknown: Option<usize>) -> f64 {
        if let Some((var, g)) = self.recovered.get(p).and_then(|r| r[k]) {
            return (var * self.inflation + g.dot(&(self.position(p) * g)))
                .max(0.0)
                .sqrt();
        }
        unknown.map_or(0.0, |i| self.entry(i, i).max(0.0).sqrt())
    }

    /// Standard deviation of transmitter `m`'s range bias (`None` when it
    /// is not an unknown).
    pub fn range_bias_std(&self, m: usize) -> Option<f64> {
        self.unknowns
            .range_bias(m)
            .map(|i| self.entry(i, i).max(0.0).sqrt())
    }

    /// The reciprocal condition number of the equilibrated information
    /// matrix (see [`ctls_core::Covariance::reciprocal_condition`]).
    pub fn reciprocal_condition(&self) -> f64 {
        self.inner.reciprocal_condition()
    }

    /// The covariance in the solver's unknowns (positions receiver-relative;
    /// after the dependent LS, of the squared coordinates; without the
    /// angles spent on their own biases, which are recovered from the
    /// positions).
    pub fn core(&self) -> &ctls_core::Covariance {
        &self.inner
    }
}
