//! Errors-in-variables ARX identification: input and output both measured
//! with noise, the regressor Toeplitz in the two signals. LS is biased
//! (it ignores the noise in the regressor); CTLS reaches the Cramér–Rao
//! bound, on the sparse path in time linear in the number of samples.
//!
//! `cargo run --release -p ctls-core --example arx`

mod problems;

use std::time::Instant;

use ctls_core::{CtlsSolver, SolverOptions, Storage};

fn main() -> Result<(), ctls_core::CtlsError> {
    let solver = CtlsSolver::new(SolverOptions::default())?;
    let (sigma_y, sigma_u) = (0.5, 0.3);
    println!("errors-in-variables ARX, y(t) = 1.5 y(t−1) − 0.7 y(t−2) + u(t−1) + 0.5 u(t−2)");
    println!("σ_y = {sigma_y}, σ_u = {sigma_u}; RMSE over √CRLB (trace), seeded Monte Carlo\n");
    println!("|     T | runs | LS / √CRLB | CTLS / √CRLB | CTLS ms (median) | iterations (median) |");
    println!("|------:|-----:|-----------:|-------------:|-----------------:|--------------------:|");
    for (t, runs) in [(200, 200), (1000, 200), (10_000, 50)] {
        let bound = {
            let first = problems::arx(t, sigma_y, sigma_u, 0);
            let crb = solver.cramer_rao_bound(&first.exact, &first.truth)?;
            (0..4).map(|j| crb.get(j, j)).sum::<f64>()
        };
        let (mut ls, mut ctls, mut ms, mut its) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for seed in 0..runs {
            let instance = problems::arx(t, sigma_y, sigma_u, seed);
            let start = instance.noisy.least_squares()?;
            let clock = Instant::now();
            let solution = solver.solve(&instance.noisy, &start)?;
            ms.push(clock.elapsed().as_secs_f64() * 1e3);
            its.push(solution.report.iterations as f64);
            ls.push(start);
            ctls.push(solution.x);
        }
        let truth = problems::ARX_TRUTH;
        println!(
            "| {t:>5} | {runs:>4} | {:>10.2} | {:>12.3} | {:>16.2} | {:>19} |",
            problems::rmse_over_bound(&ls, &truth, bound),
            problems::rmse_over_bound(&ctls, &truth, bound),
            median(&mut ms),
            median(&mut its),
        );
    }
    // The same solve on the dense path, at T = 1000.
    let instance = problems::arx(1000, sigma_y, sigma_u, 0);
    let start = instance.noisy.least_squares()?;
    let mut options = SolverOptions::default();
    options.storage = Storage::Dense;
    let clock = Instant::now();
    let dense = CtlsSolver::new(options)?.solve(&instance.noisy, &start)?;
    let dense_ms = clock.elapsed().as_secs_f64() * 1e3;
    let clock = Instant::now();
    let sparse = solver.solve(&instance.noisy, &start)?;
    let sparse_ms = clock.elapsed().as_secs_f64() * 1e3;
    let gap = dense
        .x
        .iter()
        .zip(&sparse.x)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    println!(
        "\nT = 1000, one solve: dense {dense_ms:.1} ms, sparse {sparse_ms:.2} ms ({:.0}×); estimates differ by {gap:.1e}",
        dense_ms / sparse_ms
    );
    Ok(())
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}
