//! What the CTLS estimate must be: the classical TLS solution in the
//! unstructured case, better than LS and TLS on structured data, χ²
//! distributed at its minimum under the ML weighting, with a covariance
//! that matches its Monte Carlo spread; and a solver that never returns a
//! NaN from a poor start.

use crate::common::{self, *};
use ctls_core::faer::Mat;
use ctls_core::{CtlsSolver, LinearCtls, NoiseMatrix, SolverOptions, StructureMatrix, Termination};
use proptest::prelude::*;

fn solver() -> CtlsSolver {
    CtlsSolver::new(SolverOptions::default()).expect("valid options")
}

/// Every entry of `[H Z]` perturbed independently with equal variance:
/// `E = vec([ΔH ΔZ])`, `Fⱼ` picks column `j`.
fn unstructured(h: &Mat<f64>, z: &[f64], sigma: f64) -> LinearCtls {
    let (n, l) = (h.nrows(), h.ncols());
    let k = n * (l + 1);
    let f = (0..=l)
        .map(|j| {
            StructureMatrix::from_triplets(n, k, (0..n).map(|i| (i, j * n + i, -1.0)).collect())
                .expect("valid")
        })
        .collect();
    LinearCtls::new(
        h.clone(),
        z.to_vec(),
        f,
        NoiseMatrix::scaled_identity(k, sigma * sigma),
    )
    .expect("valid")
}

#[test]
fn unstructured_case_is_classical_tls() {
    let mut worst = 0.0f64;
    let mut iterations = Vec::new();
    for seed in 0..50u64 {
        let mut r = rng(seed);
        let (n, l) = (12 + (seed as usize % 8), 1 + seed as usize % 4);
        let sigma = 0.05;
        let x_true: Vec<f64> = (0..l).map(|_| normal(&mut r)).collect();
        let h0 = random_mat(&mut r, n, l);
        let z: Vec<f64> = (0..n)
            .map(|i| (0..l).map(|j| h0[(i, j)] * x_true[j]).sum::<f64>() + sigma * normal(&mut r))
            .collect();
        let h = Mat::from_fn(n, l, |i, j| h0[(i, j)] + sigma * normal(&mut r));
        let p = unstructured(&h, &z, sigma);
        let x0 = least_squares(&h, &z);
        let s = solver().solve(&p, &x0).expect("solvable");
        assert!(s.report.termination.converged(), "{:?}", s.report);
        iterations.push(s.report.iterations);
        let tls = svd_tls(&h, &z);
        let num: f64 =
            s.x.iter()
                .zip(&tls)
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>()
                .sqrt();
        let den: f64 = tls.iter().map(|a| a * a).sum::<f64>().sqrt();
        worst = worst.max(num / den);
    }
    let mean_it = iterations.iter().sum::<usize>() as f64 / iterations.len() as f64;
    eprintln!(
        "CTLS vs SVD-TLS: worst relative difference {worst:.2e}; Newton iterations from LS: mean {mean_it:.1}, max {}",
        iterations.iter().max().copied().unwrap_or(0)
    );
    assert!(worst <= 1e-8, "worst relative difference {worst:e}");
}

/// Two unit sinusoids at normalised frequencies 0.20 and 0.24 satisfy a
/// 4-term linear recurrence with these coefficients.
fn sinusoid_recurrence() -> ([f64; 4], Vec<f64>) {
    let (w1, w2) = (
        2.0 * std::f64::consts::PI * 0.20,
        2.0 * std::f64::consts::PI * 0.24,
    );
    let (b1, b2) = (-2.0 * w1.cos(), -2.0 * w2.cos());
    let a = [-(b1 + b2), -(2.0 + b1 * b2), -(b1 + b2), -1.0];
    let s: Vec<f64> = (0..30)
        .map(|n| (w1 * n as f64).cos() + (w2 * n as f64 + 1.0).cos())
        .collect();
    (a, s)
}

#[test]
fn recurrence_is_exact() {
    let (a, s) = sinusoid_recurrence();
    for n in 4..s.len() {
        let pred: f64 = (0..4).map(|j| a[j] * s[n - 1 - j]).sum();
        assert!((pred - s[n]).abs() < 1e-12);
    }
}

