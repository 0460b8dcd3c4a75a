//! Bearing-only localisation of many targets from a few sensors whose
//! bearings share one unknown bias: a problem stated through the row API
//! (`SeparableProblem` + `BlockProblem`), solved by CTLS, and compared
//! with the plain pseudo-linear LS over a Monte Carlo run.
//!
//! `cargo run --release -p ctls-core --example bearing_only`
//!
//! Sensor `k` at `s_k` measures the bearing of target `p` as
//! `θ̃ = atan2(y − s_y, x − s_x) + δ + ε` (`ε ~ N(0, σ²)`, `δ` a bias common
//! to every sensor, a compass misalignment). With `φ = θ̃ − δ` the bearing
//! equation is pseudo-linear in the position,
//!
//! ```text
//! r = sin φ (x − s_x) − cos φ (y − s_y) = 0,
//! ```
//!
//! and the noise enters both sides (the coefficients `sin φ`, `−cos φ` of
//! `H` and the right-hand side `sin φ s_x − cos φ s_y`): one noise term per
//! equation, with `b = ∂r/∂ε = −(cos φ (x − s_x) + sin φ (y − s_y))`, minus
//! the range. Plain LS weights every equation equally and is biased
//! towards the sensors; CTLS weights each by `1/(b² σ²)` at the estimate.
//! Each target's equations are one local block (two unknowns), `δ` is
//! shared: the Schur path solves it in time linear in the targets.

