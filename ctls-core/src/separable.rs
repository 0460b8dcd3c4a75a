//! Problems whose equations each carry exactly one noise term.
//!
//! When every `Fⱼ` is diagonal (equation `i` depends on noise component `i`
//! only) the perturbation map `B(X)` is diagonal, `Σ = B W Bᵀ` is diagonal
//! with `Σᵢᵢ = bᵢ² wᵢ`, and the CTLS cost separates into a sum over
//! equations,
//!
//! ```text
//! f(X) = Σᵢ rᵢ(X)² / (bᵢ(X)² wᵢ).
//! ```
//!
//! A problem of this kind describes each equation by its residual `rᵢ`, its
//! perturbation coefficient `bᵢ = ∂rᵢ/∂eᵢ`, their derivatives with respect
//! to the few parameters the equation touches, and the noise variance. The
//! solver then works in `O(N)` instead of `O(N³)`, and — when the
//! parameters split into many small local blocks plus a few shared ones —
//! eliminates the local blocks by a Schur complement.

use std::ops::Range;

use crate::error::{CtlsError, Result};

/// How the unknowns split into local blocks and shared parameters.
///
/// The parameter vector is ordered `[block 0, block 1, …, shared]`. Every
/// equation may touch the parameters of at most one local block plus any
/// shared parameters: this is what makes the normal equations
/// block-arrowhead. A layout with no blocks (everything shared) is the
/// dense case.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParameterLayout {
    offsets: Vec<usize>,
    shared: usize,
}

impl ParameterLayout {
    /// All `n` parameters shared: no block structure.
    pub fn dense(n: usize) -> Self {
        Self {
            offsets: vec![0],
            shared: n,
        }
    }

    /// `blocks` local blocks of `block_size` parameters each, then `shared`
    /// shared parameters.
    pub fn uniform(blocks: usize, block_size: usize, shared: usize) -> Self {
        Self {
            offsets: (0..=blocks).map(|b| b * block_size).collect(),
            shared,
        }
    }

    /// Local blocks of the given sizes, then `shared` shared parameters.
    pub fn from_block_sizes(sizes: &[usize], shared: usize) -> Self {
        let mut offsets = Vec::with_capacity(sizes.len() + 1);
        offsets.push(0);
        let mut acc = 0;
        for s in sizes {
            acc += s;
            offsets.push(acc);
        }
        Self { offsets, shared }
    }

    /// Total number of parameters `L`.
    pub fn len(&self) -> usize {
        self.shared_start() + self.shared
    }

    /// Whether there are no parameters at all.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Number of local blocks.
    pub fn blocks(&self) -> usize {
        self.offsets.len() - 1
    }

    /// Parameter indices of local block `b`.
    pub fn block(&self, b: usize) -> Range<usize> {
        self.offsets[b]..self.offsets[b + 1]
    }

    /// Number of shared parameters.
    pub fn shared(&self) -> usize {
        self.shared
    }

    /// Index of the first shared parameter.
    pub fn shared_start(&self) -> usize {
        self.offsets[self.offsets.len() - 1]
    }

    /// The local block that owns parameter `i`, or `None` if it is shared
    /// (or out of range).
    pub fn block_of(&self, i: usize) -> Option<usize> {
        if i >= self.shared_start() {
            return None;
        }
        // offsets is sorted; the owner is the last offset <= i.
        match self.offsets.binary_search(&i) {
            Ok(mut b) => {
                // Skip empty blocks that start at the same offset.
                while self.offsets[b + 1] == i {
                    b += 1;
                }
                Some(b)
            }
            Err(b) => Some(b - 1),
        }
    }

    /// Largest local block size.
    pub fn max_block_size(&self) -> usize {
        self.offsets.windows(2).map(|w| w[1] - w[0]).max().unwrap_or(0)
    }
}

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

