//! The analytic gradient and Hessian of the CTLS cost against central
//! finite differences, on random classical problems, on random problems
//! whose `H` and `B` depend on `X`, and on random separable problems (where
//! the separable and the dense derivations must also agree with each
//! other).

use crate::common::{self, *};
use ctls_core::{DenseView, Weighting, check_derivatives, check_separable_derivatives};
use proptest::prelude::*;

/// The checker's Richardson-extrapolated central differences at
/// `h = 1e-4·scale` have truncation error `O(h⁴)` and rounding error
/// `O(ε/h) ≈ 1e-12` relative to the derivative; on sharply curved random
/// problems (nearly singular `Σ`) we measured up to ~3e-9. A tolerance of
/// 1e-6 keeps two orders of margin, while a wrong or missing term shows up
/// at 1e-3 or more (see `checker_detects_a_wrong_lagrangian_hessian`).
const GRAD_TOL: f64 = 1e-6;
const HESS_TOL: f64 = 1e-6;
const STEP: f64 = 1e-4;

fn weightings() -> impl Strategy<Value = Weighting> {
    prop_oneof![Just(Weighting::MaximumLikelihood), Just(Weighting::Frobenius)]
}

/// The 2-norm condition number of `Σ(x) = B(x) Q B(x)ᵀ`.
fn sigma_condition(p: &Quadratic, x: &[f64]) -> f64 {
    use ctls_core::faer::{Mat, Side};
    use ctls_core::{CtlsProblem, NoiseMatrix};
    let d = p.dimensions();
    let mut b = Mat::<f64>::zeros(d.equations, d.noise);
    p.perturbation_map(x, b.as_mut());
    let q = match &p.q {
        NoiseMatrix::Dense(q) => q.clone(),
        NoiseMatrix::Diagonal(v) => Mat::from_fn(v.len(), v.len(), |i, j| if i == j { v[i] } else { 0.0 }),
    };
    let sigma = &b * &q * b.transpose();
    match sigma.self_adjoint_eigenvalues(Side::Lower) {
        Ok(ev) if ev[0] > 0.0 => ev[ev.len() - 1] / ev[0],
        _ => f64::INFINITY,
    }
}

proptest! {
    #![proptest_config(common::proptest_config(64))]

    #[test]
    fn classical_problems(seed in any::<u64>(), n in 3usize..9, l in 1usize..4, extra in 0usize..4,
                          dense_q in any::<bool>(), w in weightings()) {
        prop_assume!(n >= l);
        let mut r = rng(seed);
        let p = random_linear(&mut r, n, l, n + extra, dense_q);
        let x: Vec<f64> = (0..l).map(|_| normal(&mut r)).collect();
        match check_derivatives(&p, &x, w, STEP) {
            Ok(c) => {
                prop_assert!(c.gradient_error < GRAD_TOL, "gradient error {}", c.gradient_error);
                prop_assert!(c.hessian_error < HESS_TOL, "Hessian error {}", c.hessian_error);
            }
            // A sparse random F can leave a noise component out of every
            // equation, making G singular: a correctly typed refusal.
            Err(ctls_core::CtlsError::SingularWeighting { .. }) if w == Weighting::Frobenius => {}
            Err(e) => prop_assert!(false, "unexpected error {e}"),
        }
    }

    #[test]
    fn state_dependent_problems(seed in any::<u64>(), n in 2usize..7, l in 1usize..4, extra in 0usize..3) {
        prop_assume!(n >= l);
        let mut r = rng(seed);
        let p = Quadratic::random(&mut r, n, l, n + extra);
        let x: Vec<f64> = (0..l).map(|_| 0.5 * normal(&mut r)).collect();
        // A draw whose Σ(x) = B(x) Q B(x)ᵀ has a condition number above 1e8
        // (B(x) passes near rank deficiency) is one finite differences
        // cannot check to 1e-6: the cost changes by orders of magnitude
        // across the step (seed 12364168659628660178, condition 4.4e8:
        // cost 1.4e6, differences at eight steps from 1e-6 to 1e-2 agree
        // with the gradient only to 3e-6 at best, with no trend, while a
        // wrong term fails at every step).
        prop_assume!(sigma_condition(&p, &x) < 1e8);
        let c = check_derivatives(&p, &x, Weighting::MaximumLikelihood, STEP).expect("evaluable");
        prop_assert!(c.gradient_error < GRAD_TOL, "gradient error {}", c.gradient_error);
        prop_assert!(c.hessian_error < HESS_TOL, "Hessian error {}", c.hessian_error);
    }

    #[test]
    fn separable_problems(seed in any::<u64>(), blocks in 1usize..5, bs in 1usize..4, shared in 0usize..3,
                          w in weightings()) {
        let mut r = rng(seed);
        let p = RandomRows::random(&mut r, blocks, bs, shared, bs + shared + 2);
        let x: Vec<f64> = (0..p.layout.len()).map(|_| 0.5 * normal(&mut r)).collect();
        let sep = check_separable_derivatives(&p, &x, w, STEP).expect("evaluable");
        prop_assert!(sep.gradient_error < GRAD_TOL, "gradient error {}", sep.gradient_error);
        prop_assert!(sep.hessian_error < HESS_TOL, "Hessian error {}", sep.hessian_error);
        // The dense general formula and the separable row formula are two
        // derivations of the same Hessian: they agree to rounding.
        let dense = check_derivatives(&DenseView(&p), &x, w, STEP).expect("evaluable");
        prop_assert!((sep.cost - dense.cost).abs() <= 1e-12 * sep.cost.max(1.0));
        let scale = sep.hessian.norm_max().max(1.0);
        prop_assert!((&sep.hessian - &dense.hessian).norm_max() <= 1e-10 * scale);
        for (a, b) in sep.gradient.iter().zip(&dense.gradient) {
            prop_assert!((a - b).abs() <= 1e-10 * scale);
        }
    }
}

