//! The linearisation of a separable problem: a weighted linear
//! least-squares problem.

use crate::error::{CtlsError, Result, check_finite, check_len};
use crate::layout::ParameterLayout;
use crate::noise::Weighting;
use crate::separable::{BlockProblem, SeparableProblem};
use crate::writer::{Frozen, RowWriter};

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
/// Nothing is stored but the point: each row is evaluated afresh at `x₀`
/// when asked for (a solve asks once), with its perturbation coefficient
/// frozen there — `bᵢ(x₀)` under the CTLS weights, −1 under unit weights,
/// no gradient — and the noise variance of [`LinearWeights`]: the weight
/// `1/(wᵢ bᵢ(x₀)²)` is then formed as the row is summed, and building the
/// linearisation costs no pass over the rows of its own.
#[derive(Debug, Clone)]
pub struct Linearized<'a, P: ?Sized> {
    inner: &'a P,
    x0: Vec<f64>,
    weights: LinearWeights,
    /// The inner Frobenius Gram diagonal `gᵢ` under the Frobenius weights
    /// (empty otherwise).
    grams: Vec<f64>,
}

impl<'a, P: SeparableProblem + ?Sized> Linearized<'a, P> {
    /// Linearises `inner` at `x0`. The rows are checked by the solve: a
    /// frozen weight that is not finite and positive is a
    /// [`CtlsError::BadStart`], a row naming a parameter outside the layout
    /// an [`CtlsError::InvalidLayout`].
    pub fn new(inner: &'a P, x0: &[f64], weights: LinearWeights) -> Result<Self> {
        check_len("linearisation point", inner.layout().len(), x0.len())?;
        check_finite("linearisation point", x0)?;
        let grams = if weights == LinearWeights::Ctls(Weighting::Frobenius) {
            (0..inner.equations())
                .map(|i| inner.frobenius_gram(i))
                .collect::<Option<Vec<f64>>>()
                .ok_or(CtlsError::WeightingUnavailable {
                    weighting: "frobenius",
                })?
        } else {
            Vec::new()
        };
        Ok(Self {
            inner,
            x0: x0.to_vec(),
            weights,
            grams,
        })
    }

    /// The linearisation point.
    pub fn point(&self) -> &[f64] {
        &self.x0
    }

    /// The frozen variance `bᵢ(x₀)² wᵢ` of row `row` whose frozen
    /// coefficient is `b` (as its rows state it), formed as the solver
    /// forms it: 1 under unit weights, `b² wᵢ` under the ML weights,
    /// `b²/gᵢ` under the Frobenius weights (NaN for a row beyond the
    /// problem's).
    pub fn frozen_variance(&self, row: usize, b: f64) -> f64 {
        match self.weights {
            LinearWeights::Unit => 1.0,
            LinearWeights::Ctls(Weighting::MaximumLikelihood) => b.powi(2) * self.inner.noise_variance(row),
            LinearWeights::Ctls(Weighting::Frobenius) => {
                self.grams.get(row).map_or(f64::NAN, |g| b.powi(2) / g)
            }
        }
    }

    /// How the rows are frozen: `bᵢ(x₀)` kept under the CTLS weights, −1
    /// under unit weights; the sums form the variance `bᵢ(x₀)² wᵢ` (or
    /// `bᵢ(x₀)²/gᵢ`) as a stored weight would be formed.
    fn frozen(&self) -> Frozen<'_> {
        match self.weights {
            LinearWeights::Unit => Frozen::MinusOne,
            LinearWeights::Ctls(Weighting::MaximumLikelihood) => Frozen::KeepB,
            LinearWeights::Ctls(Weighting::Frobenius) => Frozen::Gram(&self.grams),
        }
    }
}

impl<P: SeparableProblem + ?Sized> SeparableProblem for Linearized<'_, P> {
    fn layout(&self) -> &ParameterLayout {
        self.inner.layout()
    }

    fn equations(&self) -> usize {
        self.inner.equations()
    }

    /// `wᵢ` of the weights: 1, the inner problem's variance, or `1/gᵢ` of
    /// its Frobenius Gram diagonal (the frozen `bᵢ(x₀)²` comes with the row).
    fn noise_variance(&self, row: usize) -> f64 {
        match self.weights {
            LinearWeights::Unit => 1.0,
            LinearWeights::Ctls(Weighting::MaximumLikelihood) => self.inner.noise_variance(row),
            LinearWeights::Ctls(Weighting::Frobenius) => self.grams.get(row).map_or(f64::NAN, |g| 1.0 / g),
        }
    }

    fn is_linear(&self) -> bool {
        true
    }

    /// The inner row at `x₀`, frozen: `r + ∇rᵀ(x − x₀)`, `b = bᵢ(x₀)`
    /// (or −1 under unit weights).
    fn evaluate_row(&self, row: usize, x: &[f64], out: &mut RowWriter<'_>) {
        out.frozen(x, &self.x0, self.frozen(), |frozen| {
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
            out.frozen(x, &self.x0, self.frozen(), |frozen| {
                inner.evaluate_block(b, &self.x0, frozen)
            });
        }
    }
}
