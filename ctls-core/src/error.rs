//! Typed errors of the solver.

use std::fmt;

/// Why an evaluation of the CTLS cost could not be completed.
///
/// A breakdown during an iteration is reported in
/// [`Termination::NumericalBreakdown`](crate::Termination::NumericalBreakdown)
/// together with the last good estimate; at the starting point it is an
/// error ([`CtlsError::BadStart`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Breakdown {
    /// `Σ(X) = B(X) W B(X)ᵀ` is singular or not positive definite: some
    /// equation no longer depends on the noise (for a diagonal map, the
    /// equation index is given).
    SingularPerturbationCovariance {
        /// The equation whose perturbation coefficient vanished, when known.
        equation: Option<usize>,
    },
    /// The residual, the Jacobian or the perturbation map returned a
    /// non-finite number.
    NonFiniteEvaluation,
    /// The damping needed to make the Newton system positive definite grew
    /// beyond any meaningful value.
    DampingOverflow,
    /// An equation of a separable problem touched a parameter outside its
    /// layout, or the parameters of two local blocks (a bug in the
    /// problem's statement).
    InvalidRow {
        /// The equation.
        equation: usize,
    },
}

impl fmt::Display for Breakdown {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::SingularPerturbationCovariance { equation: Some(i) } => write!(
                f,
                "the perturbation covariance is singular (equation {i} no longer depends on the noise)"
            ),
            Self::SingularPerturbationCovariance { equation: None } => {
                write!(f, "the perturbation covariance B W Bᵀ is singular")
            }
            Self::NonFiniteEvaluation => write!(f, "the model returned a non-finite value"),
            Self::DampingOverflow => write!(f, "the damping of the Newton system overflowed"),
            Self::InvalidRow { equation } => write!(
                f,
                "equation {equation} touches a parameter outside the layout or the parameters of two local blocks"
            ),
        }
    }
}

impl std::error::Error for Breakdown {}

/// Errors returned for unusable input or an unusable starting point.
///
/// Non-convergence is *not* an error: it is reported in the
/// [`Report`](crate::Report) of a successful solve.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CtlsError {
    /// An array or matrix does not have the size the problem declares.
    #[error("dimension mismatch in {what}: expected {expected}, got {got}")]
    DimensionMismatch {
        /// What was measured.
        what: &'static str,
        /// The size the problem declares.
        expected: usize,
        /// The size that was supplied.
        got: usize,
    },
    /// A value that must be finite is NaN or infinite.
    #[error("non-finite value in {what}")]
    NonFinite {
        /// Where the value was found.
        what: &'static str,
    },
    /// A noise covariance or Frobenius Gram matrix is singular, indefinite
    /// or has a non-positive diagonal entry.
    #[error("singular or non-positive weighting: {what}")]
    SingularWeighting {
        /// Which matrix, and where.
        what: String,
    },
    /// An index is outside the range its matrix allows.
    #[error("{what} {index} is out of range: it must be below {bound}")]
    IndexOutOfRange {
        /// Which index.
        what: &'static str,
        /// The index given.
        index: usize,
        /// The number of rows or columns it indexes.
        bound: usize,
    },
    /// A problem's structure cannot be used as stated (a structure matrix
    /// of the wrong shape, an equation without noise, …).
    #[error("invalid structure: {reason}")]
    InvalidStructure {
        /// What is wrong, naming the matrix, row or index.
        reason: String,
    },
    /// Fewer equations than unknowns.
    #[error("not identifiable: {equations} equations for {unknowns} unknowns")]
    NotIdentifiable {
        /// Number of equations.
        equations: usize,
        /// Number of unknowns.
        unknowns: usize,
    },
    /// The problem cannot supply the requested weighting.
    #[error("weighting {weighting} is not available for this problem")]
    WeightingUnavailable {
        /// The requested weighting.
        weighting: &'static str,
    },
    /// A solver option is out of range.
    #[error("invalid solver option {option}: {reason}")]
    InvalidOption {
        /// The option's field name.
        option: &'static str,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// The cost cannot be evaluated at the starting point.
    #[error("the starting point is unusable: {reason}")]
    BadStart {
        /// What went wrong.
        reason: Breakdown,
    },
    /// The parameter layout is inconsistent (block sizes, or an equation
    /// touching parameters of two local blocks).
    #[error("invalid parameter layout: {reason}")]
    InvalidLayout {
        /// What is inconsistent.
        reason: String,
    },
    /// A covariance asked for on its own
    /// ([`CtlsSolver::covariance`](crate::CtlsSolver::covariance)) is not
    /// available at the point.
    #[error("no covariance: {0}")]
    Covariance(#[from] crate::CovarianceError),
}

/// Shorthand for results of this crate.
pub type Result<T, E = CtlsError> = std::result::Result<T, E>;

pub(crate) fn check_len(what: &'static str, expected: usize, got: usize) -> Result<()> {
    if expected == got {
        Ok(())
    } else {
        Err(CtlsError::DimensionMismatch { what, expected, got })
    }
}

pub(crate) fn check_finite(what: &'static str, values: &[f64]) -> Result<()> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(CtlsError::NonFinite { what })
    }
}