use ctls_core::{
    BlockProblem, CtlsSolver, LinearWeights, Linearized, Order, ParameterLayout, Row, RowWriter,
    SeparableProblem, SolverOptions, Weighting, check_block_rows, check_separable_derivatives,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// The bearings of every target from every sensor.
struct Bearings {
    sensors: Vec<[f64; 2]>,
    /// `theta[p * K + k]`: target `p` seen from sensor `k`.
    theta: Vec<f64>,
    sigma: f64,
    layout: ParameterLayout,
}

impl Bearings {
    fn new(sensors: Vec<[f64; 2]>, theta: Vec<f64>, sigma: f64) -> Self {
        let targets = theta.len() / sensors.len();
        Self {
            layout: ParameterLayout::uniform(targets, 2, 1),
            sensors,
            theta,
            sigma,
        }
    }

    fn sensors(&self) -> usize {
        self.sensors.len()
    }

    /// The bias's index: after every target's `(x, y)`.
    fn bias(&self) -> usize {
        self.layout.shared_start()
    }
}

impl SeparableProblem for Bearings {
    fn layout(&self) -> &ParameterLayout {
        &self.layout
    }

    fn equations(&self) -> usize {
        self.theta.len()
    }

    fn noise_variance(&self, _row: usize) -> f64 {
        self.sigma * self.sigma
    }

    /// One bearing: the row over `(x_p, y_p, δ)` with its gradients and the
    /// second derivatives (all in `δ`, since `r` and `b` are linear in the
    /// position).
    fn evaluate_row(&self, i: usize, x: &[f64], out: &mut RowWriter<'_>) {
        let (p, k) = (i / self.sensors(), i % self.sensors());
        let (ix, iy, id) = (2 * p, 2 * p + 1, self.bias());
        let [sx, sy] = self.sensors[k];
        let (dx, dy) = (x[ix] - sx, x[iy] - sy);
        let (s, c) = (self.theta[i] - x[id]).sin_cos();
        let r = s * dx - c * dy;
        let b = -(c * dx + s * dy);
        let mut row = Row::new([ix, iy, id]);
        row.residual = r;
        row.perturbation = b;
        if out.order() >= Order::Gradient {
            row.grad_residual = [s, -c, b];
            row.grad_perturbation = [-c, -s, -r];
        }
        let hess_r = [(0, 2, -c), (1, 2, -s), (2, 2, -r)];
        let hess_b = [(0, 2, -s), (1, 2, c), (2, 2, -b)];
        if out.order() >= Order::Hessian {
            out.push(&row, &hess_r, &hess_b);
        } else {
            out.push(&row, &[], &[]);
        }
    }

    fn blocks(&self) -> Option<&dyn BlockProblem> {
        Some(self)
    }
}

/// Target `p`'s bearings are consecutive: one local block each (the
/// default `evaluate_block` pushes them through `evaluate_row`).
impl BlockProblem for Bearings {
    fn block_rows(&self, p: usize) -> std::ops::Range<usize> {
        p * self.sensors()..(p + 1) * self.sensors()
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let sensors = vec![
        [0.0, 0.0],
        [8000.0, 0.0],
        [8000.0, 8000.0],
        [0.0, 8000.0],
        [4000.0, -2000.0],
    ];
    let targets = 20;
    let (sigma, bias) = (1.0f64.to_radians(), 2.0f64.to_radians());
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let area = rand_distr::Uniform::new(1000.0, 7000.0)?;
    let truth_xy: Vec<[f64; 2]> = (0..targets)
        .map(|_| [area.sample(&mut rng), area.sample(&mut rng)])
        .collect();
    let mut truth: Vec<f64> = truth_xy.iter().flat_map(|t| *t).collect();
    truth.push(bias);
    let noise = Normal::new(0.0, sigma)?;
    let observe = |rng: &mut ChaCha8Rng| -> Vec<f64> {
        truth_xy
            .iter()
            .flat_map(|t| sensors.iter().map(move |s| ((t[1] - s[1]).atan2(t[0] - s[0]), s)))
            .map(|(th, _)| th + bias + noise.sample(rng))
            .collect()
    };

    // The statement checks itself: analytic against finite-difference
    // derivatives, the block statement against the row statement.
    let problem = Bearings::new(sensors.clone(), observe(&mut rng), sigma);
    let check = check_separable_derivatives(&problem, &truth, Weighting::MaximumLikelihood, 1e-4)?;
    println!(
        "derivative check at the truth: gradient {:.1e}, Hessian {:.1e} (relative)",
        check.gradient_error, check.hessian_error
    );
    assert!(check.gradient_error < 1e-6 && check.hessian_error < 1e-6);
    assert!(check_block_rows(&problem, &truth)?.worst_equation.is_none());

    let solver = CtlsSolver::new(SolverOptions::default())?;
    // The Cramér–Rao bound: the covariance of the problem on noise-free
    // bearings at the truth.
    let exact_theta: Vec<f64> = truth_xy
        .iter()
        .flat_map(|t| {
            sensors
                .iter()
                .map(move |s| (t[1] - s[1]).atan2(t[0] - s[0]) + bias)
        })
        .collect();
    let crb =
        solver.cramer_rao_bound_separable(&Bearings::new(sensors.clone(), exact_theta, sigma), &truth)?;
    let crb_position = ((0..2 * targets).map(|j| crb.get(j, j)).sum::<f64>() / targets as f64).sqrt();
    let runs = 200;
    let (mut ls_sq, mut ctls_sq, mut predicted) = (0.0, 0.0, 0.0);
    let (mut ls_bias, mut ctls_bias) = (0.0, 0.0);
    for _ in 0..runs {
        let problem = Bearings::new(sensors.clone(), observe(&mut rng), sigma);
        // Plain LS: the equations with unit weights, linearised in δ at 0
        // from the middle of the area (exact in the positions).
        let mut x0 = vec![4000.0; problem.layout().len()];
        x0[problem.bias()] = 0.0;
        let ls = solver.solve_separable(&Linearized::new(&problem, &x0, LinearWeights::Unit)?, &x0)?;
        let ctls = solver.solve_separable(&problem, &ls.x)?;
        assert!(ctls.report.termination.converged());
        let position_error = |x: &[f64]| -> f64 {
            (0..2 * targets).map(|j| (x[j] - truth[j]).powi(2)).sum::<f64>() / targets as f64
        };
        ls_sq += position_error(&ls.x);
        ctls_sq += position_error(&ctls.x);
        ls_bias += (ls.x[problem.bias()] - bias).abs();
        ctls_bias += (ctls.x[problem.bias()] - bias).abs();
        let cov = ctls.covariance.as_ref().map_err(|e| e.to_string())?;
        predicted += (0..2 * targets).map(|j| cov.get(j, j)).sum::<f64>() / targets as f64;
    }
    let n = runs as f64;
    println!(
        "{runs} runs, {targets} targets, {} sensors, σ = 1°, common bias 2°:",
        sensors.len()
    );
    println!("| estimator | position RMSE (m) | mean |bias error| (°) |");
    println!("|---|---|---|");
    println!(
        "| plain pseudo-linear LS | {:.1} | {:.4} |",
        (ls_sq / n).sqrt(),
        (ls_bias / n).to_degrees()
    );
    println!(
        "| CTLS | {:.1} | {:.4} |",
        (ctls_sq / n).sqrt(),
        (ctls_bias / n).to_degrees()
    );
    println!(
        "Cramér–Rao bound: position RMSE {crb_position:.1} m (CTLS {:.3}× it, LS {:.3}×); CTLS's own covariance predicts {:.1} m",
        (ctls_sq / n).sqrt() / crb_position,
        (ls_sq / n).sqrt() / crb_position,
        (predicted / n).sqrt()
    );
    Ok(())
}
