//! The covariance of a factored arrowhead system, entry by entry.

use super::ArrowheadSystem;
use super::kernels::{backward, block_inverse_parts, dot, forward};
use crate::covariance::{Covariance, CovarianceError, FactoredCovariance};
use crate::solver::system::NormalSystem;
use crate::solver::workspace::SHARED;

impl ArrowheadSystem {
    /// The covariance `A⁻¹` (or the sandwich `A⁻¹ M A⁻¹`) with its
    /// conditioning; `A` is an information matrix.
    pub(super) fn covariance(mut self, middle: Option<Self>) -> Result<Covariance, CovarianceError> {
        let n = self.dim();
        let mut scale = vec![0.0; n];
        for (i, sc) in scale.iter_mut().enumerate() {
            let v = match (self.st.owner[i], self.st.local[i] as usize) {
                (SHARED, k) => self.ss()[k + k * self.st.s],
                (b, k) => {
                    let nb = self.st.size[b as usize];
                    self.d()[self.st.d_off[b as usize] + k + k * nb]
                }
            };
            if !(v.is_finite() && v > 0.0) {
                return Err(CovarianceError::Singular);
            }
            *sc = 1.0 / v.sqrt();
        }
        if !self.factor_scaled(&scale, 0.0) {
            return Err(CovarianceError::Singular);
        }
        let norm = self.scaled_norm1(&scale);
        let threshold = 64.0 * f64::EPSILON * n as f64;
        let cov = ArrowheadCovariance::new(self, scale, middle, norm);
        // ‖Ã⁻¹‖₁ ≤ √n ‖Ã⁻¹‖₂ ≤ √n trace(Ã⁻¹) (Ã⁻¹ is positive definite): when
        // that bound already keeps the reciprocal condition number above the
        // threshold (with a margin for rounding), the estimate, which is
        // never below the true value, would pass too, and is left for a
        // request.
        let trace: f64 = (0..n).map(|i| cov.inverse_scaled(i, i)).sum();
        let bound = 1.0 / (norm * (n as f64).sqrt() * trace);
        if bound.is_finite() && bound > 4.0 * threshold {
            return Ok(Covariance::from_factored(Box::new(cov), None));
        }
        let reciprocal_condition = cov.reciprocal_condition_estimate();
        if !(reciprocal_condition > threshold) {
            return Err(CovarianceError::Singular);
        }
        Ok(Covariance::from_factored(
            Box::new(cov),
            Some(reciprocal_condition),
        ))
    }
}

/// The inverse of a factored arrowhead matrix, by blocks:
/// `Σ_bb = D̃_b⁻¹ + W_b S̃⁻¹ W_bᵀ`, `Σ_bc = W_b S̃⁻¹ W_cᵀ`, `Σ_bs = −W_b S̃⁻¹`,
/// `Σ_ss = S̃⁻¹`, with `W_b = D̃_b⁻¹ C̃_b = L_b⁻ᵀ Y_b` (in scaled
/// coordinates). With a sandwich middle `M`, entries are computed from
/// columns of `A⁻¹` instead.
#[derive(Debug, Clone)]
pub(crate) struct ArrowheadCovariance {
    sys: ArrowheadSystem,
    scale: Vec<f64>,
    /// `D̃_b⁻¹` per block (`n_b²`), `W_b` and `V_b = W_b S̃⁻¹` (`n_b × s`).
    dinv: Vec<f64>,
    w: Vec<f64>,
    v: Vec<f64>,
    sinv: Vec<f64>,
    middle: Option<ArrowheadSystem>,
    /// `‖Ã‖₁`, for the condition estimate.
    norm: f64,
}

