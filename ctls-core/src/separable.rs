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
//! A problem of this kind states each equation as a [`Row`](crate::Row)
//! (its residual `rᵢ`, perturbation coefficient `bᵢ = ∂rᵢ/∂eᵢ`, their
//! derivatives with respect to the few parameters the equation touches)
//! and the noise variance. The solver then works in `O(N)` instead of
//! `O(N³)`, and — when the parameters split into many small local blocks
//! plus a few shared ones — eliminates the local blocks by a Schur
//! complement.

use std::ops::Range;

use crate::error::{CtlsError, Result};
use crate::layout::ParameterLayout;
use crate::row::Order;
use crate::writer::{RecordedRow, RowRecords, RowWriter, Sink};

/// A CTLS problem in which equation `i` depends on noise component `i`
/// only (every `Fⱼ` diagonal, `K = N`) and the noise covariance is
/// diagonal.
///
/// This is the structure of most pseudo-linear localisation problems (each
/// pseudo-linear equation comes from one measurement). A problem states
/// its layout, its number of equations, each equation's noise variance,
/// and each equation through [`evaluate_row`](Self::evaluate_row). With
/// `W = Q` the weight of row `i` is its noise variance; with the
/// Frobenius weighting it is `1 / Gᵢᵢ`, `Gᵢᵢ = Σⱼ Fⱼ(i, i)²`.
///
/// A problem whose equations group by local block (each block's rows
/// consecutive) should also implement [`BlockProblem`] and return itself
/// from [`blocks`](Self::blocks): the solver then sums the normal
/// equations a block at a time, straight into the block's storage.
///
/// # Example
///
/// A circle through points whose radial coordinate is noisy, `x = [cx,
/// cy, ρ]`, stated as `rᵢ = ‖pᵢ − c‖ − ρ`:
///
/// ```
/// use ctls_core::{CtlsSolver, Order, ParameterLayout, Row, RowWriter, SeparableProblem, SolverOptions};
///
/// struct Circle { points: Vec<[f64; 2]>, layout: ParameterLayout }
///
/// impl SeparableProblem for Circle {
///     fn layout(&self) -> &ParameterLayout { &self.layout }
///     fn equations(&self) -> usize { self.points.len() }
///     fn noise_variance(&self, _row: usize) -> f64 { 1e-4 }
///     fn evaluate_row(&self, i: usize, x: &[f64], out: &mut RowWriter<'_>) {
///         let (dx, dy) = (self.points[i][0] - x[0], self.points[i][1] - x[1]);
///         let d = dx.hypot(dy);
///         let mut row = Row::new([0, 1, 2]);
///         row.residual = d - x[2];
///         row.perturbation = -1.0;
///         if out.order() >= Order::Gradient {
///             row.grad_residual = [-dx / d, -dy / d, -1.0];
///         }
///         // ∇²d: (I − nnᵀ)/d over (cx, cy).
///         let (nx, ny) = (dx / d, dy / d);
///         let hess = [(0, 0, (1.0 - nx * nx) / d), (1, 1, (1.0 - ny * ny) / d), (0, 1, -nx * ny / d)];
///         out.push(&row, if out.order() >= Order::Hessian { &hess } else { &[] }, &[]);
///     }
/// }
///
/// let points = (0..12).map(|k| {
///     let a = k as f64 * 0.5;
///     [1.0 + 2.0 * a.cos(), -1.0 + 2.0 * a.sin()]
/// }).collect();
/// let circle = Circle { points, layout: ParameterLayout::dense(3) };
/// let solution = CtlsSolver::new(SolverOptions::default())?.solve_separable(&circle, &[0.5, -0.5, 1.5])?;
/// assert!(solution.report.termination.converged());
/// assert!((solution.x[2] - 2.0).abs() < 1e-9);
/// # Ok::<(), ctls_core::CtlsError>(())
/// ```
pub trait SeparableProblem {
    /// The split of the unknowns into local blocks and shared parameters.
    fn layout(&self) -> &ParameterLayout;

    /// `N`, the number of equations.
    fn equations(&self) -> usize;

    /// `Qᵢᵢ`, the variance of the noise term of equation `i` (> 0).
    fn noise_variance(&self, row: usize) -> f64;

