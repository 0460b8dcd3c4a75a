//! Noise covariance, the Frobenius Gram matrix and the weighting choice.

use faer::linalg::solvers::{Llt, Solve};
use faer::{Mat, MatRef, Side};

use crate::error::{CtlsError, Result};

/// A symmetric positive definite `K × K` matrix over the noise components:
/// the noise covariance `Q = cov(E)` or the Frobenius Gram matrix
/// `G = Σⱼ FⱼᵀFⱼ`.
#[derive(Debug, Clone, PartialEq)]
pub enum NoiseMatrix {
    /// A diagonal matrix, stored as its diagonal.
    Diagonal(Vec<f64>),
    /// A dense symmetric matrix (only its lower triangle is read).
    Dense(Mat<f64>),
}

/// Every entry of a diagonal weighting finite and positive; `what` names
/// it in the error.
pub(crate) fn check_positive_diagonal(what: &str, d: &[f64]) -> Result<()> {
    let good = |v: &f64| v.is_finite() & (*v > 0.0);
    // The common case checked without an early exit (the loop vectorises);
    // only a bad diagonal is searched.
    if d.iter().fold(true, |ok, v| ok & good(v)) {
        return Ok(());
    }
    match d.iter().position(|v| !good(v)) {
        None => Ok(()),
        Some(i) => Err(CtlsError::SingularWeighting {
            what: format!("{what}: diagonal entry {i} is {}", d[i]),
        }),
    }
}

impl NoiseMatrix {
    /// `v · I` of size `k`.
    pub fn scaled_identity(k: usize, v: f64) -> Self {
        Self::Diagonal(vec![v; k])
    }

    /// The order `K` of the matrix.
    pub fn dim(&self) -> usize {
        match self {
            Self::Diagonal(d) => d.len(),
            Self::Dense(m) => m.nrows(),
        }
    }

    /// Checks that the matrix is square of order `k`, finite and positive
    /// definite; `what` names it in the error.
    pub fn validate(&self, what: &'static str, k: usize) -> Result<()> {
        crate::error::check_len(what, k, self.dim())?;
        match self {
            Self::Diagonal(d) => check_positive_diagonal(what, d)?,
            Self::Dense(m) => {
                crate::error::check_len(what, k, m.ncols())?;
                if !m.is_all_finite() {
                    return Err(CtlsError::NonFinite { what });
                }
                if m.llt(Side::Lower).is_err() {
                    return Err(CtlsError::SingularWeighting {
                        what: format!("{what} is not positive definite"),
                    });
                }
            }
        }
        Ok(())
    }

    /// Diagonal entry `i`.
    pub fn diagonal_entry(&self, i: usize) -> f64 {
        match self {
            Self::Diagonal(d) => d[i],
            Self::Dense(m) => m[(i, i)],
        }
    }
}

/// The weighting `W` of the CTLS cost `f(X) = rᵀ (B W Bᵀ)⁻¹ r`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Weighting {
    /// `W = Q`, the covariance of the noise `E`. The minimiser is the
    /// maximum-likelihood estimate to first order, the minimum cost is
    /// approximately χ² with `N − L` degrees of freedom, and the covariance
    /// is `(JᵀΣ⁻¹J)⁻¹`. The default.
    #[default]
    MaximumLikelihood,
    /// `W = G⁻¹` with `G = Σⱼ FⱼᵀFⱼ`: the seed paper's Frobenius-norm
    /// weighting (its eq. 10–11). Not maximum likelihood when the noise
    /// components differ in variance or unit; the covariance is then the
    /// sandwich form.
    Frobenius,
}

impl Weighting {
    /// A short name for messages.
    pub fn name(self) -> &'static str {
        match self {
            Self::MaximumLikelihood => "maximum-likelihood",
            Self::Frobenius => "frobenius",
        }
    }
}

/// The operator `v ↦ W v`, built once before the iteration.
#[derive(Debug)]
pub(crate) enum WeightOp {
    Diagonal(Vec<f64>),
    Dense(Mat<f64>),
    /// `W = G⁻¹`, applied by solving with the Cholesky factor of `G`.
    InverseDense(Llt<f64>),
}

impl WeightOp {
    /// `W = m` (for `m = Q`).
    pub(crate) fn from_matrix(m: &NoiseMatrix) -> Self {
        match m {
            NoiseMatrix::Diagonal(d) => Self::Diagonal(d.clone()),
            NoiseMatrix::Dense(a) => Self::Dense(symmetrized(a.as_ref())),
        }
    }

    /// `W = m⁻¹` (for `m = G`); `m` must have been validated.
    pub(crate) fn inverse_of(m: &NoiseMatrix, what: &'static str) -> Result<Self> {
        match m {
            NoiseMatrix::Diagonal(d) => Ok(Self::Diagonal(d.iter().map(|v| 1.0 / v).collect())),
            NoiseMatrix::Dense(a) => {
                a.llt(Side::Lower)
                    .map(Self::InverseDense)
                    .map_err(|_| CtlsError::SingularWeighting {
                        what: format!("{what} is not positive definite"),
                    })
            }
        }
    }

    /// `W · m` for a `K × n` matrix.
    pub(crate) fn apply(&self, m: MatRef<'_, f64>) -> Mat<f64> {
        match self {
            Self::Diagonal(d) => Mat::from_fn(m.nrows(), m.ncols(), |i, j| d[i] * m[(i, j)]),
            Self::Dense(a) => a * m,
            Self::InverseDense(llt) => llt.solve(m),
        }
    }
}

/// The full symmetric matrix whose lower triangle is that of `a`.
pub(crate) fn symmetrized(a: MatRef<'_, f64>) -> Mat<f64> {
    Mat::from_fn(
        a.nrows(),
        a.ncols(),
        |i, j| {
            if i >= j { a[(i, j)] } else { a[(j, i)] }
        },
    )
}
