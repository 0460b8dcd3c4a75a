//! Problems whose noise couples the equations of one local block only.
//!
//! A separable problem ([`SeparableProblem`](crate::SeparableProblem))
//! gives every noise term to one equation, so `Σ = B W Bᵀ` is diagonal. Many
//! problems with many local blocks have noise that enters several
//! equations, but only equations of the same block: the samples of one
//! experiment in a multi-experiment system identification (each sample in
//! a few of that experiment's regressions), the arrival time at the
//! reference sensor in every time difference of one emitter, a scan's
//! platform position in every range of that scan. `Σ` is then block
//! diagonal, `Σ_b = B_b W_b B_bᵀ` over block `b`'s equations, and the cost
//! is a sum over blocks,
//!
//! ```text
//! f(X) = Σ_b r_b(x_b)ᵀ Σ_b(x_b)⁻¹ r_b(x_b),     x_b = [block b's unknowns, shared unknowns].
//! ```
//!
//! A [`CoupledBlockProblem`] states each block as a small general
//! [`CtlsProblem`] over `x_b` (dense in its own equations and noise
//! components). The solver evaluates each block's cost, gradient, exact
//! Hessian and information with the general formulas
//! (docs/ctls-derivation.md) and sums them into the block-arrowhead normal
//! equations, so a solve is linear in the number of blocks, as on the
//! separable path.

use crate::layout::ParameterLayout;
use crate::linear::{LinearBlocks, LinearCtls};
use crate::problem::CtlsProblem;

/// A CTLS problem whose equations and noise components group by local
/// block: block `b`'s equations touch its own unknowns and the shared ones
/// only, and each noise component enters equations of one block only
/// (`Σ` block diagonal).
///
/// Block `b` is stated as a [`CtlsProblem`] whose unknowns are block `b`'s
/// unknowns (in layout order) followed by every shared unknown, so its
/// dimensions have `layout.block(b).len() + layout.shared()` parameters;
/// its equations and noise components are its own. The problem's equations
/// and noise components are the blocks', in block order:
/// [`Solution::perturbation`](crate::Solution::perturbation) concatenates
/// the blocks' optimal perturbations.
///
/// # Example
///
/// Two experiments on one system `y = a x + c_b` (a line with an offset of
/// its own per experiment, `x` and `y` both noisy), as two [`LinearCtls`]
/// in `[c_b, a]`:
///
/// ```
/// use ctls_core::{CoupledBlockProblem, CtlsSolver, LinearCtls, NoiseMatrix, ParameterLayout, SolverOptions, StructureMatrix};
/// use ctls_core::faer::Mat;
///
/// fn experiment(xs: &[f64], ys: &[f64]) -> LinearCtls {
///     let n = xs.len();
///     let h = Mat::from_fn(n, 2, |i, j| if j == 0 { 1.0 } else { xs[i] });
///     // Noise-free x = measured x − e_x; the offset's column is exact.
///     let f_c = StructureMatrix::zeros(n, 2 * n);
///     let f_a = StructureMatrix::from_triplets(n, 2 * n, (0..n).map(|i| (i, i, -1.0)).collect()).unwrap();
///     let f_z = StructureMatrix::from_triplets(n, 2 * n, (0..n).map(|i| (i, n + i, -1.0)).collect()).unwrap();
///     LinearCtls::new(h, ys.to_vec(), vec![f_c, f_a, f_z], NoiseMatrix::scaled_identity(2 * n, 0.01)).unwrap()
/// }
///
/// struct Experiments { layout: ParameterLayout, blocks: Vec<LinearCtls> }
///
/// impl CoupledBlockProblem for Experiments {
///     type Block<'a> = &'a LinearCtls;
///     fn layout(&self) -> &ParameterLayout { &self.layout }
///     fn block(&self, b: usize) -> &LinearCtls { &self.blocks[b] }
/// }
///
/// let problem = Experiments {
///     // One offset per experiment, the slope shared.
///     layout: ParameterLayout::uniform(2, 1, 1),
///     blocks: vec![
///         experiment(&[0.0, 1.0, 2.0, 3.0], &[1.02, 2.97, 5.05, 6.96]),
///         experiment(&[0.0, 1.5, 3.0, 4.5], &[-0.98, 2.01, 5.03, 7.98]),
///     ],
/// };
/// let solver = CtlsSolver::new(SolverOptions::default())?;
/// let solution = solver.solve_coupled(&problem, &[0.0, 0.0, 1.0])?;
/// assert!(solution.report.termination.converged());
/// let (c1, c2, a) = (solution.x[0], solution.x[1], solution.x[2]);
/// assert!((a - 2.0).abs() < 0.1 && (c1 - 1.0).abs() < 0.2 && (c2 + 1.0).abs() < 0.2);
/// # Ok::<(), ctls_core::CtlsError>(())
/// ```
///
/// [`LinearCtls`]: crate::LinearCtls
pub trait CoupledBlockProblem {
    /// A block's statement: a view into the problem, or a reference to a
    /// stored problem.
    type Block<'a>: CtlsProblem
    where
        Self: 'a;

    /// The split of the unknowns into local blocks and shared parameters.
    fn layout(&self) -> &ParameterLayout;

    /// Block `b`'s equations as a CTLS problem over its unknowns followed
    /// by the shared ones.
    fn block(&self, b: usize) -> Self::Block<'_>;
}

/// A [`LinearCtls`] stated by its groups
/// ([`CtlsProblem::coupled_blocks`]) is one.
impl CoupledBlockProblem for LinearBlocks {
    type Block<'a> = &'a LinearCtls;

    fn layout(&self) -> &ParameterLayout {
        LinearBlocks::layout(self)
    }

    fn block(&self, b: usize) -> &LinearCtls {
        LinearBlocks::block(self, b)
    }
}