/// One equation's residual and perturbation coefficient with their
/// derivatives, filled by [`SeparableProblem::evaluate_row`].
///
/// Derivatives are taken with respect to the parameters listed by
/// [`RowJet::set_vars`], in that order; the solver zero-fills them before
/// each call, so a problem only writes the non-zero entries.
#[derive(Debug, Clone)]
pub struct RowJet {
    order: Order,
    capacity: usize,
    nvars: usize,
    vars: Vec<usize>,
    /// The residual `rᵢ(X)`.
    pub residual: f64,
    /// The perturbation coefficient `bᵢ(X) = ∂rᵢ/∂eᵢ`.
    pub perturbation: f64,
    /// `[∇r (n), ∇b (n), ∇²r (n²), ∇²b (n²)]` for the current `n`: one
    /// block, zeroed by one fill per row.
    buf: Vec<f64>,
}

impl RowJet {
    /// A jet for rows touching at most `capacity` parameters.
    pub fn new(capacity: usize) -> Self {
        Self {
            order: Order::Hessian,
            capacity,
            nvars: 0,
            vars: vec![0; capacity],
            residual: 0.0,
            perturbation: 0.0,
            buf: vec![0.0; 2 * capacity + 2 * capacity * capacity],
        }
    }

    /// Prepares the jet for a new evaluation to `order` (the solver does
    /// this before each call; a problem that evaluates rows itself, e.g. an
    /// adaptor, does it too).
    #[inline]
    pub fn reset(&mut self, order: Order) {
        self.order = order;
        self.nvars = 0;
        self.residual = 0.0;
        self.perturbation = 0.0;
    }

    /// What the solver asks for; a problem may skip the rest.
    #[inline]
    pub fn order(&self) -> Order {
        self.order
    }

    /// Declares the (global) indices of the parameters this row touches and
    /// zeroes the derivative storage.
    ///
    /// # Panics
    /// If more indices are given than [`SeparableProblem::max_row_vars`]
    /// declared: a programming error in the problem.
    #[track_caller]
    #[inline]
    pub fn set_vars(&mut self, vars: &[usize]) {
        let n = vars.len();
        assert!(
            n <= self.capacity,
            "row touches {n} parameters, more than max_row_vars = {}",
            self.capacity
        );
        self.nvars = n;
        self.vars[..n].copy_from_slice(vars);
        let used = match self.order {
            Order::Value => 0,
            Order::Gradient => 2 * n,
            Order::Hessian => 2 * n + 2 * n * n,
        };
        self.buf[..used].fill(0.0);
    }

    /// The parameters this row touches.
    #[inline]
    pub fn vars(&self) -> &[usize] {
        &self.vars[..self.nvars]
    }

    /// `∂rᵢ/∂x_{vars[k]}`, indexed by `k`.
    #[inline]
    pub fn grad_residual(&mut self) -> &mut [f64] {
        let n = self.nvars;
        &mut self.buf[..n]
    }

    /// `∂bᵢ/∂x_{vars[k]}`, indexed by `k`.
    #[inline]
    pub fn grad_perturbation(&mut self) -> &mut [f64] {
        let n = self.nvars;
        &mut self.buf[n..2 * n]
    }

    /// Sets `∂²rᵢ/∂x_{vars[j]}∂x_{vars[k]}` (both triangles).
    #[inline]
    pub fn set_hess_residual(&mut self, j: usize, k: usize, v: f64) {
        let n = self.nvars;
        self.buf[2 * n + j + k * n] = v;
        self.buf[2 * n + k + j * n] = v;
    }

    /// Sets `∂²bᵢ/∂x_{vars[j]}∂x_{vars[k]}` (both triangles).
    #[inline]
    pub fn set_hess_perturbation(&mut self, j: usize, k: usize, v: f64) {
        let n = self.nvars;
        let o = 2 * n + n * n;
        self.buf[o + j + k * n] = v;
        self.buf[o + k + j * n] = v;
    }

