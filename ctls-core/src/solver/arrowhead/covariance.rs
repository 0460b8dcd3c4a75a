//! The covariance of a factored arrowhead system, entry by entry.

use super::ArrowheadSystem;
use super::kernels::{backward, block_inverse_parts, dot, forward};
use super::structure::SHARED;
use crate::covariance::{Covariance, CovarianceError, FactoredCovariance};
use crate::solver::system::NormalSystem;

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
        let inv_norm = self.inverse_norm1_estimate();
        let reciprocal_condition = if norm > 0.0 && inv_norm > 0.0 {
            1.0 / (norm * inv_norm)
        } else {
            0.0
        };
        if !(reciprocal_condition > 64.0 * f64::EPSILON * n as f64) {
            return Err(CovarianceError::Singular);
        }
        Ok(Covariance::from_factored(
            Box::new(ArrowheadCovariance::new(self, scale, middle)),
            reciprocal_condition,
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
}

impl ArrowheadCovariance {
    fn new(sys: ArrowheadSystem, scale: Vec<f64>, middle: Option<ArrowheadSystem>) -> Self {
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
}
