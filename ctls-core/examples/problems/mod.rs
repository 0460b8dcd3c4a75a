//! The problem classes of the examples, shared with the tests that check
//! them and with the `structured` runner of `ctls-bench`: each builds a
//! seeded noisy instance, its noise-free twin (for the Cramér–Rao bound)
//! and the truth.
#![allow(dead_code)]

use ctls_core::faer::Mat;
use ctls_core::{LinearCtls, NoiseMatrix, StructureMatrix};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// A seeded instance: the noisy problem, the same problem on noise-free
/// data, and the true unknowns.
pub struct Instance {
    pub noisy: LinearCtls,
    pub exact: LinearCtls,
    pub truth: Vec<f64>,
}

fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    StandardNormal.sample(rng)
}

/// The errors-in-variables ARX model's true coefficients:
/// `y(t) = 1.5 y(t−1) − 0.7 y(t−2) + u(t−1) + 0.5 u(t−2)` (poles of modulus
/// 0.84).
pub const ARX_TRUTH: [f64; 4] = [1.5, -0.7, 1.0, 0.5];

/// An errors-in-variables ARX identification with `t` samples of input
/// `u` and output `y`, both measured with white noise (`sigma_u`,
/// `sigma_y`): the regressor `[y(t−1) y(t−2) u(t−1) u(t−2)]` is Toeplitz
/// in the two signals, `Z = y(t)`. `E = [noise of y, noise of u]`
/// (`K = 2t`), each sample's noise in up to three equations: `Σ` has
/// bandwidth 2.
pub fn arx(t: usize, sigma_y: f64, sigma_u: f64, seed: u64) -> Instance {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let burn = 100;
    let u0: Vec<f64> = (0..t + burn).map(|_| gaussian(&mut rng)).collect();
    let mut y0 = vec![0.0; t + burn];
    let [a1, a2, b1, b2] = ARX_TRUTH;
    for k in 2..t + burn {
        y0[k] = a1 * y0[k - 1] + a2 * y0[k - 2] + b1 * u0[k - 1] + b2 * u0[k - 2];
    }
    let (u0, y0) = (&u0[burn..], &y0[burn..]);
    let y: Vec<f64> = y0.iter().map(|v| v + sigma_y * gaussian(&mut rng)).collect();
    let u: Vec<f64> = u0.iter().map(|v| v + sigma_u * gaussian(&mut rng)).collect();
    let build = |y: &[f64], u: &[f64]| {
        let n = t - 2;
        let h = Mat::from_fn(n, 4, |i, j| match j {
            0 => y[i + 1],
            1 => y[i],
            2 => u[i + 1],
            _ => u[i],
        });
        let z: Vec<f64> = (0..n).map(|i| y[i + 2]).collect();
        // Measured = true + noise, so the noise-free data are the measured
        // ones minus the noise: every F is −(a shift).
        let k = 2 * t;
        let mut f = StructureMatrix::toeplitz(n, 2, k, 1).expect("in range");
        f.extend(StructureMatrix::toeplitz(n, 2, k, t + 1).expect("in range"));
        f.push(StructureMatrix::shift(n, k, 2).expect("in range"));
        let f = f.into_iter().map(|m| m.scaled(-1.0)).collect();
        let q = NoiseMatrix::Diagonal([vec![sigma_y * sigma_y; t], vec![sigma_u * sigma_u; t]].concat());
        LinearCtls::new(h, z, f, q).expect("a valid ARX problem")
    };
    Instance {
        noisy: build(&y, &u),
        exact: build(y0, u0),
        truth: ARX_TRUTH.to_vec(),
    }
}

/// Linear prediction of two real sinusoids (harmonic retrieval): `n`
/// samples of `cos(2π·0.20 t) + cos(2π·0.24 t + 1)` in white noise `sigma`,
/// `y(t + 4) = Σⱼ aⱼ y(t + 3 − j)`: `H` Hankel, each sample's noise in up to
/// five equations (`Σ` of bandwidth 4). The true coefficients are those of
/// the polynomial with roots `e^{±iω₁}`, `e^{±iω₂}`.
pub fn harmonic(n: usize, sigma: f64, seed: u64) -> Instance {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (w1, w2) = (
        2.0 * std::f64::consts::PI * 0.20,
        2.0 * std::f64::consts::PI * 0.24,
    );
    let (c1, c2) = (-2.0 * w1.cos(), -2.0 * w2.cos());
    let truth = vec![-(c1 + c2), -(2.0 + c1 * c2), -(c1 + c2), -1.0];
    let y0: Vec<f64> = (0..n)
        .map(|t| (w1 * t as f64).cos() + (w2 * t as f64 + 1.0).cos())
        .collect();
    let y: Vec<f64> = y0.iter().map(|v| v + sigma * gaussian(&mut rng)).collect();
    let build = |y: &[f64]| {
        let (l, rows) = (4, n - 4);
        let h = Mat::from_fn(rows, l, |i, j| y[i + l - 1 - j]);
        let z: Vec<f64> = (0..rows).map(|i| y[i + l]).collect();
        // Column j holds y(i + 3 − j): a Toeplitz matrix of the samples
        // (the reversed columns of the Hankel one).
        let mut f = StructureMatrix::toeplitz(rows, l, n, l - 1).expect("in range");
        f.push(StructureMatrix::shift(rows, n, l).expect("in range"));
        let f = f.into_iter().map(|m| m.scaled(-1.0)).collect();
        LinearCtls::new(h, z, f, NoiseMatrix::scaled_identity(n, sigma * sigma))
            .expect("a valid prediction problem")
    };
    Instance {
        noisy: build(&y),
        exact: build(&y0),
        truth,
    }
}

/// `√(Σⱼ MSEⱼ / Σⱼ CRBⱼⱼ)` over estimates of `truth`.
pub fn rmse_over_bound(estimates: &[Vec<f64>], truth: &[f64], bound_trace: f64) -> f64 {
    let mse: f64 = estimates
        .iter()
        .map(|x| x.iter().zip(truth).map(|(a, b)| (a - b).powi(2)).sum::<f64>())
        .sum::<f64>()
        / estimates.len() as f64;
    (mse / bound_trace).sqrt()
}