/// Linear prediction of noisy sinusoids (Abatzoglou's harmonic
/// superresolution setting): every sample's noise appears in up to five
/// entries of the Hankel `[H Z]`, so the structure matters and CTLS (here
/// ML) must beat both LS (biased by the noise in `H`) and unstructured TLS.
#[test]
fn structured_hankel_case_beats_ls_and_tls() {
    let (a, s) = sinusoid_recurrence();
    let runs = 300;
    let sigma = 0.1;
    let (mut mse_ls, mut mse_tls, mut mse_ctls) = (0.0, 0.0, 0.0);
    let mut wins = 0;
    let mut iterations = 0;
    for run in 0..runs {
        let mut r = rng(10_000 + run);
        let y: Vec<f64> = s.iter().map(|v| v + sigma * normal(&mut r)).collect();
        let p = linear_prediction(&y, 4, sigma);
        let h = p.h().to_owned();
        let ls = least_squares(&h, p.z());
        let tls = svd_tls(&h, p.z());
        let sol = solver().solve(&p, &ls).expect("solvable");
        assert!(sol.report.termination.converged(), "{:?}", sol.report);
        iterations += sol.report.iterations;
        let err = |x: &[f64]| x.iter().zip(&a).map(|(u, v)| (u - v) * (u - v)).sum::<f64>();
        let (el, et, ec) = (err(&ls), err(&tls), err(&sol.x));
        mse_ls += el / runs as f64;
        mse_tls += et / runs as f64;
        mse_ctls += ec / runs as f64;
        wins += usize::from(ec < el.min(et));
    }
    eprintln!(
        "linear prediction, σ = {sigma}, {runs} runs: coefficient MSE  LS {mse_ls:.3e}  TLS {mse_tls:.3e}  CTLS {mse_ctls:.3e}; \
         CTLS best in {wins} runs; mean Newton iterations {:.1}",
        iterations as f64 / runs as f64
    );
    // A strict ordering of Monte Carlo means: with 300 runs the standard
    // error of each MSE is a few per cent of it, far below the gaps.
    assert!(mse_ctls < mse_ls && mse_ctls < mse_tls);
}

/// With the ML weighting the minimum cost is approximately χ² with N − L
/// degrees of freedom and the reported covariance matches the spread of
/// the estimates. Small noise (σ = 0.02) keeps the first-order theory
/// accurate.
#[test]
fn ml_cost_is_chi_squared_and_covariance_matches() {
    let (a, s) = sinusoid_recurrence();
    let runs = 500usize;
    let sigma = 0.02;
    let l = 4;
    let dof = (s.len() - l - l) as f64;
    let mut costs = Vec::with_capacity(runs);
    let mut errors: Vec<[f64; 4]> = Vec::with_capacity(runs);
    let mut mean_cov = Mat::<f64>::zeros(l, l);
    let mut whitened = 0.0;
    for run in 0..runs {
        let mut r = rng(20_000 + run as u64);
        let y: Vec<f64> = s.iter().map(|v| v + sigma * normal(&mut r)).collect();
        let p = linear_prediction(&y, l, sigma);
        let ls = least_squares(&p.h().to_owned(), p.z());
        let sol = solver().solve(&p, &ls).expect("solvable");
        assert!(sol.report.termination.converged());
        costs.push(sol.cost);
        let e = [sol.x[0] - a[0], sol.x[1] - a[1], sol.x[2] - a[2], sol.x[3] - a[3]];
        let cov = sol.covariance.expect("identifiable").to_dense();
        // ΔXᵀ C⁻¹ ΔX by solving with C.
        let llt = cov.llt(ctls_core::faer::Side::Lower).expect("positive definite");
        let rhs = Mat::from_fn(l, 1, |i, _| e[i]);
        use ctls_core::faer::linalg::solvers::Solve;
        let w = llt.solve(&rhs);
        whitened += (0..l).map(|i| e[i] * w[(i, 0)]).sum::<f64>() / runs as f64;
        mean_cov += &cov * (1.0 / runs as f64);
        errors.push(e);
    }
    let mean_cost = costs.iter().sum::<f64>() / runs as f64;
    // The mean of 500 draws of χ²(22) has standard deviation
    // √(2·22/500) ≈ 0.30; 4 standard deviations (±1.2) also absorb the
    // small second-order bias of the linearisation.
    eprintln!(
        "mean minimum cost {mean_cost:.2} vs N − L = {dof}; mean whitened error {whitened:.2} vs L = {l}"
    );
    assert!((mean_cost - dof).abs() < 4.0 * (2.0 * dof / runs as f64).sqrt());
    // ΔXᵀC⁻¹ΔX is χ²(4): the mean of 500 has standard deviation
    // √(8/500) ≈ 0.13; allow 4 of them.
    assert!((whitened - l as f64).abs() < 4.0 * (2.0 * l as f64 / runs as f64).sqrt());
    for j in 0..l {
        let mc = errors.iter().map(|e| e[j] * e[j]).sum::<f64>() / runs as f64;
        let ratio = mc / mean_cov[(j, j)];
        eprintln!("coefficient {j}: Monte Carlo variance / predicted = {ratio:.3}");
        // A sample variance of 500 Gaussian errors has relative standard
        // deviation √(2/500) ≈ 0.063: ±0.2 is 3.2 of them.
        assert!((ratio - 1.0).abs() < 0.2, "variance ratio {ratio}");
    }
}