    #[inline]
    pub(crate) fn parts(&self) -> JetParts<'_> {
        let n = self.nvars;
        let (g, h) = self.buf.split_at(2 * n);
        let (hr, hb) = h.split_at(n * n);
        JetParts {
            vars: &self.vars[..n],
            grad_r: &g[..n],
            grad_b: &g[n..],
            hess_r: hr,
            hess_b: &hb[..n * n],
        }
    }
}

pub(crate) struct JetParts<'a> {
    pub vars: &'a [usize],
    pub grad_r: &'a [f64],
    pub grad_b: &'a [f64],
    pub hess_r: &'a [f64],
    pub hess_b: &'a [f64],
}

/// A CTLS problem in which equation `i` depends on noise component `i`
/// only (every `Fⱼ` diagonal, `K = N`) and the noise covariance is
/// diagonal.
///
/// This is the structure of most pseudo-linear localisation problems (each
/// pseudo-linear equation comes from one measurement). Rows are evaluated
/// one at a time through a [`RowJet`]; see the module documentation for the
/// cost. With `W = Q` the weight of row `i` is its noise variance; with the
/// Frobenius weighting it is `1 / Gᵢᵢ`, `Gᵢᵢ = Σⱼ Fⱼ(i, i)²`.
pub trait SeparableProblem {
    /// The split of the unknowns into local blocks and shared parameters.
    fn layout(&self) -> &ParameterLayout;

    /// `N`, the number of equations.
    fn equations(&self) -> usize;

    /// The largest number of parameters any one equation touches.
    fn max_row_vars(&self) -> usize;

    /// `Qᵢᵢ`, the variance of the noise term of equation `i` (> 0).
    fn noise_variance(&self, row: usize) -> f64;

    /// `Gᵢᵢ = Σⱼ Fⱼ(i, i)²` for the paper's Frobenius weighting, if defined.
    fn frobenius_gram(&self, row: usize) -> Option<f64> {
        let _ = row;
        None
    }

    /// Whether every residual is affine in `x` and every perturbation
    /// coefficient constant (a weighted linear least-squares problem): the
    /// solver then takes one exact Newton step.
    fn is_linear(&self) -> bool {
        false
    }

    /// Evaluates equation `row` at `x` to the order `jet.order()` asks for:
    /// call [`RowJet::set_vars`] first, then set `residual`, `perturbation`
    /// and the derivatives. A row touches the same parameters at every
    /// evaluation: the solver checks them against the layout on its first
    /// pass only.
    fn evaluate_row(&self, row: usize, x: &[f64], jet: &mut RowJet);
}

/// Checks that every row of `problem`, evaluated at `x`, touches valid
/// parameters of at most one local block.
pub(crate) fn validate_rows<P: SeparableProblem + ?Sized>(problem: &P, x: &[f64]) -> Result<()> {
    let layout = problem.layout();
    let mut jet = RowJet::new(problem.max_row_vars());
    for row in 0..problem.equations() {
        jet.reset(Order::Value);
        problem.evaluate_row(row, x, &mut jet);
        let mut owner = None;
        for &v in jet.vars() {
            if v >= layout.len() {
                return Err(CtlsError::InvalidLayout {
                    reason: format!(
                        "equation {row} touches parameter {v}, but there are {}",
                        layout.len()
                    ),
                });
            }
            if let Some(b) = layout.block_of(v) {
                match owner {
                    None => owner = Some(b),
                    Some(o) if o != b => {
                        return Err(CtlsError::InvalidLayout {
                            reason: format!("equation {row} touches local blocks {o} and {b}"),
                        });
                    }
                    _ => {}
                }
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn block_of_maps_parameters_to_owners() {
        let l = ParameterLayout::from_block_sizes(&[2, 0, 3], 2);
        assert_eq!(l.len(), 7);
        assert_eq!(l.block_of(0), Some(0));
        assert_eq!(l.block_of(1), Some(0));
        assert_eq!(l.block_of(2), Some(2));
        assert_eq!(l.block_of(4), Some(2));
        assert_eq!(l.block_of(5), None);
        assert_eq!(ParameterLayout::dense(3).block_of(0), None);
    }
}