    /// Evaluates equation `row` at `x` to the order `out.order()` asks for
    /// and pushes it: exactly one [`RowWriter::push`]. A row touches the
    /// same parameters at every evaluation (the solver checks them against
    /// the layout on its first pass only).
    fn evaluate_row(&self, row: usize, x: &[f64], out: &mut RowWriter<'_>);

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

    /// The problem's statement by local blocks, if it has one: a
    /// [`BlockProblem`] returns `Some(self)`.
    fn blocks(&self) -> Option<&dyn BlockProblem> {
        None
    }
}

/// A separable problem whose equations group by local block: block `b`'s
/// equations are consecutive, the blocks' ranges follow each other and
/// together cover every equation, and each of them touches block `b`'s
/// parameters and shared ones only.
///
/// The solver then assembles the normal equations block by block, summing
/// each row's terms straight into the block's part of the system. The
/// default [`evaluate_block`](Self::evaluate_block) pushes the block's rows
/// one by one through [`evaluate_row`](SeparableProblem::evaluate_row); a
/// problem overrides it to share work between a block's rows (loading the
/// block's unknowns once, a norm common to its rows). Both must state the
/// same rows: [`check_block_rows`](crate::check_block_rows) compares them.
pub trait BlockProblem: SeparableProblem {
    /// The equations of local block `b`.
    fn block_rows(&self, b: usize) -> Range<usize>;

    /// Evaluates the equations of local block `b` at `x`, in order, to the
    /// order `out.order()` asks for, pushing each into `out`.
    fn evaluate_block(&self, b: usize, x: &[f64], out: &mut RowWriter<'_>) {
        for i in self.block_rows(b) {
            self.evaluate_row(i, x, out);
        }
    }
}

/// Evaluates row `i` of `problem` at `x` into `records` (appended).
pub(crate) fn record_row<P: SeparableProblem + ?Sized>(
    problem: &P,
    i: usize,
    x: &[f64],
    order: Order,
    records: &mut RowRecords,
) -> Result<()> {
    let mut record = |_: usize, row: &RecordedRow<'_>| records.push(row);
    let mut out = RowWriter::new(order, i, 1, Sink::Visit(&mut record));
    problem.evaluate_row(i, x, &mut out);
    out.finish().map_err(|_| CtlsError::InvalidLayout {
        reason: format!("equation {i} was not stated as exactly one valid row"),
    })
}

/// Calls `f` with every row of `problem` evaluated at `x` to `order`, in
/// equation order: what the solver sees of the problem, without copying
/// it (by blocks when the problem states its rows by blocks). Errors if an
/// equation is not stated as exactly one valid row.
pub fn for_each_row<P: SeparableProblem + ?Sized>(
    problem: &P,
    x: &[f64],
    order: Order,
    mut f: impl FnMut(usize, &RecordedRow<'_>),
) -> Result<()> {
    let n = problem.equations();
    let layout = problem.layout();
    let outcome = match problem.blocks().filter(|_| layout.blocks() > 0) {
        Some(blocks) => (|| {
            let mut next = 0;
            for b in 0..layout.blocks() {
                let rows = blocks.block_rows(b);
                if rows.start != next || rows.end < rows.start || rows.end > n {
                    return Err(crate::Breakdown::InvalidRow { equation: next });
                }
                let mut out = RowWriter::new(order, rows.start, rows.len(), Sink::Visit(&mut f));
                blocks.evaluate_block(b, x, &mut out);
                out.finish()?;
                next = rows.end;
            }
            if next == n {
                Ok(())
            } else {
                Err(crate::Breakdown::InvalidRow { equation: next })
            }
        })(),
        None => {
            let mut out = RowWriter::new(order, 0, n, Sink::Visit(&mut f));
            for i in 0..n {
                problem.evaluate_row(i, x, &mut out);
                if out.pushed() != i + 1 {
                    break;
                }
            }
            out.finish()
        }
    };
    outcome.map_err(|e| CtlsError::InvalidLayout {
        reason: match e {
            crate::Breakdown::InvalidRow { equation } => {
                format!("equation {equation} was not stated as exactly one valid row")
            }
            other => other.to_string(),
        },
    })
}

impl RowRecords {
    /// Every row of `problem` evaluated at `x` to `order`, in equation
    /// order (replacing what was recorded). Errors if a row is not stated
    /// as exactly one row.
    pub fn record<P: SeparableProblem + ?Sized>(
        &mut self,
        problem: &P,
        x: &[f64],
        order: Order,
    ) -> Result<()> {
        self.clear();
        for_each_row(problem, x, order, |_, row| self.push(row))
    }
}

/// Checks that every row of `problem`, evaluated at `x`, is one row
/// touching valid parameters of at most one local block.
pub(crate) fn validate_rows<P: SeparableProblem + ?Sized>(problem: &P, x: &[f64]) -> Result<()> {
    let layout = problem.layout();
    let mut records = RowRecords::default();
    for row in 0..problem.equations() {
        records.clear();
        record_row(problem, row, x, Order::Value, &mut records)?;
        let mut owner = None;
        for &v in records.get(0).vars {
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