proptest! {
    #![proptest_config(common::proptest_config(200))]

    /// From a poor start Newton either converges or says it did not; it
    /// never returns a NaN, never panics, and never increases the cost.
    #[test]
    fn poor_starts_are_reported_not_hidden(seed in any::<u64>(), magnitude in -3.0f64..9.0, quad in any::<bool>()) {
        let mut r = rng(seed);
        let (n, l) = (7, 3);
        let x0: Vec<f64> = (0..l).map(|_| 10f64.powf(magnitude) * normal(&mut r)).collect();
        let result = if quad {
            solver().solve(&Quadratic::random(&mut r, n, l, n + 1), &x0)
        } else {
            solver().solve(&random_linear(&mut r, n, l, n + 2, true), &x0)
        };
        match result {
            Ok(s) => {
                prop_assert!(s.x.iter().all(|v| v.is_finite()));
                prop_assert!(s.cost.is_finite() && s.cost >= 0.0);
                prop_assert!(s.cost <= s.report.initial_cost);
                prop_assert!(s.perturbation.iter().all(|v| v.is_finite()));
                if let Ok(c) = &s.covariance {
                    prop_assert!((0..l).all(|i| c.variance(i).is_finite()));
                }
                if !s.report.termination.converged() {
                    prop_assert!(matches!(s.report.termination,
                        Termination::MaxIterations | Termination::Diverged | Termination::NumericalBreakdown(_)));
                }
            }
            Err(e) => prop_assert!(matches!(e, ctls_core::CtlsError::BadStart { .. }), "{e}"),
        }
    }
}

#[test]
fn newton_from_far_away_on_tls_reports_its_outcome() {
    let mut r = rng(99);
    let (n, l) = (15, 2);
    let h = random_mat(&mut r, n, l);
    let z: Vec<f64> = (0..n)
        .map(|i| h[(i, 0)] - 2.0 * h[(i, 1)] + 0.05 * normal(&mut r))
        .collect();
    let p = unstructured(&h, &z, 0.05);
    let (mut converged, mut diverged) = (0, 0);
    for start in [[1e3, -1e3], [1e6, 1e6], [0.0, 0.0], [-50.0, 3.0]] {
        let s = solver().solve(&p, &start).expect("evaluable start");
        assert!(s.x.iter().all(|v| v.is_finite()) && s.cost.is_finite());
        eprintln!(
            "start {start:?}: {:?} after {} iterations ({} accepted), cost {:.3}, x {:?}",
            s.report.termination, s.report.iterations, s.report.accepted_steps, s.cost, s.x
        );
        if s.report.termination.converged() {
            // The TLS cost has one minimum; its other stationary points are
            // saddles, and far out it flattens towards an asymptote.
            converged += 1;
            let tls = svd_tls(&h, &z);
            assert!((s.x[0] - tls[0]).abs() < 1e-6 && (s.x[1] - tls[1]).abs() < 1e-6);
        } else {
            diverged += usize::from(s.report.termination == Termination::Diverged);
        }
    }
    // From some starts the cost decreases towards its asymptote (which
    // start depends on the damping path): that must be reported as
    // divergence, never as convergence.
    assert_eq!(converged + diverged, 4);
    assert!(converged >= 2 && diverged >= 1);
}