/// A fixed sweep that reports the worst disagreement seen (for the
/// record), with the same tolerances.
#[test]
fn worst_case_over_a_fixed_sweep() {
    let (mut wg, mut wh) = (0.0f64, 0.0f64);
    for seed in 0..100u64 {
        let mut r = rng(1000 + seed);
        let p = random_linear(&mut r, 8, 3, 10, seed % 2 == 0);
        let x: Vec<f64> = (0..3).map(|_| normal(&mut r)).collect();
        let c = check_derivatives(&p, &x, Weighting::MaximumLikelihood, STEP).expect("evaluable");
        wg = wg.max(c.gradient_error);
        wh = wh.max(c.hessian_error);
        let q = Quadratic::random(&mut r, 6, 3, 7);
        let c = check_derivatives(&q, &x, Weighting::MaximumLikelihood, STEP).expect("evaluable");
        wg = wg.max(c.gradient_error);
        wh = wh.max(c.hessian_error);
        let s = RandomRows::random(&mut r, 3, 3, 2, 6);
        let xs: Vec<f64> = (0..s.layout.len()).map(|_| 0.5 * normal(&mut r)).collect();
        let c = check_separable_derivatives(&s, &xs, Weighting::MaximumLikelihood, STEP).expect("evaluable");
        wg = wg.max(c.gradient_error);
        wh = wh.max(c.hessian_error);
    }
    eprintln!("worst relative gradient error {wg:.2e}, Hessian error {wh:.2e} over 300 problems");
    assert!(wg < GRAD_TOL && wh < HESS_TOL);
}

/// The checker itself must notice a wrong derivative.
#[test]
fn checker_detects_a_wrong_lagrangian_hessian() {
    struct Wrong(Quadratic);
    impl ctls_core::CtlsProblem for Wrong {
        fn dimensions(&self) -> ctls_core::Dimensions {
            self.0.dimensions()
        }
        fn residual(&self, x: &[f64], r: &mut [f64]) {
            self.0.residual(x, r)
        }
        fn jacobian(&self, x: &[f64], j: ctls_core::faer::MatMut<'_, f64>) {
            self.0.jacobian(x, j)
        }
        fn perturbation_map(&self, x: &[f64], b: ctls_core::faer::MatMut<'_, f64>) {
            self.0.perturbation_map(x, b)
        }
        fn perturbation_map_derivatives(
            &self,
            x: &[f64],
            e: &[f64],
            l: &[f64],
            a: ctls_core::faer::MatMut<'_, f64>,
            b: ctls_core::faer::MatMut<'_, f64>,
        ) {
            self.0.perturbation_map_derivatives(x, e, l, a, b)
        }
        fn lagrangian_hessian(&self, _: &[f64], _: &[f64], _: &[f64], _: ctls_core::faer::MatMut<'_, f64>) {
            // Forgets the curvature.
        }
        fn noise_covariance(&self) -> ctls_core::NoiseMatrix {
            self.0.noise_covariance()
        }
    }
    let mut r = rng(7);
    let p = Wrong(Quadratic::random(&mut r, 6, 3, 7));
    let c = check_derivatives(&p, &[0.3, -0.2, 0.5], Weighting::MaximumLikelihood, STEP).expect("evaluable");
    assert!(c.gradient_error < GRAD_TOL);
    assert!(
        c.hessian_error > 1e-3,
        "a missing term must show: {}",
        c.hessian_error
    );
}
