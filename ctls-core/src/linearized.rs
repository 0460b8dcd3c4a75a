//! The linearisation of a separable problem: a weighted linear
//! least-squares problem.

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
#[derive(Debug, Clone)]
pub struct Linearized<'a, P: ?Sized> {
    inner: &'a P,
    x0: Vec<f64>,
    r0: Vec<f64>,
    variance: Vec<f64>,
    /// Per row: the touched parameters and `∇rᵢ(x₀)`, `k` slots each.
    vars: Vec<usize>,
    grads: Vec<f64>,
    counts: Vec<usize>,
    k: usize,
}

impl<'a, P: SeparableProblem + ?Sized> Linearized<'a, P> {
    /// Linearises `inner` at `x0`.
    pub fn new(inner: &'a P, x0: &[f64], weights: LinearWeights) -> Result<Self> {
        check_len("linearisation point", inner.layout().len(), x0.len())?;
        check_finite("linearisation point", x0)?;
        let n = inner.equations();
        let layout = inner.layout();
        let k = inner.max_row_vars();
        let mut jet = RowJet::new(k);
        let mut out = Self {
            inner,
            x0: x0.to_vec(),
            r0: Vec::with_capacity(n),
            variance: Vec::with_capacity(n),
            vars: vec![0; n * k],
            grads: vec![0.0; n * k],
            counts: Vec::with_capacity(n),
            k,
        };
        for i in 0..n {
            jet.reset(Order::Gradient);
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
            out.r0.push(jet.residual);
            out.variance.push(w);
            let parts = jet.parts();
            // (The solver checks the blocks on its first pass.)
            if let Some(&v) = parts.vars.iter().find(|&&v| v >= layout.len()) {
                return Err(CtlsError::InvalidLayout {
                    reason: format!("equation {i} touches parameter {v} outside its layout"),
                });
            }
            out.counts.push(parts.vars.len());
            out.vars[i * k..i * k + parts.vars.len()].copy_from_slice(parts.vars);
            out.grads[i * k..i * k + parts.vars.len()].copy_from_slice(parts.grad_r);
        }
        check_finite("gradients at the linearisation point", &out.grads)?;
        Ok(out)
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
        self.r0.len()
    }

    fn max_row_vars(&self) -> usize {
        self.k
    }

    fn noise_variance(&self, row: usize) -> f64 {
        self.variance[row]
    }

    fn is_linear(&self) -> bool {
        true
    }

    fn evaluate_row(&self, row: usize, x: &[f64], jet: &mut RowJet) {
        let c = self.counts[row];
        let vars = &self.vars[row * self.k..row * self.k + c];
        let grads = &self.grads[row * self.k..row * self.k + c];
        jet.set_vars(vars);
        jet.residual = self.r0[row]
            + vars
                .iter()
                .zip(grads)
                .map(|(&v, g)| g * (x[v] - self.x0[v]))
                .sum::<f64>();
        jet.perturbation = -1.0;
        if jet.order() >= Order::Gradient {
            jet.grad_residual().copy_from_slice(grads);
        }
    }
}
