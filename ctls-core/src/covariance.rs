//! First-order covariance of the estimate.

use std::sync::{Arc, OnceLock};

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

/// A covariance kept in factored form, its entries computed on request.
pub(crate) trait FactoredCovariance: std::fmt::Debug + Send + Sync {
    /// The order.
    fn dim(&self) -> usize;
    /// Entry `(i, j)`.
    fn get(&self, i: usize, j: usize) -> f64;
    /// The reciprocal condition number of the equilibrated information
    /// matrix, when it was left to be estimated on request.
    fn reciprocal_condition(&self) -> f64;
}

#[derive(Debug)]
enum Inner {
    Dense(Mat<f64>),
    Factored(Box<dyn FactoredCovariance>),
}

impl Inner {
    fn get(&self, i: usize, j: usize) -> f64 {
        match self {
            Self::Dense(m) => m[(i, j)],
            Self::Factored(a) => a.get(i, j),
        }
    }

    fn dim(&self) -> usize {
        match self {
            Self::Dense(m) => m.nrows(),
            Self::Factored(a) => a.dim(),
        }
    }
}

/// The first-order covariance of an estimate (the seed paper's eq. 16,
/// generalised to the chosen weighting), with its conditioning.
///
/// With the maximum-likelihood weighting it is `(JᵀΣ⁻¹J)⁻¹`, `J = ∂r/∂X`
/// and `Σ = B Q Bᵀ` at the estimate. With another weighting `W` it is the
/// sandwich `A⁻¹ (JᵀΣ_W⁻¹ B Q Bᵀ Σ_W⁻¹ J) A⁻¹`, `A = JᵀΣ_W⁻¹J`,
/// `Σ_W = B W Bᵀ`.
///
/// From the block (Schur) path the matrix is never formed: entries are
/// computed from the factorisation on request (`O(s)` each for `s` shared
/// unknowns), so a covariance of 10⁴ targets costs memory linear in the
/// number of targets. Cloning is cheap.
#[derive(Debug, Clone)]
pub struct Covariance {
    inner: Arc<Inner>,
    /// When this is a marginal of a larger covariance: its indices there.
    map: Option<Arc<[usize]>>,
    /// Known, or estimated on the first request (from the factorisation,
    /// shared by the clones and marginals).
    reciprocal_condition: Arc<OnceLock<f64>>,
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
        let llt = scaled.llt(Side::Lower).map_err(|_| CovarianceError::Singular)?;
        let inv = llt.inverse();
        let norm1 = |m: &Mat<f64>| {
            (0..n)
                .map(|j| (0..n).map(|i| m[(i, j)].abs()).sum::<f64>())
                .fold(0.0, f64::max)
        };
        let reciprocal_condition = 1.0 / (norm1(&scaled) * norm1(&inv));
        if !(reciprocal_condition > 64.0 * f64::EPSILON * n as f64) {
            return Err(CovarianceError::Singular);
        }
        let a_inv = Mat::from_fn(n, n, |i, j| d[i] * inv[(i, j)] * d[j]);
        let matrix = match m {
            None => a_inv,
            Some(m) => &a_inv * m * &a_inv,
        };
        Ok(Self {
            inner: Arc::new(Inner::Dense(matrix)),
            map: None,
            reciprocal_condition: Arc::new(OnceLock::from(reciprocal_condition)),
        })
    }

    /// From a factorisation, with its reciprocal condition number, or
    /// `None` to estimate it on request.
    pub(crate) fn from_factored(a: Box<dyn FactoredCovariance>, reciprocal_condition: Option<f64>) -> Self {
        Self {
            inner: Arc::new(Inner::Factored(a)),
            map: None,
            reciprocal_condition: Arc::new(reciprocal_condition.map_or_else(OnceLock::new, OnceLock::from)),
        }
    }

    fn index(&self, i: usize) -> usize {
        self.map.as_ref().map_or(i, |m| m[i])
    }

    /// The order `L`.
    pub fn dim(&self) -> usize {
        self.map.as_ref().map_or_else(|| self.inner.dim(), |m| m.len())
    }

    /// Entry `(i, j)`.
    ///
    /// # Panics
    /// If `i` or `j` is not below [`dim`](Self::dim).
    pub fn get(&self, i: usize, j: usize) -> f64 {
        self.inner.get(self.index(i), self.index(j))
    }

    /// Variance of unknown `i`.
    pub fn variance(&self, i: usize) -> f64 {
        self.get(i, i)
    }

    /// Standard deviation of unknown `i`.
    pub fn std_dev(&self, i: usize) -> f64 {
        self.variance(i).sqrt()
    }

    /// The covariance of the unknowns `indices`, in that order.
    pub fn marginal(&self, indices: &[usize]) -> Mat<f64> {
        Mat::from_fn(indices.len(), indices.len(), |a, b| {
            self.get(indices[a], indices[b])
        })
    }

    /// The covariance of the unknowns `indices` (a marginal), as a
    /// covariance of its own (a view: nothing is copied); the conditioning
    /// reported stays that of the whole information matrix.
    pub fn restrict(&self, indices: &[usize]) -> Self {
        Self {
            inner: Arc::clone(&self.inner),
            map: Some(indices.iter().map(|&i| self.index(i)).collect()),
            reciprocal_condition: Arc::clone(&self.reciprocal_condition),
        }
    }

    /// The whole matrix.
    pub fn to_dense(&self) -> Mat<f64> {
        let n = self.dim();
        Mat::from_fn(n, n, |i, j| self.get(i, j))
    }

    /// The reciprocal 1-norm condition number of the equilibrated
    /// information matrix `D A D`, `D = diag(A)^{-1/2}`: near 1 for a
    /// well-posed problem, near machine precision when some combination of
    /// unknowns is barely determined. Exact on the dense path; on the block
    /// path a Hager–Higham estimate (as LAPACK's `dpocon`), typically
    /// within a factor of a few, made on the first request when the
    /// inverse's trace already bounds the conditioning away from
    /// singular (its solves are then not spent on every covariance).
    pub fn reciprocal_condition(&self) -> f64 {
        *self.reciprocal_condition.get_or_init(|| match &*self.inner {
            Inner::Factored(f) => f.reciprocal_condition(),
            // (Always known.)
            Inner::Dense(_) => f64::NAN,
        })
    }
}
