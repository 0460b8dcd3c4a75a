//! Linear prediction of two noisy sinusoids (Hankel data): LS, TLS and
//! CTLS side by side.
//!
//! `cargo run --release -p ctls-core --example linear_prediction`

use ctls_core::faer::Mat;
use ctls_core::faer::linalg::solvers::SolveLstsq;
use ctls_core::{CtlsSolver, LinearCtls, NoiseMatrix, SolverOptions, StructureMatrix};

fn main() -> Result<(), ctls_core::CtlsError> {
    // Two unit sinusoids at normalised frequencies 0.20 and 0.24, 30
    // samples with deterministic pseudo-noise of σ = 0.1.
    let (w1, w2) = (
        2.0 * std::f64::consts::PI * 0.20,
        2.0 * std::f64::consts::PI * 0.24,
    );
    let (b1, b2) = (-2.0 * w1.cos(), -2.0 * w2.cos());
    let truth = [-(b1 + b2), -(2.0 + b1 * b2), -(b1 + b2), -1.0];
    let sigma = 0.1;
    let mut state = 12345u64;
    let mut noise = || {
        // Box–Muller on a small LCG: the example needs no RNG crate.
        let mut u = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let (a, b) = (u(), u());
        (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
    };
    let y: Vec<f64> = (0..30)
        .map(|n| (w1 * n as f64).cos() + (w2 * n as f64 + 1.0).cos() + sigma * noise())
        .collect();

    // Forward prediction: y[i+4] = Σⱼ aⱼ y[i+3−j]; each sample's noise sits
    // in up to five entries of the Hankel [H Z].
    let (l, k) = (4, y.len());
    let n = k - l;
    let h = Mat::from_fn(n, l, |i, j| y[i + l - 1 - j]);
    let z: Vec<f64> = (0..n).map(|i| y[i + l]).collect();
    let mut f: Vec<StructureMatrix> = (0..l)
        .map(|j| StructureMatrix::from_triplets(n, k, (0..n).map(|i| (i, i + l - 1 - j, -1.0)).collect()))
        .collect::<Result<_, _>>()?;
    f.push(StructureMatrix::from_triplets(
        n,
        k,
        (0..n).map(|i| (i, i + l, -1.0)).collect(),
    )?);
    let problem = LinearCtls::new(
        h.clone(),
        z.clone(),
        f,
        NoiseMatrix::scaled_identity(k, sigma * sigma),
    )?;

    let zc = Mat::from_fn(n, 1, |i, _| z[i]);
    let ls_m = h.qr().solve_lstsq(&zc);
    let ls: Vec<f64> = (0..l).map(|j| ls_m[(j, 0)]).collect();
    let c = Mat::from_fn(n, l + 1, |i, j| if j < l { h[(i, j)] } else { z[i] });
    let v = c.svd().expect("SVD converges").V().col(l).to_owned();
    let tls: Vec<f64> = (0..l).map(|j| -v[j] / v[l]).collect();

    let solution = CtlsSolver::new(SolverOptions::default())?.solve(&problem, &ls)?;
    let err = |x: &[f64]| {
        x.iter()
            .zip(&truth)
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    println!("linear prediction of two sinusoids, 30 samples, σ = {sigma}");
    println!("  truth {truth:.4?}");
    println!("  LS    {ls:.4?}  error {:.4}", err(&ls));
    println!("  TLS   {tls:.4?}  error {:.4}", err(&tls));
    println!("  CTLS  {:.4?}  error {:.4}", solution.x, err(&solution.x));
    println!(
        "  CTLS: {:?} after {} Newton iterations; cost {:.2} (χ² with {} degrees of freedom)",
        solution.report.termination,
        solution.report.iterations,
        solution.cost,
        n - l
    );
    if let Ok(cov) = &solution.covariance {
        let sd: Vec<f64> = (0..l).map(|j| cov.std_dev(j)).collect();
        println!(
            "  CTLS standard deviations {sd:.4?}, reciprocal condition {:.2e}",
            cov.reciprocal_condition()
        );
    }
    Ok(())
}
