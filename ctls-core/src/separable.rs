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

use crate::block::BlockRows;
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
/// [`RowJet::set_vars`], in that order; the solver zero-fills the
/// gradients before each call, so a problem only writes the non-zero
/// entries. Second derivatives are kept as a list of the entries added (rows
/// of pseudo-linear problems have few), so that nothing of size `n²` is
/// cleared or read per row.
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
    /// `[∇r (n), ∇b (n)]` for the current `n`.
    grad: Vec<f64>,
    /// Non-zero entries `(j, k, value)`, `j ≥ k`, of `∇²r` and `∇²b`.
    hess_r: Vec<(usize, usize, f64)>,
    hess_b: Vec<(usize, usize, f64)>,
}

/// Adds `v` to entry `(j, k)` of a symmetric sparse list (`j ≥ k`
/// stored). Entries given twice are summed where the list is read, so
/// nothing is searched here.
#[inline]
fn add_sym(list: &mut Vec<(usize, usize, f64)>, n: usize, j: usize, k: usize, v: f64) {
    assert!(
        j < n && k < n,
        "second derivative ({j}, {k}) of a row touching {n} parameters"
    );
    list.push((j.max(k), j.min(k), v));
}

impl RowJet {
    /// A jet for rows touching at most `capacity` parameters.
    pub fn new(capacity: usize) -> Self {
        let pairs = capacity * (capacity + 1) / 2;
        Self {
            order: Order::Hessian,
            capacity,
            nvars: 0,
            vars: vec![0; capacity],
            residual: 0.0,
            perturbation: 0.0,
            grad: vec![0.0; 2 * capacity],
            hess_r: Vec::with_capacity(pairs),
            hess_b: Vec::with_capacity(pairs),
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
        self.hess_r.clear();
        self.hess_b.clear();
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
        if self.order >= Order::Gradient {
            for g in &mut self.grad[..2 * n] {
                *g = 0.0;
            }
        }
        self.hess_r.clear();
        self.hess_b.clear();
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
        &mut self.grad[..n]
    }

    /// `∂bᵢ/∂x_{vars[k]}`, indexed by `k`.
    #[inline]
    pub fn grad_perturbation(&mut self) -> &mut [f64] {
        let n = self.nvars;
        &mut self.grad[n..2 * n]
    }

    /// Adds `v` to `∂²rᵢ/∂x_{vars[j]}∂x_{vars[k]}` (one call sets both
    /// triangles; starts at zero).
    ///
    /// # Panics
    /// If `j` or `k` is not below the number of parameters set.
    #[track_caller]
    #[inline]
    pub fn add_hess_residual(&mut self, j: usize, k: usize, v: f64) {
        add_sym(&mut self.hess_r, self.nvars, j, k, v);
    }

    /// Adds `v` to `∂²bᵢ/∂x_{vars[j]}∂x_{vars[k]}` (one call sets both
    /// triangles; starts at zero).
    ///
    /// # Panics
    /// If `j` or `k` is not below the number of parameters set.
    #[track_caller]
    #[inline]
    pub fn add_hess_perturbation(&mut self, j: usize, k: usize, v: f64) {
        add_sym(&mut self.hess_b, self.nvars, j, k, v);
    }

    /// Turns a row evaluated (to gradient order) at `x0` into its
    /// linearisation evaluated at `x`: `r ← r + ∇rᵀ(x − x0)`, `b = −1`,
    /// no second derivatives.
    pub(crate) fn freeze_at(&mut self, x: &[f64], x0: &[f64]) {
        let n = self.nvars;
        let (vars, grad) = (&self.vars[..n], &mut self.grad[..2 * n]);
        let (gr, gb) = grad.split_at_mut(n);
        self.residual += vars
            .iter()
            .zip(gr.iter())
            .map(|(&v, g)| g * (x[v] - x0[v]))
            .sum::<f64>();
        self.perturbation = -1.0;
        gb.fill(0.0);
        self.hess_r.clear();
        self.hess_b.clear();
    }

    #[inline]
    pub(crate) fn parts(&self) -> JetParts<'_> {
        let n = self.nvars;
        let (gr, gb) = self.grad[..2 * n].split_at(n);
        JetParts {
            vars: &self.vars[..n],
            grad_r: gr,
            grad_b: gb,
            hess_r: &self.hess_r,
            hess_b: &self.hess_b,
        }
    }
}

pub(crate) struct JetParts<'a> {
    pub vars: &'a [usize],
    pub grad_r: &'a [f64],
    pub grad_b: &'a [f64],
    /// `(j, k, value)`, `j ≥ k`.
    pub hess_r: &'a [(usize, usize, f64)],
    pub hess_b: &'a [(usize, usize, f64)],
}

/// A CTLS problem in which equation `i` depends on noise component `i`
/// only (every `Fⱼ` diagonal, `K = N`) and the noise covariance is
/// diagonal.
///
/// This is the structure of most pseudo-linear localisation problems (each
/// pseudo-linear equation comes from one measurement). Rows are evaluated
/// one at a time through a [`RowJet`]; see the module documentation for the
/// cost. A problem whose rows group by local block may also state them a
/// block at a time ([`evaluates_blocks`](Self::evaluates_blocks)), which the
/// solver then uses for its Newton and information passes. With `W = Q` the weight of row `i` is its noise variance; with the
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

    /// Whether the problem also states its rows a local block at a time
    /// ([`block_rows`](Self::block_rows),
    /// [`evaluate_block`](Self::evaluate_block)); default `false`.
    ///
    /// The solver then assembles the normal equations block by block: the
    /// block's unknowns are loaded once, each row's size is a constant, and
    /// no per-row bookkeeping is left (see [`BlockRows`]). Both statements
    /// must describe the same rows: [`check_block_rows`](crate::check_block_rows)
    /// compares them.
    fn evaluates_blocks(&self) -> bool {
        false
    }

    /// The equations of local block `b`: consecutive, the blocks' ranges in
    /// order and together every equation (a problem with rows outside the
    /// blocks keeps the row path). Only called when
    /// [`evaluates_blocks`](Self::evaluates_blocks).
    fn block_rows(&self, b: usize) -> Range<usize> {
        let _ = b;
        0..0
    }

    /// Evaluates the equations of local block `b` at `x`, in order, to the
    /// order `rows.order()` asks for, pushing each into `rows`. Only called
    /// when [`evaluates_blocks`](Self::evaluates_blocks).
    fn evaluate_block(&self, b: usize, x: &[f64], rows: &mut BlockRows<'_>) {
        let _ = (b, x, rows);
    }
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
