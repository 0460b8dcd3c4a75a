//! The problem classes of `examples/`, checked: seeded Monte Carlo runs of
//! CTLS against least squares and the Cramér–Rao bound, and the exact
//! derivatives of the statements (two noise terms per row folded on the
//! separable path, a dense nonlinear TDOA problem).
//!
//! Tolerances: an RMSE over `R` runs of `L` unknowns estimates √CRLB with
//! a relative standard deviation of about `1/√(2RL)` when the estimator
//! is efficient (its squared error a χ² with `RL` degrees of freedom);
//! each test says its `R L` and allows 3.5 of those standard deviations
//! plus the first-order theory's own error at that size (what the
//! examples measure at larger `R`).

use crate::problems;

use ctls_core::{CtlsSolver, SolverOptions, Weighting, check_derivatives, check_separable_derivatives};

fn solver() -> CtlsSolver {
    CtlsSolver::new(SolverOptions::default()).expect("valid options")
}

fn trace(c: &ctls_core::Covariance) -> f64 {
    (0..c.dim()).map(|j| c.get(j, j)).sum()
}

/// EIV ARX, T = 1000, 100 runs × 4 unknowns: sd of the ratio ≈ 0.035;
/// the example measures 1.055 over 200 runs (a finite-sample excess), so
/// the band is 1 ± 0.15. LS is biased: 5.9 in the example.
#[test]
fn arx_reaches_the_bound_where_least_squares_does_not() {
    let s = solver();
    let first = problems::arx(1000, 0.5, 0.3, 0);
    let bound = trace(&s.cramer_rao_bound(&first.exact, &first.truth).expect("bound"));
    let (mut ls, mut ctls) = (Vec::new(), Vec::new());
    for seed in 0..100 {
        let inst = problems::arx(1000, 0.5, 0.3, seed);
        let start = inst.noisy.least_squares().expect("LS");
        let sol = s.solve(&inst.noisy, &start).expect("solves");
        assert!(
            sol.report.termination.converged(),
            "seed {seed}: {:?}",
            sol.report
        );
        ls.push(start);
        ctls.push(sol.x);
    }
    let (r_ctls, r_ls) = (
        problems::rmse_over_bound(&ctls, &first.truth, bound),
        problems::rmse_over_bound(&ls, &first.truth, bound),
    );
    assert!((r_ctls - 1.0).abs() < 0.15, "CTLS {r_ctls}");
    assert!(r_ls > 3.0, "LS {r_ls}");
}

/// 100 experiments of 20 samples sharing the ARX coefficients, each with
/// an offset of its own (noise coupled within an experiment, the
/// coupled-block path), 100 runs: θ's 4 unknowns give RL = 400, sd ≈
/// 0.035 and a band of 1 ± 0.15 (the example, same seeds: 0.939); the
/// 100 offsets give RL = 10⁴, sd ≈ 0.007, band 1 ± 0.05 (the example:
/// 0.998). LS is biased on θ (5.07) and 18 % above the bound on the
/// offsets.
#[test]
fn experiments_reach_the_bound_where_least_squares_does_not() {
    let s = solver();
    let count = 100;
    let (mut bound, mut sq_ctls, mut sq_ls) = ([0.0; 2], [0.0; 2], [0.0; 2]);
    for seed in 0..100 {
        let (noisy, exact, truth) = problems::experiments(count, 0.3, 0.2, seed);
        let crb = s.cramer_rao_bound_coupled(&exact, &truth).expect("bound");
        let start = noisy.least_squares();
        let sol = s.solve_coupled(&noisy, &start).expect("solves");
        assert!(
            sol.report.termination.converged(),
            "seed {seed}: {:?}",
            sol.report
        );
        for (k, range) in [(0, count..count + 4), (1, 0..count)] {
            for j in range {
                bound[k] += crb.get(j, j);
                sq_ctls[k] += (sol.x[j] - truth[j]).powi(2);
                sq_ls[k] += (start[j] - truth[j]).powi(2);
            }
        }
    }
    let ratio = |sq: [f64; 2], k: usize| (sq[k] / bound[k]).sqrt();
    assert!(
        (ratio(sq_ctls, 0) - 1.0).abs() < 0.15,
        "CTLS θ {}",
        ratio(sq_ctls, 0)
    );
    assert!(
        (ratio(sq_ctls, 1) - 1.0).abs() < 0.05,
        "CTLS offsets {}",
        ratio(sq_ctls, 1)
    );
    assert!(ratio(sq_ls, 0) > 3.0, "LS θ {}", ratio(sq_ls, 0));
    assert!(ratio(sq_ls, 1) > 1.1, "LS offsets {}", ratio(sq_ls, 1));
}

