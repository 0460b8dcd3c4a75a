//! Many short experiments on one errors-in-variables ARX system, each with
//! an output offset of its own: the samples' noise enters several
//! equations of its experiment and none of another's, so `Σ` is block
//! diagonal while the system's coefficients are shared. Stated as a
//! `CoupledBlockProblem` (one `LinearCtls` per experiment), CTLS runs on
//! the block-arrowhead path in time linear in the number of experiments;
//! the same problem stated whole goes to the sparse path, whose normal
//! equations are dense in the offsets.
//!
//! `cargo run --release -p ctls-core --example experiments`

mod problems;

use std::time::Instant;

use ctls_core::{CtlsSolver, SolverOptions};

fn main() -> Result<(), ctls_core::CtlsError> {
    let solver = CtlsSolver::new(SolverOptions::default())?;
    let (sigma_y, sigma_u) = (0.3, 0.2);
    println!(
        "B experiments of {} samples on y(t) = c_b + 1.5 y(t−1) − 0.7 y(t−2) + u(t−1) + 0.5 u(t−2)",
        problems::EXPERIMENT_SAMPLES
    );
    println!(
        "σ_y = {sigma_y}, σ_u = {sigma_u}; RMSE over √CRLB (trace over θ, and over the offsets), seeded\n"
    );
    println!("|     B | runs | LS θ | CTLS θ | LS offsets | CTLS offsets | CTLS ms (median) |");
    println!("|------:|-----:|-----:|-------:|-----------:|-------------:|-----------------:|");
    for (count, runs) in [(10, 200), (100, 100), (1000, 20)] {
        // Each draw has its own offsets and inputs, so its own bound: the
        // ratios are of the summed squared errors to the summed bounds.
        let (mut bound_theta, mut bound_offsets) = (0.0, 0.0);
        let (mut ls, mut ctls, mut ms, mut truths) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for seed in 0..runs {
            let (noisy, exact, truth) = problems::experiments(count, sigma_y, sigma_u, seed);
            let crb = solver.cramer_rao_bound_coupled(&exact, &truth)?;
            bound_theta += (count..count + 4).map(|j| crb.get(j, j)).sum::<f64>() / runs as f64;
            bound_offsets += (0..count).map(|j| crb.get(j, j)).sum::<f64>() / runs as f64;
            let clock = Instant::now();
            let start = noisy.least_squares();
            let solution = solver.solve_coupled(&noisy, &start)?;
            ms.push(clock.elapsed().as_secs_f64() * 1e3);
            ls.push(start);
            ctls.push(solution.x);
            truths.push(truth);
        }
        let ratio = |est: &[Vec<f64>], range: std::ops::Range<usize>, bound: f64| {
            let sq: f64 = est
                .iter()
                .zip(&truths)
                .map(|(e, t)| range.clone().map(|j| (e[j] - t[j]).powi(2)).sum::<f64>())
                .sum();
            (sq / est.len() as f64 / bound).sqrt()
        };
        println!(
            "| {count:>5} | {runs:>4} | {:>4.2} | {:>6.3} | {:>10.3} | {:>12.3} | {:>16.2} |",
            ratio(&ls, count..count + 4, bound_theta),
            ratio(&ctls, count..count + 4, bound_theta),
            ratio(&ls, 0..count, bound_offsets),
            ratio(&ctls, 0..count, bound_offsets),
            median(&mut ms),
        );
    }
    // One solve of 200 experiments, stated by blocks and stated whole.
    let (noisy, _, _) = problems::experiments(200, sigma_y, sigma_u, 1);
    let start = noisy.least_squares();
    let clock = Instant::now();
    let blocks = solver.solve_coupled(&noisy, &start)?;
    let blocks_ms = clock.elapsed().as_secs_f64() * 1e3;
    let whole = noisy.whole();
    let clock = Instant::now();
    let sparse = solver.solve(&whole, &start)?;
    let sparse_ms = clock.elapsed().as_secs_f64() * 1e3;
    let gap = blocks
        .x
        .iter()
        .zip(&sparse.x)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    println!(
        "\nB = 200, one solve: by blocks {blocks_ms:.2} ms, whole on the sparse path {sparse_ms:.1} ms ({:.0}×); estimates differ by {gap:.1e}",
        sparse_ms / blocks_ms
    );
    Ok(())
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}
