//! How a problem states its equations: one [`Row`] at a time, pushed into
//! a [`RowWriter`].
//!
//! A separable problem's equation `i` is described by its residual `rᵢ`,
//! its perturbation coefficient `bᵢ = ∂rᵢ/∂eᵢ`, their gradients with
//! respect to the few parameters the equation touches and, for the exact
//! Newton step, the non-zero entries of their Hessians. The problem writes
//! this once, as a fixed-size [`Row`], whatever the solver does with it:
//! one row at a time ([`SeparableProblem::evaluate_row`](crate::SeparableProblem::evaluate_row))
//! or a local block at a time
//! ([`BlockProblem::evaluate_block`](crate::BlockProblem::evaluate_block)),
//! summed into the normal equations, recorded for a check, or frozen into
//! a linearisation. The row's size `N` is a constant, so the solver's
//! kernels unroll for it.
//!
//! ```
//! use ctls_core::{Order, Row, RowWriter};
//! // rᵢ = a·xᵢ + c − yᵢ over the unknowns [a, c] (indices 0 and 1): a
//! // straight-line fit with noise on yᵢ only (bᵢ = −1).
//! fn line_row(out: &mut RowWriter<'_>, x: &[f64], xi: f64, yi: f64) {
//!     let mut row = Row::new([0, 1]);
//!     row.residual = x[0] * xi + x[1] - yi;
//!     row.perturbation = -1.0;
//!     if out.order() >= Order::Gradient {
//!         row.grad_residual = [xi, 1.0];
//!     }
//!     out.push(&row, &[], &[]);
//! }
//! # let _ = line_row;
//! ```

/// How much of a row the solver needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Order {
    /// `rᵢ` and `bᵢ` only.
    Value,
    /// Also their gradients.
    Gradient,
    /// Also their Hessians.
    Hessian,
}

/// One equation touching exactly `N` parameters: its residual, its
/// perturbation coefficient and their gradients.
///
/// `vars` are global parameter indices (a local block's own and shared
/// ones, in any order); the gradients are indexed like `vars`. Entries the
/// writer's [`order`](crate::RowWriter::order) does not ask for may be left zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row<const N: usize> {
    /// The parameters the row touches.
    pub vars: [usize; N],
    /// The residual `rᵢ(X)`.
    pub residual: f64,
    /// The perturbation coefficient `bᵢ(X) = ∂rᵢ/∂eᵢ`.
    pub perturbation: f64,
    /// `∂rᵢ/∂x_{vars[k]}`.
    pub grad_residual: [f64; N],
    /// `∂bᵢ/∂x_{vars[k]}`.
    pub grad_perturbation: [f64; N],
}

impl<const N: usize> Row<N> {
    /// A row over `vars` with every value and derivative zero.
    #[inline(always)]
    pub fn new(vars: [usize; N]) -> Self {
        Self {
            vars,
            residual: 0.0,
            perturbation: 0.0,
            grad_residual: [0.0; N],
            grad_perturbation: [0.0; N],
        }
    }
}

/// A second-derivative entry `(j, k, v)` of a row: `j`, `k` index its
/// `vars` (either order; one entry stands for both triangles; entries given
/// twice are summed).
pub type HessianEntry = (usize, usize, f64);

/// The `L` of a row whose places are not declared (see
/// [`RowWriter::push_local_first`](crate::RowWriter::push_local_first)).
pub(crate) const ANY_PLACES: usize = usize::MAX;

/// One of several noise terms of an equation: `∂rᵢ/∂e_t`, its gradient,
/// and the term's variance relative to the row's
/// [`noise_variance`](crate::SeparableProblem::noise_variance).
///
/// An equation whose residual depends on several independent noise terms
/// that enter no other equation (a point noisy in both coordinates, a
/// sensor position noisy in each axis) keeps `Σ` diagonal:
/// `Σᵢᵢ = wᵢ Σ_t ω_t b_t²`. [`RowWriter::push_terms`](crate::RowWriter::push_terms)
/// states such a row; the solver works with the folded coefficient
/// `βᵢ = √(Σ_t ω_t b_t²)`, exactly, with its exact derivatives. Term `t`'s
/// share of the row's optimal perturbation `eᵢ` is `ω_t b_t eᵢ / βᵢ`
/// ([`NoiseTerm::shares`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoiseTerm<const N: usize> {
    /// `b_t = ∂rᵢ/∂e_t`.
    pub coefficient: f64,
    /// `∂b_t/∂x_{vars[k]}`.
    pub gradient: [f64; N],
    /// `ω_t`, the term's variance relative to the row's (> 0).
    pub variance: f64,
}

impl<const N: usize> NoiseTerm<N> {
    /// A term with coefficient `b` and relative variance `variance`, its
    /// gradient zero.
    #[inline(always)]
    pub fn new(coefficient: f64, variance: f64) -> Self {
        Self {
            coefficient,
            gradient: [0.0; N],
            variance,
        }
    }

    /// Each term's share `ω_t b_t e / β` of a folded row's perturbation
    /// `e` (the entry of [`Solution::perturbation`](crate::Solution::perturbation)
    /// for the row): the optimal perturbation of each noise term.
    pub fn shares<const T: usize>(terms: &[Self; T], e: f64) -> [f64; T] {
        let beta = terms
            .iter()
            .map(|t| t.variance * t.coefficient * t.coefficient)
            .sum::<f64>()
            .sqrt();
        terms.map(|t| {
            if beta > 0.0 {
                t.variance * t.coefficient * e / beta
            } else {
                0.0
            }
        })
    }
}