impl ArrowheadCovariance {
    fn new(sys: ArrowheadSystem, scale: Vec<f64>, middle: Option<ArrowheadSystem>, norm: f64) -> Self {
        let s = sys.st.s;
        let mut dinv = vec![0.0; sys.st.c0];
        let mut w = sys.fy.clone();
        let mut sinv = vec![0.0; s * s];
        for k in 0..s {
            let col = &mut sinv[k * s..(k + 1) * s];
            col[k] = 1.0;
            forward(&sys.fs, s, col);
            backward(&sys.fs, s, col);
        }
        let mut v = vec![0.0; w.len()];
        for b in 0..sys.blocks() {
            let (n, dof, cof) = (sys.st.size[b], sys.st.d_off[b], sys.st.c_off[b]);
            let l = &sys.fd[dof..dof + n * n];
            let (dinv_b, w_b, v_b) = (
                &mut dinv[dof..dof + n * n],
                &mut w[cof..cof + n * s],
                &mut v[cof..cof + n * s],
            );
            with_size!(n, |m| block_inverse_parts(l, &sinv, dinv_b, w_b, v_b, m, s));
        }
        Self {
            sys,
            scale,
            dinv,
            w,
            v,
            sinv,
            middle,
            norm,
        }
    }

    /// `1/(‖Ã‖₁ est‖Ã⁻¹‖₁)`, the Hager–Higham estimate (0 if either norm
    /// vanishes).
    fn reciprocal_condition_estimate(&self) -> f64 {
        let inv_norm = self.sys.inverse_norm1_estimate();
        if self.norm > 0.0 && inv_norm > 0.0 {
            1.0 / (self.norm * inv_norm)
        } else {
            0.0
        }
    }

    pub(crate) fn dim(&self) -> usize {
        self.scale.len()
    }

    /// `(A⁻¹)_ij` in scaled coordinates.
    fn inverse_scaled(&self, i: usize, j: usize) -> f64 {
        let sys = &self.sys;
        let s = sys.st.s;
        match (
            (sys.st.owner[i], sys.st.local[i] as usize),
            (sys.st.owner[j], sys.st.local[j] as usize),
        ) {
            ((SHARED, a), (SHARED, b)) => self.sinv[a + b * s],
            ((SHARED, a), (bj, lj)) | ((bj, lj), (SHARED, a)) => {
                -self.v[sys.st.c_off[bj as usize] + lj * s + a]
            }
            ((bi, li), (bj, lj)) => {
                let (ci, cj) = (sys.st.c_off[bi as usize], sys.st.c_off[bj as usize]);
                let mut v = dot(
                    &self.v[ci + li * s..ci + (li + 1) * s],
                    &self.w[cj + lj * s..cj + (lj + 1) * s],
                );
                if bi == bj {
                    v += self.dinv[sys.st.d_off[bi as usize] + li + lj * sys.st.size[bi as usize]];
                }
                v
            }
        }
    }

    /// Column `j` of `A⁻¹` (original coordinates).
    fn inverse_column(&self, j: usize) -> Vec<f64> {
        let n = self.dim();
        let mut col: Vec<f64> = (0..n).map(|i| self.inverse_scaled(i, j)).collect();
        for (i, c) in col.iter_mut().enumerate() {
            *c *= self.scale[i] * self.scale[j];
        }
        col
    }

    pub(crate) fn get(&self, i: usize, j: usize) -> f64 {
        match &self.middle {
            None => self.scale[i] * self.inverse_scaled(i, j) * self.scale[j],
            Some(m) => {
                // (A⁻¹ M A⁻¹)_ij = colᵢᵀ M colⱼ.
                let (ci, cj) = (self.inverse_column(i), self.inverse_column(j));
                let mut mc = vec![0.0; cj.len()];
                m.mul(&cj, &mut mc);
                ci.iter().zip(&mc).map(|(a, b)| a * b).sum()
            }
        }
    }
}

impl FactoredCovariance for ArrowheadCovariance {
    fn dim(&self) -> usize {
        ArrowheadCovariance::dim(self)
    }

    fn get(&self, i: usize, j: usize) -> f64 {
        ArrowheadCovariance::get(self, i, j)
    }

    fn reciprocal_condition(&self) -> f64 {
        self.reciprocal_condition_estimate()
    }
}
