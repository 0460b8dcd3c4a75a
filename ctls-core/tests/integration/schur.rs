//! The block (Schur complement) path against the dense path on random
//! separable problems with local blocks and shared unknowns.

use crate::common::{self, *};
use ctls_core::{CtlsSolver, LinearSolver, SolverOptions, Weighting};
use proptest::prelude::*;

fn tight(linear_solver: LinearSolver, weighting: Weighting, max_iterations: usize) -> CtlsSolver {
    let mut options = SolverOptions::default();
    options.linear_solver = linear_solver;
    options.weighting = weighting;
    options.max_iterations = max_iterations;
    // The cost rule fires once the decrease (≈ g²) is negligible, which
    // leaves x accurate to only ~√ε; to compare minima to 1e-9 the
    // gradient rule must decide.
    options.gradient_tolerance = 1e-14;
    options.step_tolerance = 1e-15;
    options.cost_tolerance = 1e-30;
    CtlsSolver::new(options).expect("valid options")
}

/// The two paths solve the same Newton systems: the same iterates to
/// rounding, the same minimum and the same covariance, to 1e-9 relative.
///
/// A case where both paths fail alike (an error, no convergence, no
/// covariance) compares nothing, so those are counted: the random problems
/// are built solvable (perturbation coefficients near 3, starts within a
/// fraction of a unit), and more than 5 % of such comparisons fails the
/// test.
#[test]
fn schur_agrees_with_dense() {
    const CASES: u32 = 64;
    let skipped = std::cell::Cell::new(0usize);
    let mut runner = proptest::test_runner::TestRunner::new(common::proptest_config(CASES));
    let strategy = (any::<u64>(), 2usize..7, 1usize..4, 0usize..4, any::<bool>());
    let outcome = runner.run(&strategy, |(seed, blocks, bs, shared, frobenius)| {
        let mut r = rng(seed);
        let p = RandomRows::random(&mut r, blocks, bs, shared, bs + shared + 3);
        let x0: Vec<f64> = (0..p.layout.len()).map(|_| 0.3 * normal(&mut r)).collect();
        let w = if frobenius {
            Weighting::Frobenius
        } else {
            Weighting::MaximumLikelihood
        };
        let rel = |a: &[f64], b: &[f64]| {
            let scale = a.iter().fold(1.0f64, |m, v| m.max(v.abs()));
            a.iter().zip(b).map(|(u, v)| (u - v).abs()).fold(0.0, f64::max) / scale
        };
        // A few iterations: identical paths up to rounding.
        let (d3, s3) = (
            tight(LinearSolver::Dense, w, 3).solve_separable(&p, &x0),
            tight(LinearSolver::Schur, w, 3).solve_separable(&p, &x0),
        );
        prop_assert_eq!(d3.is_ok(), s3.is_ok());
        let (Ok(d3), Ok(s3)) = (d3, s3) else {
            skipped.set(skipped.get() + 1);
            return Ok(());
        };
        prop_assert!(
            rel(&d3.x, &s3.x) <= 1e-9,
            "after 3 iterations: {:e}",
            rel(&d3.x, &s3.x)
        );
        // Converged with tight tolerances: the same minimum.
        let dense = tight(LinearSolver::Dense, w, 200)
            .solve_separable(&p, &x0)
            .expect("evaluable");
        let schur = tight(LinearSolver::Schur, w, 200)
            .solve_separable(&p, &x0)
            .expect("evaluable");
        prop_assert_eq!(
            dense.report.termination.converged(),
            schur.report.termination.converged()
        );
        if dense.report.termination.converged() {
            prop_assert!(
                rel(&dense.x, &schur.x) <= 1e-9,
                "minimum: {:e}",
                rel(&dense.x, &schur.x)
            );
            prop_assert!((dense.cost - schur.cost).abs() <= 1e-9 * dense.cost.max(1.0));
        } else {
            skipped.set(skipped.get() + 1);
        }
        // The covariance at one point, from either factorisation.
        let cd = tight(LinearSolver::Dense, w, 1).covariance_separable(&p, &dense.x);
        let cs = tight(LinearSolver::Schur, w, 1).covariance_separable(&p, &dense.x);
        prop_assert_eq!(cd.is_ok(), cs.is_ok());
        if cd.is_err() {
            skipped.set(skipped.get() + 1);
        }
        if let (Ok(cd), Ok(cs)) = (cd, cs) {
            let (md, ms) = (cd.to_dense(), cs.to_dense());
            prop_assert!(
                (&md - &ms).norm_max() <= 1e-9 * md.norm_max(),
                "covariance differs"
            );
            // Exact 1-norm condition against its estimate: an estimate of
            // ‖A⁻¹‖₁ never exceeds it, and is rarely far below.
            let (rd, rs) = (cd.reciprocal_condition(), cs.reciprocal_condition());
            prop_assert!(
                rs >= rd * (1.0 - 1e-9) && rs <= 10.0 * rd,
                "rcond {rd} vs estimate {rs}"
            );
        }
        Ok(())
    });
    outcome.unwrap_or_else(|e| panic!("{e}"));
    let skipped = skipped.get();
    eprintln!("schur_agrees_with_dense: {skipped} comparisons skipped over {CASES} cases");
    assert!(
        skipped * 20 <= CASES as usize,
        "{skipped} of {CASES} cases compared nothing"
    );
}

#[test]
fn schur_handles_a_layout_without_shared_unknowns_and_one_without_blocks() {
    let mut r = rng(3);
    for (blocks, shared) in [(5, 0), (1, 3)] {
        let p = RandomRows::random(&mut r, blocks, 2, shared, 6);
        let x0 = vec![0.1; p.layout.len()];
        let d = solver(LinearSolver::Dense, Weighting::MaximumLikelihood)
            .solve_separable(&p, &x0)
            .expect("ok");
        let s = solver(LinearSolver::Schur, Weighting::MaximumLikelihood)
            .solve_separable(&p, &x0)
            .expect("ok");
        for (a, b) in d.x.iter().zip(&s.x) {
            assert!((a - b).abs() < 1e-9 * a.abs().max(1.0));
        }
    }
}

/// Systems reuse the storage that earlier solves given the same workspace
/// left behind, uncleared: a solve must not depend on what was there
/// before.
#[test]
fn reused_system_storage_does_not_change_a_solve() {
    let mut r = rng(21);
    let a = RandomRows::random(&mut r, 6, 2, 3, 7);
    let b = RandomRows::random(&mut r, 6, 2, 3, 7);
    assert_eq!(a.layout, b.layout);
    let x0 = vec![0.1; a.layout.len()];
    let solve = |p: &RandomRows, ws: &mut ctls_core::Workspace| {
        let s = solver(LinearSolver::Schur, Weighting::MaximumLikelihood)
            .solve_separable_in(p, &x0, ws)
            .expect("ok");
        let cov = s.covariance.as_ref().expect("covariance").to_dense();
        (s.x, s.cost, cov)
    };
    // A fresh workspace has nothing to reuse; a shared one hands each solve
    // what the last one left.
    let fresh_b = solve(&b, &mut ctls_core::Workspace::new());
    let ws = &mut ctls_core::Workspace::new();
    let first_a = solve(&a, ws);
    let then_b = solve(&b, ws);
    let again_a = solve(&a, ws);
    assert_eq!(first_a.0, again_a.0);
    assert_eq!(first_a.1.to_bits(), again_a.1.to_bits());
    assert_eq!(then_b.0, fresh_b.0);
    assert_eq!(then_b.1.to_bits(), fresh_b.1.to_bits());
    assert!((&then_b.2 - &fresh_b.2).norm_max() == 0.0);
}
