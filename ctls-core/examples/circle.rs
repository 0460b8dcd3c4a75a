//! A circle through points noisy in both coordinates: two noise terms per
//! equation on the separable path ([`RowWriter::push_terms`]), against the
//! algebraic least-squares fit and the Cramér–Rao bound, with and without
//! the second-order bias correction.
//!
//! First-order CTLS is the gradient-weighted algebraic fit: its residual
//! is quadratic in the noise (`x̃² = x² + 2xe + e²`), so at the truth it
//! has the mean `2σ²`, which the estimate of `c = R² − a² − b²` absorbs as
//! a bias of order σ² that does not shrink with more points, while the
//! standard deviation does (as `σ/√n`). Subtracting that mean from the
//! data (`κ = 2σ²`) is not the cure: the weights `1/βᵢ²` depend on the
//! noisy points too, with a bias of the opposite sign, and the table shows
//! the correction overshooting. A parametric bootstrap (refit data
//! simulated around the fitted circle, subtract the mean shift) removes
//! the bias whatever its source, at the price of the resampled solves.
//!
//! `cargo run --release -p ctls-core --example circle`

mod problems;

use ctls_core::{CtlsSolver, SolverOptions};

fn main() -> Result<(), ctls_core::CtlsError> {
    let solver = CtlsSolver::new(SolverOptions::default())?;
    let (n, sigma, runs) = (200, 0.3, 400);
    let (_, exact, truth) = problems::circle(n, sigma, false, false, 0);
    let crb = solver.cramer_rao_bound_separable(&exact, &truth)?;
    println!("circle through {n} points of an arc (1.5π), σ = {sigma} in x and y, {runs} seeded runs");
    println!("RMSE / √CRLB for the centre (a, b) and c = R² − a² − b²; the bias of c in units of √CRLB\n");
    println!("| estimator | a | b | c | bias of c |");
    println!("|---|---:|---:|---:|---:|");
    let mut rows: Vec<(&str, Vec<Vec<f64>>)> = vec![
        ("LS (algebraic)", vec![]),
        ("CTLS", vec![]),
        ("CTLS, κ = 2σ²", vec![]),
        ("CTLS, bootstrap-corrected (16)", vec![]),
    ];
    for seed in 0..runs {
        for (k, corrected) in [(1, false), (2, true)] {
            let (noisy, _, _) = problems::circle(n, sigma, corrected, false, seed);
            let start = problems::circle_least_squares(&noisy);
            if k == 1 {
                rows[0].1.push(start.clone());
            }
            let s = solver.solve_separable(&noisy, &start)?;
            if k == 1 {
                rows[3]
                    .1
                    .push(problems::circle_bootstrap(&noisy, &s.x, &solver, 16, seed)?);
            }
            rows[k].1.push(s.x);
        }
    }
    for (name, estimates) in &rows {
        let ratio = |j: usize| {
            let mse =
                estimates.iter().map(|x| (x[j] - truth[j]).powi(2)).sum::<f64>() / estimates.len() as f64;
            (mse / crb.get(j, j)).sqrt()
        };
        let bias = estimates.iter().map(|x| x[2] - truth[2]).sum::<f64>() / estimates.len() as f64;
        println!(
            "| {name} | {:.3} | {:.3} | {:.3} | {:+.3} |",
            ratio(0),
            ratio(1),
            ratio(2),
            bias / crb.get(2, 2).sqrt()
        );
    }
    Ok(())
}
