//! The linearisation of a separable problem: a weighted linear
//! least-squares problem.

use crate::block::BlockRows;
use crate::error::{CtlsError, Result, check_finite, check_len};
use crate::noise::Weighting;
use crate::separable::{Order, ParameterLayout, RowJet, SeparableProblem};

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
        let mut jet = RowJet::new(inner.max_row_vars());
        let mut variance = Vec::with_capacity(n);
        for i in 0..n {
            jet.reset(Order::Value);
            inner.evaluate_row(i, x0, &mut jet);
            let w = match weights {
                LinearWeights::Unit => 1.0,
                LinearWeights::Ctls(Weighting::MaximumLikelihood) => {
                    jet.perturbation.powi(2) * inner.noise_variance(i)
                }
                LinearWeights::Ctls(Weighting::Frobenius) => {
                    let g = inner.frobenius_gram(i).ok_or(CtlsError::WeightingUnavailable {
                        weighting: "frobenius",
                    })?;
                    jet.perturbation.powi(2) / g
                }
            };
            if !(w.is_finite() && w > 0.0 && jet.residual.is_finite()) {
                return Err(CtlsError::BadStart {
                    reason: crate::Breakdown::SingularPerturbationCovariance { equation: Some(i) },
                });
            }
            variance.push(w);
            // (The solver checks the blocks on its first pass.)
            if let Some(&v) = jet.vars().iter().find(|&&v| v >= layout.len()) {
                return Err(CtlsError::InvalidLayout {
                    reason: format!("equation {i} touches parameter {v} outside its layout"),
                });
            }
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

impl<P: SeparableProblem + ?Sized> SeparableProblem for Linearized<'_, P> {
    fn layout(&self) -> &ParameterLayout {
        self.inner.layout()
    }

    fn equations(&self) -> usize {
        self.variance.len()
    }

    fn max_row_vars(&self) -> usize {
        self.inner.max_row_vars()
    }

    fn noise_variance(&self, row: usize) -> f64 {
        self.variance[row]
    }

    fn is_linear(&self) -> bool {
        true
    }

    fn evaluate_row(&self, row: usize, x: &[f64], jet: &mut RowJet) {
        // The gradient at x₀ is needed for the residual away from x₀ even
        // when only values are asked for.
        jet.reset(Order::Gradient);
        self.inner.evaluate_row(row, &self.x0, jet);
        jet.freeze_at(x, &self.x0);
    }

    /// When the inner problem states its rows by blocks, so does its
    /// linearisation: the inner rows at `x₀`, frozen as they are pushed.
    fn evaluates_blocks(&self) -> bool {
        self.inner.evaluates_blocks()
    }

    fn block_rows(&self, b: usize) -> std::ops::Range<usize> {
        self.inner.block_rows(b)
    }

    fn evaluate_block(&self, b: usize, x: &[f64], rows: &mut BlockRows<'_>) {
        rows.frozen(x, &self.x0, |frozen| {
            self.inner.evaluate_block(b, &self.x0, frozen)
        });
    }
}
