//! The general (dense) statement of a pseudo-linear CTLS problem.

use faer::MatMut;

use crate::noise::NoiseMatrix;

/// Sizes of a CTLS problem.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dimensions {
    /// `N`, the number of equations (rows of `H`, entries of `Z`).
    pub equations: usize,
    /// `L`, the number of unknowns (entries of `X`).
    pub parameters: usize,
    /// `K`, the number of noise components (entries of `E`).
    pub noise: usize,
}

/// A pseudo-linear problem with errors in the data, stated for the general
/// (dense) CTLS solver.
///
/// The model is the constraint of the seed paper's eq. 9,
///
/// ```text
/// r(X) + B(X) E = 0,     r(X) = H(X) X − Z,     B(X) = Σⱼ xⱼ Fⱼ − F_{L+1},
/// ```
///
/// where `E ~ N(0, Q)` is the noise of the measured data, `Fⱼ = ∂H̄_{·j}/∂E`
/// and `F_{L+1} = ∂Z̄/∂E` (so the noise-free data are the measured data
/// plus `Fⱼ E`). `H` may depend on `X`, and then so may the `Fⱼ`; the trait
/// therefore asks for `B(X)` and its derivatives rather than for the `Fⱼ`
/// themselves, which lets a problem keep them implicit. Eliminating `E`
/// gives the cost (eq. 11)
///
/// ```text
/// f(X) = r(X)ᵀ Σ(X)⁻¹ r(X),     Σ(X) = B(X) W B(X)ᵀ,
/// ```
///
/// with `W = Q` (maximum likelihood) or `W = G⁻¹` (the paper's Frobenius
/// weighting). The solver needs, besides `r` and `B`, the first and second
/// derivatives of the scalar `λᵀ (r(X) + B(X) e)` for given `λ` and `e`;
/// `docs/ctls-derivation.md` derives why these suffice for the exact
/// Hessian.
///
/// Matrices are written into caller-allocated, zero-filled views of the
/// right size. Implementations must not panic on finite input; non-finite
/// output is detected by the solver and reported.
///
/// A problem with many equations whose noise components each enter a few
/// of them should also state `B` sparsely
/// ([`perturbation_pattern`](Self::perturbation_pattern),
/// [`perturbation_values`](Self::perturbation_values)); [`LinearCtls`](crate::LinearCtls)
/// does.
///
/// Problems whose equations each carry exactly one noise term are better
/// stated through [`SeparableProblem`](crate::SeparableProblem), which
/// works in `O(N)` and supports the block (Schur) path.
pub trait CtlsProblem {
    /// `N`, `L` and `K`.
    fn dimensions(&self) -> Dimensions;

    /// The residual `r(X) = H(X) X − Z` of the measured data (length `N`).
    fn residual(&self, x: &[f64], r: &mut [f64]);

