//! TDOA localisation with noisy sensor positions: five range differences
//! to a reference sensor, every sensor's surveyed position off by σ_s per
//! axis. The reference's error enters every equation, so `Σ = B Q Bᵀ` is
//! dense and depends on the estimate: a general [`CtlsProblem`] with a
//! nonlinear residual, checked against finite differences, solved by
//! CTLS, and compared with the ML solve that trusts the surveyed positions
//! and with the Cramér–Rao bound that accounts for their errors.
//!
//! `cargo run --release -p ctls-core --example tdoa`

mod problems;

use ctls_core::{CtlsSolver, SolverOptions, Weighting, check_derivatives};

fn main() -> Result<(), ctls_core::CtlsError> {
    let solver = CtlsSolver::new(SolverOptions::default())?;
    let (sigma_d, runs) = (3.0, 500);
    let check = {
        let (noisy, _, truth) = problems::tdoa(sigma_d, 20.0, 0);
        check_derivatives(
            &noisy,
            &[truth[0] + 40.0, truth[1] - 25.0],
            Weighting::MaximumLikelihood,
            1e-4,
        )?
    };
    println!(
        "derivative check: gradient {:.1e}, Hessian {:.1e} (relative)\n",
        check.gradient_error, check.hessian_error
    );
    println!(
        "σ_d = {sigma_d} m, {runs} seeded runs; position RMSE over √CRLB (the bound with sensor errors)\n"
    );
    println!("| σ_s (m) | √CRLB (m) | trusting the survey / √CRLB | CTLS / √CRLB |");
    println!("|---:|---:|---:|---:|");
    for sigma_s in [1.0, 10.0, 30.0] {
        let (_, exact, truth) = problems::tdoa(sigma_d, sigma_s, 0);
        let crb = solver.cramer_rao_bound(&exact, &truth)?;
        let bound = crb.get(0, 0) + crb.get(1, 1);
        let (mut naive, mut ctls) = (Vec::new(), Vec::new());
        for seed in 0..runs {
            let (noisy, _, _) = problems::tdoa(sigma_d, sigma_s, seed);
            // The ML estimate for exact sensors: the same cost with the
            // sensors' variance taken as negligible.
            let trusting = problems::Tdoa {
                sigma_s: 1e-6,
                ..noisy.clone()
            };
            let start = [truth[0] + 200.0, truth[1] - 150.0];
            let a = solver.solve(&trusting, &start)?;
            let b = solver.solve(&noisy, &a.x)?;
            naive.push(a.x);
            ctls.push(b.x);
        }
        println!(
            "| {sigma_s} | {:.2} | {:.3} | {:.3} |",
            bound.sqrt(),
            problems::rmse_over_bound(&naive, &truth, bound),
            problems::rmse_over_bound(&ctls, &truth, bound)
        );
    }
    Ok(())
}
