//! Constrained total least squares (CTLS) for pseudo-linear estimation
//! problems with errors in the data.
//!
//! A pseudo-linear problem has the residual `r(X) = H(X) X − Z`, where the
//! data in `H` and `Z` are measured with noise `E ~ N(0, Q)` that enters
//! through structure matrices `F₁ … F_{L+1}`: the noise-free data are
//! `H + [F₁E … F_LE]` and `Z + F_{L+1}E`. CTLS (Abatzoglou, Mendel &
//! Harada 1991) estimates `X` and the smallest perturbation `E` that makes
//! the equations hold exactly. Eliminating `E` leaves the cost
//!
//! ```text
//! f(X) = r(X)ᵀ (B(X) W B(X)ᵀ)⁻¹ r(X),        B(X) = Σⱼ xⱼ Fⱼ − F_{L+1},
//! ```
//!
//! which this crate minimises by Newton's method with the exact gradient
//! and Hessian, safeguarded by Levenberg–Marquardt damping on a scaled
//! system. The result carries the estimate, the optimal perturbation, a
//! typed [`Report`] and the first-order [`Covariance`].
//!
//! A problem is stated through [`CtlsProblem`] (general: `H` may depend on
//! `X`; `B` dense, or sparse through
//! [`perturbation_pattern`](CtlsProblem::perturbation_pattern), when `Σ =
//! B W Bᵀ` is assembled on its pattern and factored by sparse Cholesky, in
//! time linear in `N` for Toeplitz and Hankel data) or [`SeparableProblem`]
//! (each equation carries its own noise terms, one or a few
//! ([`RowWriter::push_terms`]): `O(N)` work), which states each equation
//! once as a fixed-size [`Row`] pushed into a [`RowWriter`]; a separable
//! problem whose equations group by local blocks also implements
//! [`BlockProblem`], and the solver then eliminates the blocks (a Schur
//! complement) in time linear in their number, reusing memory across
//! solves through a [`Workspace`]. Where the noise enters several
//! equations of one block but none of another's (`Σ` block diagonal), a
//! [`CoupledBlockProblem`] states each block as a small [`CtlsProblem`]
//! over its own and the shared unknowns, and the solver sums the blocks
//! into the same block-arrowhead system ([`CtlsSolver::solve_coupled`]).
//! [`LinearCtls`] is the classical case
//! with constant `H`, `Z` and explicit `Fⱼ`, built with the
//! [`StructureMatrix`] constructors (selection, shift, Toeplitz, Hankel).
//! The noise-free data are the measured data plus `Fⱼ E` (for data
//! measured as the truth plus noise, `Fⱼ` is minus a selection).
//! [`CtlsSolver::cramer_rao_bound`] evaluates the bound at the truth.
//!
//! The derivation is in `docs/ctls-derivation.md` of the repository, a
//! guide to choosing the statement in `docs/structured.md`; the examples
//! (`arx`, `linear_prediction`, `bearing_only`, `circle`, `tdoa`,
//! `experiments`) state a problem of each class.
//!
//! # Example: a straight line through points noisy in both coordinates
//!
//! ```
//! use ctls_core::{CtlsSolver, LinearCtls, NoiseMatrix, SolverOptions, StructureMatrix};
//! use faer::Mat;
//!
//! // yᵢ = a·xᵢ + c with noise on xᵢ (σ = 0.1) and yᵢ (σ = 0.2).
//! let xs = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0];
//! let ys = [1.05, 2.9, 5.1, 6.95, 9.1, 10.9];
//! let n = xs.len();
//! // Unknowns X = [a, c]; H = [x 1], Z = y; E = [e_x (n), e_y (n)].
//! let h = Mat::from_fn(n, 2, |i, j| if j == 0 { xs[i] } else { 1.0 });
//! // The true x is the measured x minus its noise: F₁ = −[I 0]; F₂ = 0
//! // (the column of ones is exact); F₃ = −[0 I] for y.
//! let f1 = StructureMatrix::from_triplets(n, 2 * n, (0..n).map(|i| (i, i, -1.0)).collect())?;
//! let f2 = StructureMatrix::zeros(n, 2 * n);
//! let f3 = StructureMatrix::from_triplets(n, 2 * n, (0..n).map(|i| (i, n + i, -1.0)).collect())?;
//! let q = NoiseMatrix::Diagonal([vec![0.01; n], vec![0.04; n]].concat());
//! let problem = LinearCtls::new(h, ys.to_vec(), vec![f1, f2, f3], q)?;
//!
//! let solver = CtlsSolver::new(SolverOptions::default())?;
//! let solution = solver.solve(&problem, &[1.0, 0.0])?;
//! assert!(solution.report.termination.converged());
//! let (a, c) = (solution.x[0], solution.x[1]);
//! assert!((a - 2.0).abs() < 0.1 && (c - 1.0).abs() < 0.3);
//! // The first-order covariance of [a, c] and how well-posed it is.
//! let cov = solution.covariance.as_ref().expect("identifiable");
//! assert!(cov.std_dev(0) < 0.1 && cov.reciprocal_condition() > 1e-3);
//! // With this weighting the minimum cost is about χ² with N − L = 4
//! // degrees of freedom.
//! assert!(solution.cost < 20.0);
//! # Ok::<(), ctls_core::CtlsError>(())
//! ```

mod check;
mod coupled;
mod covariance;
mod dense_view;
mod error;
mod layout;
mod linear;
mod linear_blocks;
mod linear_problem;
mod linearized;
mod noise;
mod problem;
mod row;
mod rows;
mod separable;
mod solver;
mod writer;

pub use check::{
    BlockRowCheck, DerivativeCheck, check_block_rows, check_derivatives, check_separable_derivatives,
};
pub use coupled::CoupledBlockProblem;
pub use covariance::{Covariance, CovarianceError};
pub use dense_view::DenseView;
pub use error::{Breakdown, CtlsError, Result};
pub use layout::ParameterLayout;
pub use linear::{LinearBlocks, LinearCtls, StructureMatrix};
pub use linearized::{LinearWeights, Linearized};
pub use noise::{NoiseMatrix, Weighting};
pub use problem::{CtlsProblem, Dimensions};
pub use row::{HessianEntry, NoiseTerm, Order, Row};
pub use rows::SeparableRows;
pub use separable::{BlockProblem, SeparableProblem, for_each_row};
pub use solver::{
    CtlsSolver, Curvature, ESCAPE_STEPS, LinearSolver, Report, Solution, SolverOptions, Storage, Termination,
    Workspace,
};
pub use writer::{RecordedRow, RowRecords, RowWriter};

/// The `faer` version this crate's public API uses.
pub use faer;
