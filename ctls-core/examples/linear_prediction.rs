//! Harmonic retrieval by linear prediction: two sinusoids in white noise,
//! the prediction equations' `[H Z]` Hankel in the samples. LS, the
//! unstructured TLS and CTLS (structured, on the sparse path) against the
//! Cramér–Rao bound of the prediction coefficients. (The sinusoids put
//! the prediction polynomial's roots on the unit circle: `Σ = σ² B Bᵀ` is
//! nearly singular at their frequencies and the bound falls as `1/n³`;
//! closely spaced frequencies or a low SNR leave CTLS in a wrong local
//! minimum, as they do every linear-prediction method.)
//!
//! `cargo run --release -p ctls-core --example linear_prediction`

mod problems;

use ctls_core::{CtlsSolver, SolverOptions};

fn main() -> Result<(), ctls_core::CtlsError> {
    let solver = CtlsSolver::new(SolverOptions::default())?;
    let sigma = 0.1;
    println!("y(t) = cos(2π·0.11 t) + cos(2π·0.27 t + 1) + noise (σ = {sigma}); y(t+4) = Σⱼ aⱼ y(t+3−j)");
    println!("coefficient RMSE over √CRLB (trace), seeded Monte Carlo\n");
    println!("| samples | runs | LS | TLS | CTLS | CTLS iterations (median) |");
    println!("|---:|---:|---:|---:|---:|---:|");
    for (n, runs) in [(50, 400), (200, 200), (1000, 100)] {
        let first = problems::harmonic(n, sigma, 0);
        let crb = solver.cramer_rao_bound(&first.exact, &first.truth)?;
        let bound: f64 = (0..4).map(|j| crb.get(j, j)).sum();
        let (mut ls, mut tls, mut ctls, mut its) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for seed in 0..runs {
            let inst = problems::harmonic(n, sigma, seed);
            // TLS is the closer start: LS is biased far off here.
            let start = inst.noisy.total_least_squares()?;
            let s = solver.solve(&inst.noisy, &start)?;
            ls.push(inst.noisy.least_squares()?);
            its.push(s.report.iterations);
            tls.push(start);
            ctls.push(s.x);
        }
        its.sort_unstable();
        let ratio = |e: &[Vec<f64>]| problems::rmse_over_bound(e, &first.truth, bound);
        println!(
            "| {n} | {runs} | {:.2} | {:.2} | {:.3} | {} |",
            ratio(&ls),
            ratio(&tls),
            ratio(&ctls),
            its[its.len() / 2]
        );
    }
    Ok(())
}