/// Linear prediction (Hankel), 200 samples, 200 runs × 4 unknowns: sd ≈
/// 0.025, band 1 ± 0.12 (the example: 0.957). TLS and LS are far off.
#[test]
fn linear_prediction_reaches_the_bound() {
    let s = solver();
    let first = problems::harmonic(200, 0.1, 0);
    let bound = trace(&s.cramer_rao_bound(&first.exact, &first.truth).expect("bound"));
    let (mut tls, mut ctls) = (Vec::new(), Vec::new());
    for seed in 0..200 {
        let inst = problems::harmonic(200, 0.1, seed);
        let start = inst.noisy.total_least_squares().expect("TLS");
        let sol = s.solve(&inst.noisy, &start).expect("solves");
        assert!(
            sol.report.termination.converged(),
            "seed {seed}: {:?}",
            sol.report
        );
        tls.push(start);
        ctls.push(sol.x);
    }
    let r_ctls = problems::rmse_over_bound(&ctls, &first.truth, bound);
    let r_tls = problems::rmse_over_bound(&tls, &first.truth, bound);
    assert!((r_ctls - 1.0).abs() < 0.12, "CTLS {r_ctls}");
    assert!(r_tls > 2.0, "TLS {r_tls}");
}

/// The circle's rows fold two noise terms: their gradient and Hessian
/// against finite differences, then 200 runs × 2 centre coordinates (sd
/// ≈ 0.035, band ± 0.13) and the bias of `c`, which the bootstrap
/// removes (plain: −0.77 √CRLB in the example; corrected: +0.02; the
/// mean over 200 runs has sd ≈ 1.3/√200 ≈ 0.09 √CRLB).
#[test]
fn circle_with_two_noise_terms_per_row() {
    let s = solver();
    let (noisy, exact, truth) = problems::circle(200, 0.3, false, false, 1);
    let check = check_separable_derivatives(&noisy, &[1.3, -1.7, 19.0], Weighting::MaximumLikelihood, 1e-4)
        .expect("evaluable");
    assert!(
        check.gradient_error < 1e-6 && check.hessian_error < 1e-6,
        "{check:?}"
    );
    let crb = s.cramer_rao_bound_separable(&exact, &truth).expect("bound");
    let (mut centre_sq, mut bias_plain, mut bias_boot) = (0.0, 0.0, 0.0);
    let runs = 200;
    for seed in 0..runs {
        let (noisy, _, _) = problems::circle(200, 0.3, false, false, seed);
        let start = problems::circle_least_squares(&noisy);
        let sol = s.solve_separable(&noisy, &start).expect("solves");
        assert!(sol.report.termination.converged());
        centre_sq +=
            (sol.x[0] - truth[0]).powi(2) / crb.get(0, 0) + (sol.x[1] - truth[1]).powi(2) / crb.get(1, 1);
        bias_plain += (sol.x[2] - truth[2]) / crb.get(2, 2).sqrt();
        let boot = problems::circle_bootstrap(&noisy, &sol.x, &s, 16, seed).expect("resamples solve");
        bias_boot += (boot[2] - truth[2]) / crb.get(2, 2).sqrt();
    }
    let centre = (centre_sq / (2.0 * runs as f64)).sqrt();
    let (bias_plain, bias_boot) = (bias_plain / runs as f64, bias_boot / runs as f64);
    assert!((centre - 1.0).abs() < 0.13, "centre {centre}");
    assert!(bias_plain < -0.4, "plain bias {bias_plain}");
    assert!(bias_boot.abs() < 0.3, "bootstrap bias {bias_boot}");
}

/// TDOA with sensor errors σ_s = 10 m: derivatives against finite
/// differences; 300 runs × 2 coordinates (sd ≈ 0.03, band ± 0.1) for
/// CTLS, while trusting the survey is 1.15× the bound in the example.
#[test]
fn tdoa_with_noisy_sensors_reaches_the_bound() {
    let s = solver();
    let (noisy, exact, truth) = problems::tdoa(3.0, 10.0, 0);
    let check = check_derivatives(
        &noisy,
        &[truth[0] + 40.0, truth[1] - 25.0],
        Weighting::MaximumLikelihood,
        1e-4,
    )
    .expect("evaluable");
    assert!(
        check.gradient_error < 1e-6 && check.hessian_error < 1e-6,
        "{check:?}"
    );
    let crb = s.cramer_rao_bound(&exact, &truth).expect("bound");
    let bound = crb.get(0, 0) + crb.get(1, 1);
    let (mut naive, mut ctls) = (Vec::new(), Vec::new());
    for seed in 0..300 {
        let (noisy, _, _) = problems::tdoa(3.0, 10.0, seed);
        let trusting = problems::Tdoa {
            sigma_s: 1e-6,
            ..noisy.clone()
        };
        let start = [truth[0] + 200.0, truth[1] - 150.0];
        let a = s.solve(&trusting, &start).expect("solves");
        let b = s.solve(&noisy, &a.x).expect("solves");
        assert!(b.report.termination.converged());
        naive.push(a.x);
        ctls.push(b.x);
    }
    let r_ctls = problems::rmse_over_bound(&ctls, &truth, bound);
    let r_naive = problems::rmse_over_bound(&naive, &truth, bound);
    assert!((r_ctls - 1.0).abs() < 0.1, "CTLS {r_ctls}");
    assert!(
        r_naive > r_ctls + 0.05,
        "trusting the survey {r_naive} against CTLS {r_ctls}"
    );
}
