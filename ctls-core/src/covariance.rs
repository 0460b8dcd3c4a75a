//! First-order covariance of the estimate.

use faer::linalg::solvers::DenseSolveCore;
use faer::{Mat, Side};

/// Why no covariance is available.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum CovarianceError {
    /// [`SolverOptions::covariance`](crate::SolverOptions::covariance) was
    /// off.
    #[error("the covariance was not requested")]
    NotRequested,
    /// The information matrix `JᵀΣ⁻¹J` is singular: some combination of
    /// the unknowns is not determined by the data to first order.
    #[error("the information matrix is singular: the estimate is not locally identifiable")]
    Singular,
    /// The model could not be evaluated at the estimate.
    #[error("the model could not be evaluated at the estimate")]
    Breakdown,
}

/// The first-order covariance of an estimate (the seed paper's eq. 16,
/// generalised to the chosen weighting), with its conditioning.
///
/// With the maximum-likelihood weighting it is `(JᵀΣ⁻¹J)⁻¹`, `J = ∂r/∂X`
/// and `Σ = B Q Bᵀ` at the estimate. With another weighting `W` it is the
/// sandwich `A⁻¹ (JᵀΣ_W⁻¹ B Q Bᵀ Σ_W⁻¹ J) A⁻¹`, `A = JᵀΣ_W⁻¹J`,
/// `Σ_W = B W Bᵀ`.
#[derive(Debug, Clone)]
pub struct Covariance {
    matrix: Mat<f64>,
    reciprocal_condition: f64,
}

impl Covariance {
    /// From a dense information matrix `a` (and the sandwich middle `m`).
    pub(crate) fn from_dense_information(
        a: &Mat<f64>,
        m: Option<&Mat<f64>>,
    ) -> Result<Self, CovarianceError> {
        let n = a.nrows();
        let mut d = vec![0.0; n];
        for (i, di) in d.iter_mut().enumerate() {
            let v = a[(i, i)];
            if !(v.is_finite() && v > 0.0) {
                return Err(CovarianceError::Singular);
            }
            *di = 1.0 / v.sqrt();
        }
        // Equilibrate before factoring: unknowns of mixed units (metres,
        // radians) would otherwise make the condition number meaningless.
        let scaled = Mat::from_fn(n, n, |i, j| {
            let (p, q) = if i >= j { (i, j) } else { (j, i) };
            d[i] * a[(p, q)] * d[j]
        });
        let eig = scaled
            .self_adjoint_eigenvalues(Side::Lower)
            .map_err(|_| CovarianceError::Singular)?;
        let (lo, hi) = eig
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(lo, hi), &v| (lo.min(v), hi.max(v)));
        let reciprocal_condition = if hi > 0.0 { (lo / hi).max(0.0) } else { 0.0 };
        if !(reciprocal_condition > 64.0 * f64::EPSILON * n as f64) {
            return Err(CovarianceError::Singular);
        }
        let llt = scaled.llt(Side::Lower).map_err(|_| CovarianceError::Singular)?;
        let inv = llt.inverse();
        let a_inv = Mat::from_fn(n, n, |i, j| d[i] * inv[(i, j)] * d[j]);
        let matrix = match m {
            None => a_inv,
            Some(m) => &a_inv * m * &a_inv,
        };
        Ok(Self {
            matrix,
            reciprocal_condition,
        })
    }

    /// The order `L`.
    pub fn dim(&self) -> usize {
        self.matrix.nrows()
    }

    /// Entry `(i, j)`.
    pub fn get(&self, i: usize, j: usize) -> f64 {
        self.matrix[(i, j)]
    }

    /// Variance of unknown `i`.
    pub fn variance(&self, i: usize) -> f64 {
        self.matrix[(i, i)]
    }

    /// Standard deviation of unknown `i`.
    pub fn std_dev(&self, i: usize) -> f64 {
        self.variance(i).sqrt()
    }

    /// The covariance of the unknowns `indices`, in that order.
    pub fn marginal(&self, indices: &[usize]) -> Mat<f64> {
        Mat::from_fn(indices.len(), indices.len(), |a, b| {
            self.matrix[(indices[a], indices[b])]
        })
    }

    /// The covariance of the unknowns `indices` (a marginal), as a
    /// covariance of its own; the conditioning reported stays that of the
    /// whole information matrix.
    pub fn restrict(&self, indices: &[usize]) -> Self {
        Self {
            matrix: self.marginal(indices),
            reciprocal_condition: self.reciprocal_condition,
        }
    }

    /// The whole matrix.
    pub fn to_dense(&self) -> Mat<f64> {
        self.matrix.clone()
    }

    /// The reciprocal 2-norm condition number of the equilibrated
    /// information matrix `D A D`, `D = diag(A)^{-1/2}`: near 1 for a
    /// well-posed problem, near machine precision when some combination of
    /// unknowns is barely determined.
    pub fn reciprocal_condition(&self) -> f64 {
        self.reciprocal_condition
    }
}