    /// The Jacobian `J = ∂r/∂X` (`N × L`), including `(∂H/∂xᵢ) X` when `H`
    /// depends on `X`.
    fn jacobian(&self, x: &[f64], jac: MatMut<'_, f64>);

    /// The perturbation map `B(X) = ∂r/∂E = Σⱼ xⱼ Fⱼ − F_{L+1}` (`N × K`).
    fn perturbation_map(&self, x: &[f64], b: MatMut<'_, f64>);

    /// The positions `(equation, noise component)` where `B(X)` may be
    /// non-zero at any `X`, if the problem states `B` sparsely (repeated
    /// positions add up). The solver then assembles `Σ = B W Bᵀ` on the
    /// pattern this implies and factors it by sparse Cholesky: for
    /// Toeplitz or Hankel data `Σ` is banded and a solve takes time linear
    /// in `N`. Every equation must carry at least one noise component.
    fn perturbation_pattern(&self) -> Option<Vec<(usize, usize)>> {
        None
    }

    /// The problem as a separable one, when its noise components each
    /// enter one equation and `Q` is diagonal (`Σ` diagonal):
    /// [`CtlsSolver::solve`](crate::CtlsSolver::solve) then takes the
    /// separable path ([`Storage::Separable`](crate::Storage::Separable)).
    /// [`LinearCtls`](crate::LinearCtls) of that shape answers.
    fn separable_rows(&self) -> Option<&crate::SeparableRows> {
        None
    }

    /// The problem by blocks, when its noise couples the equations of
    /// small groups only and many unknowns are local to one group:
    /// [`CtlsSolver::solve`](crate::CtlsSolver::solve) then takes the
    /// coupled-block path ([`Storage::Blocks`](crate::Storage::Blocks)).
    /// [`LinearCtls`](crate::LinearCtls) of that shape answers.
    fn coupled_blocks(&self) -> Option<&crate::LinearBlocks> {
        None
    }

    /// The values of `B(X)` at the positions of
    /// [`perturbation_pattern`](Self::perturbation_pattern), in its order,
    /// written into a zero-filled `values`. Called only when the problem
    /// states a pattern; must agree with
    /// [`perturbation_map`](Self::perturbation_map).
    fn perturbation_values(&self, x: &[f64], values: &mut [f64]) {
        let _ = (x, values);
    }

    /// First derivatives of the bilinear form `λᵀ B(X) e`:
    /// `be_x = ∂(B(X) e)/∂X` (`N × L`, column `i` is `(∂B/∂xᵢ) e`) and
    /// `btl_x = ∂(B(X)ᵀ λ)/∂X` (`K × L`, column `i` is `(∂B/∂xᵢ)ᵀ λ`).
    /// For constant `Fⱼ`, columns `i ≤ L` are `Fᵢ e` and `Fᵢᵀ λ`.
    fn perturbation_map_derivatives(
        &self,
        x: &[f64],
        e: &[f64],
        lambda: &[f64],
        be_x: MatMut<'_, f64>,
        btl_x: MatMut<'_, f64>,
    );

    /// The Hessian `∇²_X [λᵀ (r(X) + B(X) e)]` (`L × L`) for fixed `λ`, `e`:
    /// the curvature of the residual and of the perturbation map. It is zero
    /// for the classical problem (constant `H`, constant `Fⱼ`).
    fn lagrangian_hessian(&self, x: &[f64], lambda: &[f64], e: &[f64], hess: MatMut<'_, f64>);

    /// The covariance `Q` of the noise `E` (`K × K`).
    fn noise_covariance(&self) -> NoiseMatrix;

    /// The Frobenius Gram matrix `G = Σⱼ₌₁^{L+1} FⱼᵀFⱼ` (`K × K`) for the
    /// paper's weighting, if the problem defines one. When the `Fⱼ` depend
    /// on `X`, the problem decides where they are evaluated.
    fn frobenius_gram(&self) -> Option<NoiseMatrix> {
        None
    }
}

/// A reference states the problem it refers to (so that a
/// [`CoupledBlockProblem`](crate::CoupledBlockProblem) can hand out its
/// stored blocks).
impl<P: CtlsProblem + ?Sized> CtlsProblem for &P {
    fn dimensions(&self) -> Dimensions {
        (**self).dimensions()
    }
    fn residual(&self, x: &[f64], r: &mut [f64]) {
        (**self).residual(x, r);
    }
    fn jacobian(&self, x: &[f64], jac: MatMut<'_, f64>) {
        (**self).jacobian(x, jac);
    }
    fn perturbation_map(&self, x: &[f64], b: MatMut<'_, f64>) {
        (**self).perturbation_map(x, b);
    }
    fn perturbation_pattern(&self) -> Option<Vec<(usize, usize)>> {
        (**self).perturbation_pattern()
    }
    fn separable_rows(&self) -> Option<&crate::SeparableRows> {
        (**self).separable_rows()
    }
    fn coupled_blocks(&self) -> Option<&crate::LinearBlocks> {
        (**self).coupled_blocks()
    }
    fn perturbation_values(&self, x: &[f64], values: &mut [f64]) {
        (**self).perturbation_values(x, values);
    }
    fn perturbation_map_derivatives(
        &self,
        x: &[f64],
        e: &[f64],
        lambda: &[f64],
        be_x: MatMut<'_, f64>,
        btl_x: MatMut<'_, f64>,
    ) {
        (**self).perturbation_map_derivatives(x, e, lambda, be_x, btl_x);
    }
    fn lagrangian_hessian(&self, x: &[f64], lambda: &[f64], e: &[f64], hess: MatMut<'_, f64>) {
        (**self).lagrangian_hessian(x, lambda, e, hess);
    }
    fn noise_covariance(&self) -> NoiseMatrix {
        (**self).noise_covariance()
    }
    fn frobenius_gram(&self) -> Option<NoiseMatrix> {
        (**self).frobenius_gram()
    }
}
