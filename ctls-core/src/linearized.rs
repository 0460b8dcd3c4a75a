//! The linearisation of a separable problem: a weighted linear
//! least-squares problem.

use crate::error::{CtlsError, Result, check_finite, check_len};
use crate::layout::ParameterLayout;
use crate::noise::Weighting;
use crate::row::Order;
use crate::separable::{BlockProblem, SeparableProblem, for_each_row};
use crate::writer::{RecordedRow, RowWriter};

/// The weights of a [`Linearized`] problem.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinearWeights {
    /// Every equation weighted 1: ordinary least squares on the residuals.
    Unit,
    /// The CTLS weights `1/(bᵢ(x₀)² wᵢ)` frozen at the linearisation point:
    /// the weighted LS that one Gauss–Newton step of the CTLS cost with
    /// fixed `Σ` solves.
    Ctls(Weighting),
}

/// `rᵢ(x₀) + ∇rᵢ(x₀)ᵀ(x − x₀)` with frozen weights: the pseudo-linear
/// "plain LS" (coefficients evaluated at a first guess) of any separable
/// problem. Solving it with [`CtlsSolver::solve_separable`](crate::CtlsSolver::solve_separable)
/// takes one Newton step (the problem is linear) and returns the WLS
/// solution with its covariance.
///
/// Nothing but the weights is stored: each row is evaluated afresh at `x₀`
/// when asked for (a solve asks once), so building the linearisation costs
/// one cheap pass instead of a pass and a copy of every gradient.
#[derive(Debug, Clone)]
pub struct Linearized<'a, P: ?Sized> {
    inner: &'a P,
    x0: Vec<f64>,
    variance: Vec<f64>,
}

impl<'a, P: SeparableProblem + ?Sized> Linearized<'a, P> {
    /// Linearises `inner` at `x0`.
    pub fn new(inner: &'a P, x0: &[f64], weights: LinearWeights) -> Result<Self> {
        check_len("linearisation point", inner.layout().len(), x0.len())?;
        check_finite("linearisation point", x0)?;
        let n = inner.equations();
        let layout = inner.layout();
        let mut variance = Vec::with_capacity(n);
        let mut failed = None;
        for_each_row(inner, x0, Order::Value, |i, row| {
            if failed.is_none() {
                match linear_weight(inner, weights, layout, i, row) {
                    Ok(w) => variance.push(w),
                    Err(e) => failed = Some(e),
                }
            }
        })?;
        if let Some(e) = failed {
            return Err(e);
        }
        Ok(Self {
            inner,
            x0: x0.to_vec(),
            variance,
        })
    }

    /// The linearisation point.
    pub fn point(&self) -> &[f64] {
        &self.x0
    }
}

/// The frozen variance of row `i` of `inner`, stated as `row` at `x₀`.
fn linear_weight<P: SeparableProblem + ?Sized>(
    inner: &P,
    weights: LinearWeights,
    layout: &ParameterLayout,
    i: usize,
    row: &RecordedRow<'_>,
) -> Result<f64> {
    let w = match weights {
        LinearWeights::Unit => 1.0,
        LinearWeights::Ctls(Weighting::MaximumLikelihood) => {
            row.perturbation.powi(2) * inner.noise_variance(i)
        }
        LinearWeights::Ctls(Weighting::Frobenius) => {
            let g = inner.frobenius_gram(i).ok_or(CtlsError::WeightingUnavailable {
                weighting: "frobenius",
            })?;
            row.perturbation.powi(2) / g
        }
    };
    if !(w.is_finite() && w > 0.0 && row.residual.is_finite()) {
        return Err(CtlsError::BadStart {
            reason: crate::Breakdown::SingularPerturbationCovariance { equation: Some(i) },
        });
    }
    // (The solver checks the blocks on its first pass.)
    if let Some(&v) = row.vars.iter().find(|&&v| v >= layout.len()) {
        return Err(CtlsError::InvalidLayout {
            reason: format!("equation {i} touches parameter {v} outside its layout"),
        });
    }
    Ok(w)
}

impl<P: SeparableProblem + ?Sized> SeparableProblem for Linearized<'_, P> {
    fn layout(&self) -> &ParameterLayout {
        self.inner.layout()
    }

    fn equations(&self) -> usize {
        self.variance.len()
    }

    fn noise_variance(&self, row: usize) -> f64 {
        self.variance[row]
    }

    fn is_linear(&self) -> bool {
        true
    }

    /// The inner row at `x₀`, frozen: `r + ∇rᵀ(x − x₀)`, `b = −1`.
    fn evaluate_row(&self, row: usize, x: &[f64], out: &mut RowWriter<'_>) {
        out.frozen(x, &self.x0, |frozen| {
            self.inner.evaluate_row(row, &self.x0, frozen)
        });
    }

    /// When the inner problem states its rows by blocks, so does its
    /// linearisation.
    fn blocks(&self) -> Option<&dyn BlockProblem> {
        self.inner.blocks().map(|_| self as &dyn BlockProblem)
    }
}

/// The inner problem's blocks at `x₀`, frozen as they are pushed.
impl<P: SeparableProblem + ?Sized> BlockProblem for Linearized<'_, P> {
    fn block_rows(&self, b: usize) -> std::ops::Range<usize> {
        self.inner.blocks().map_or(0..0, |inner| inner.block_rows(b))
    }

    fn evaluate_block(&self, b: usize, x: &[f64], out: &mut RowWriter<'_>) {
        if let Some(inner) = self.inner.blocks() {
            out.frozen(x, &self.x0, |frozen| inner.evaluate_block(b, &self.x0, frozen));
        }
    }
}
