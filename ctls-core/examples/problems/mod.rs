//! The problem classes of the examples, shared with the tests that check
//! them and with the `structured` runner of `ctls-bench`: each builds a
//! seeded noisy instance, its noise-free twin (for the Cramér–Rao bound)
//! and the truth.
#![allow(dead_code)]

use ctls_core::faer::Mat;
use ctls_core::{CoupledBlockProblem, LinearCtls, NoiseMatrix, ParameterLayout, StructureMatrix};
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
/// samples of `cos(2π·0.11 t) + cos(2π·0.27 t + 1)` in white noise `sigma`,
/// `y(t + 4) = Σⱼ aⱼ y(t + 3 − j)`: `H` Hankel, each sample's noise in up to
/// five equations (`Σ` of bandwidth 4). The true coefficients are those of
/// the polynomial with roots `e^{±iω₁}`, `e^{±iω₂}`.
pub fn harmonic(n: usize, sigma: f64, seed: u64) -> Instance {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (w1, w2) = (
        2.0 * std::f64::consts::PI * 0.11,
        2.0 * std::f64::consts::PI * 0.27,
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

/// An algebraic circle fit through points noisy in both coordinates:
/// `rᵢ = xᵢ² + yᵢ² − κ − 2a xᵢ − 2b yᵢ − c` over `[a, b, c]` (centre
/// `(a, b)`, `c = R² − a² − b²`), each row carrying two noise terms,
/// `∂rᵢ/∂e_x = 2a − 2xᵢ` and `∂rᵢ/∂e_y = 2b − 2yᵢ` (for the measured point
/// minus its noise). `κ` is the second-order bias correction: `E[x̃² + ỹ²]
/// = x² + y² + 2σ²`, so `κ = 2σ²` removes the bias of `c` that first-order
/// CTLS leaves (`κ = 0` is the plain statement).
pub struct Circle {
    pub points: Vec<[f64; 2]>,
    pub sigma: f64,
    pub kappa: f64,
    /// The geometric statement instead, `rᵢ = ‖pᵢ − (a, b)‖ − R` over `[a, b,
    /// R]` with one (radial) noise term per row: an equally sized
    /// separable problem with one term, for the cost comparison.
    pub single: bool,
    pub layout: ctls_core::ParameterLayout,
}

impl ctls_core::SeparableProblem for Circle {
    fn layout(&self) -> &ctls_core::ParameterLayout {
        &self.layout
    }
    fn equations(&self) -> usize {
        self.points.len()
    }
    fn noise_variance(&self, _row: usize) -> f64 {
        self.sigma * self.sigma
    }
    fn evaluate_row(&self, i: usize, x: &[f64], out: &mut ctls_core::RowWriter<'_>) {
        use ctls_core::{NoiseTerm, Row};
        let [px, py] = self.points[i];
        let mut row = Row::new([0, 1, 2]);
        row.residual = px * px + py * py - self.kappa - 2.0 * x[0] * px - 2.0 * x[1] * py - x[2];
        row.grad_residual = [-2.0 * px, -2.0 * py, -1.0];
        if self.single {
            let (dx, dy) = (px - x[0], py - x[1]);
            let d = dx.hypot(dy);
            let (nx, ny) = (dx / d, dy / d);
            row.residual = d - x[2];
            row.perturbation = -1.0;
            row.grad_residual = [-nx, -ny, -1.0];
            let hess = [
                (0, 0, (1.0 - nx * nx) / d),
                (1, 1, (1.0 - ny * ny) / d),
                (0, 1, -nx * ny / d),
            ];
            out.push(&row, &hess, &[]);
            return;
        }
        let mut ex = NoiseTerm::new(2.0 * x[0] - 2.0 * px, 1.0);
        ex.gradient = [2.0, 0.0, 0.0];
        let mut ey = NoiseTerm::new(2.0 * x[1] - 2.0 * py, 1.0);
        ey.gradient = [0.0, 2.0, 0.0];
        out.push_terms(&row, &[], &[ex, ey], [&[], &[]]);
    }
}

/// `n` points on an arc of the circle centred at `(1, −2)` of radius 5
/// (angles 0 to 1.5π), noisy with `sigma` in both coordinates: the noisy
/// circle, its noise-free twin and the truth `[a, b, c]` (`[a, b, R]` for
/// the geometric statement, `single`).
pub fn circle(n: usize, sigma: f64, kappa: bool, single: bool, seed: u64) -> (Circle, Circle, Vec<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (a, b, r) = (1.0, -2.0, 5.0);
    let exact: Vec<[f64; 2]> = (0..n)
        .map(|k| {
            let t = 1.5 * std::f64::consts::PI * k as f64 / n as f64;
            [a + r * t.cos(), b + r * t.sin()]
        })
        .collect();
    let noisy = exact
        .iter()
        .map(|p| {
            [
                p[0] + sigma * gaussian(&mut rng),
                p[1] + sigma * gaussian(&mut rng),
            ]
        })
        .collect();
    let make = |points, kappa| Circle {
        points,
        sigma,
        kappa,
        single,
        layout: ctls_core::ParameterLayout::dense(3),
    };
    let kappa = if kappa && !single {
        2.0 * sigma * sigma
    } else {
        0.0
    };
    let truth = if single {
        vec![a, b, r]
    } else {
        vec![a, b, r * r - a * a - b * b]
    };
    (make(noisy, kappa), make(exact, 0.0), truth)
}

/// The algebraic (Kåsa) least-squares circle: `rᵢ` minimised with unit
/// weights, the usual start and baseline.
pub fn circle_least_squares(c: &Circle) -> Vec<f64> {
    let n = c.points.len();
    let h = Mat::from_fn(n, 3, |i, j| match j {
        0 => 2.0 * c.points[i][0],
        1 => 2.0 * c.points[i][1],
        _ => 1.0,
    });
    let z: Vec<f64> = c
        .points
        .iter()
        .map(|p| p[0] * p[0] + p[1] * p[1] - c.kappa)
        .collect();
    let zc = Mat::from_fn(n, 1, |i, _| z[i]);
    use ctls_core::faer::linalg::solvers::SolveLstsq;
    let x = h.qr().solve_lstsq(&zc);
    let fit: Vec<f64> = (0..3).map(|j| x[(j, 0)]).collect();
    if c.single {
        vec![
            fit[0],
            fit[1],
            (fit[2] + fit[0] * fit[0] + fit[1] * fit[1]).max(0.0).sqrt(),
        ]
    } else {
        fit
    }
}

/// TDOA localisation with noisy sensor positions: range differences
/// `dᵢ = ‖p − sᵢ‖ − ‖p − s₀‖ + εᵢ` (`i = 1…M`) from sensors whose positions
/// are themselves measured with noise `σ_s` per axis. `E = [ε₁…ε_M, η₀,
/// η₁, …, η_M]` (each `η` two components), `K = M + 2(M + 1)`; the
/// reference sensor's noise `η₀` enters every equation, so `Σ` is dense:
/// a general [`CtlsProblem`](ctls_core::CtlsProblem) with `r` nonlinear
/// in `p` and `B` depending on `p`.
#[derive(Clone)]
pub struct Tdoa {
    /// Measured sensor positions, the reference first.
    pub sensors: Vec<[f64; 2]>,
    /// Measured range differences to sensors 1…M.
    pub differences: Vec<f64>,
    pub sigma_d: f64,
    pub sigma_s: f64,
}

/// `ρ = ‖p − s‖`, `u = (p − s)/ρ`, `G = ∇u = (I − uuᵀ)/ρ`.
fn geometry(p: &[f64], s: [f64; 2]) -> (f64, [f64; 2], [[f64; 2]; 2]) {
    let v = [p[0] - s[0], p[1] - s[1]];
    let rho = v[0].hypot(v[1]);
    let u = [v[0] / rho, v[1] / rho];
    let g = [
        [(1.0 - u[0] * u[0]) / rho, -u[0] * u[1] / rho],
        [-u[0] * u[1] / rho, (1.0 - u[1] * u[1]) / rho],
    ];
    (rho, u, g)
}

/// `∇²(uᵀη) = (3(uᵀη) uuᵀ − (uᵀη) I − ηuᵀ − uηᵀ) / ρ²`.
fn third(rho: f64, u: [f64; 2], eta: [f64; 2]) -> [[f64; 2]; 2] {
    let ue = u[0] * eta[0] + u[1] * eta[1];
    let mut t = [[0.0; 2]; 2];
    for a in 0..2 {
        for b in 0..2 {
            let delta = if a == b { 1.0 } else { 0.0 };
            t[a][b] = (3.0 * ue * u[a] * u[b] - ue * delta - eta[a] * u[b] - u[a] * eta[b]) / (rho * rho);
        }
    }
    t
}

impl Tdoa {
    fn m(&self) -> usize {
        self.differences.len()
    }
    /// The index in `E` of sensor `k`'s first coordinate.
    fn eta(&self, k: usize) -> usize {
        self.m() + 2 * k
    }
}

impl ctls_core::CtlsProblem for Tdoa {
    fn dimensions(&self) -> ctls_core::Dimensions {
        ctls_core::Dimensions {
            equations: self.m(),
            parameters: 2,
            noise: self.m() + 2 * self.sensors.len(),
        }
    }
    fn residual(&self, x: &[f64], r: &mut [f64]) {
        let (rho0, _, _) = geometry(x, self.sensors[0]);
        for (i, ri) in r.iter_mut().enumerate() {
            *ri = geometry(x, self.sensors[i + 1]).0 - rho0 - self.differences[i];
        }
    }
    fn jacobian(&self, x: &[f64], mut jac: ctls_core::faer::MatMut<'_, f64>) {
        let (_, u0, _) = geometry(x, self.sensors[0]);
        for i in 0..self.m() {
            let (_, u, _) = geometry(x, self.sensors[i + 1]);
            for a in 0..2 {
                jac[(i, a)] = u[a] - u0[a];
            }
        }
    }
    fn perturbation_map(&self, x: &[f64], mut b: ctls_core::faer::MatMut<'_, f64>) {
        let (_, u0, _) = geometry(x, self.sensors[0]);
        for i in 0..self.m() {
            let (_, u, _) = geometry(x, self.sensors[i + 1]);
            b[(i, i)] = 1.0;
            for a in 0..2 {
                b[(i, self.eta(i + 1) + a)] = u[a];
                b[(i, self.eta(0) + a)] = -u0[a];
            }
        }
    }
    fn perturbation_map_derivatives(
        &self,
        x: &[f64],
        e: &[f64],
        lambda: &[f64],
        mut be_x: ctls_core::faer::MatMut<'_, f64>,
        mut btl_x: ctls_core::faer::MatMut<'_, f64>,
    ) {
        let (_, _, g0) = geometry(x, self.sensors[0]);
        let eta0 = [e[self.eta(0)], e[self.eta(0) + 1]];
        let total: f64 = lambda.iter().sum();
        for i in 0..self.m() {
            let (_, _, g) = geometry(x, self.sensors[i + 1]);
            let k = self.eta(i + 1);
            let eta = [e[k], e[k + 1]];
            for a in 0..2 {
                // ∂(B e)ᵢ/∂p = G_i η_i − G₀ η₀.
                be_x[(i, a)] = (0..2).map(|c| g[a][c] * eta[c] - g0[a][c] * eta0[c]).sum::<f64>();
                // ∂(Bᵀλ)/∂p: λᵢ G_i for η_i, −(Σλ) G₀ for η₀.
                for c in 0..2 {
                    btl_x[(k + c, a)] = lambda[i] * g[c][a];
                }
            }
        }
        for a in 0..2 {
            for c in 0..2 {
                btl_x[(self.eta(0) + c, a)] = -total * g0[c][a];
            }
        }
    }
    fn lagrangian_hessian(
        &self,
        x: &[f64],
        lambda: &[f64],
        e: &[f64],
        mut hess: ctls_core::faer::MatMut<'_, f64>,
    ) {
        let (rho0, u0, g0) = geometry(x, self.sensors[0]);
        let t0 = third(rho0, u0, [e[self.eta(0)], e[self.eta(0) + 1]]);
        for i in 0..self.m() {
            let (rho, u, g) = geometry(x, self.sensors[i + 1]);
            let k = self.eta(i + 1);
            let t = third(rho, u, [e[k], e[k + 1]]);
            for a in 0..2 {
                for c in 0..2 {
                    hess[(a, c)] += lambda[i] * (g[a][c] - g0[a][c] + t[a][c] - t0[a][c]);
                }
            }
        }
    }
    fn noise_covariance(&self) -> NoiseMatrix {
        NoiseMatrix::Diagonal(
            [
                vec![self.sigma_d * self.sigma_d; self.m()],
                vec![self.sigma_s * self.sigma_s; 2 * self.sensors.len()],
            ]
            .concat(),
        )
    }
}

/// Six sensors on a 10 km ring (the reference at the centre), a target
/// inside: the noisy problem (σ_d, σ_s), its noise-free twin and the
/// truth.
pub fn tdoa(sigma_d: f64, sigma_s: f64, seed: u64) -> (Tdoa, Tdoa, Vec<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let truth = vec![3000.0, 4000.0];
    let mut sensors = vec![[0.0, 0.0]];
    sensors.extend((0..5).map(|k| {
        let t = 2.0 * std::f64::consts::PI * k as f64 / 5.0;
        [10_000.0 * t.cos(), 10_000.0 * t.sin()]
    }));
    let distance = |s: [f64; 2]| (truth[0] - s[0]).hypot(truth[1] - s[1]);
    let exact_d: Vec<f64> = sensors[1..]
        .iter()
        .map(|&s| distance(s) - distance(sensors[0]))
        .collect();
    let noisy_s = sensors
        .iter()
        .map(|s| {
            [
                s[0] + sigma_s * gaussian(&mut rng),
                s[1] + sigma_s * gaussian(&mut rng),
            ]
        })
        .collect();
    let noisy_d = exact_d.iter().map(|d| d + sigma_d * gaussian(&mut rng)).collect();
    (
        Tdoa {
            sensors: noisy_s,
            differences: noisy_d,
            sigma_d,
            sigma_s,
        },
        Tdoa {
            sensors,
            differences: exact_d,
            sigma_d,
            sigma_s,
        },
        truth,
    )
}

/// The circle fit corrected for its second-order bias by a parametric
/// bootstrap: `resamples` data sets simulated around the fitted circle
/// (the measured points projected onto it, plus fresh noise σ), each
/// fitted from `fit`; the estimate minus the mean shift they show.
pub fn circle_bootstrap(
    noisy: &Circle,
    fit: &[f64],
    solver: &ctls_core::CtlsSolver,
    resamples: usize,
    seed: u64,
) -> Result<Vec<f64>, ctls_core::CtlsError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
    let (a, b) = (fit[0], fit[1]);
    let r = (fit[2] + a * a + b * b).max(0.0).sqrt();
    let on_circle: Vec<[f64; 2]> = noisy
        .points
        .iter()
        .map(|p| {
            let (dx, dy) = (p[0] - a, p[1] - b);
            let d = dx.hypot(dy).max(f64::MIN_POSITIVE);
            [a + r * dx / d, b + r * dy / d]
        })
        .collect();
    let mut shift = [0.0; 3];
    for _ in 0..resamples {
        let points = on_circle
            .iter()
            .map(|p| {
                [
                    p[0] + noisy.sigma * gaussian(&mut rng),
                    p[1] + noisy.sigma * gaussian(&mut rng),
                ]
            })
            .collect();
        let sample = Circle {
            points,
            sigma: noisy.sigma,
            kappa: noisy.kappa,
            single: noisy.single,
            layout: ctls_core::ParameterLayout::dense(3),
        };
        let s = solver.solve_separable(&sample, fit)?;
        for j in 0..3 {
            shift[j] += (s.x[j] - fit[j]) / resamples as f64;
        }
    }
    Ok((0..3).map(|j| fit[j] - shift[j]).collect())
}

/// A straight line `y = 2x + 1` through `n` points noisy in both
/// coordinates (σ_x = 0.1, σ_y = 0.2), as a `LinearCtls` whose noise
/// components each enter one equation (`Σ` diagonal): the classical
/// errors-in-variables regression.
pub fn line(n: usize, seed: u64) -> Instance {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (sx, sy) = (0.1, 0.2);
    let x0: Vec<f64> = (0..n).map(|i| 10.0 * i as f64 / n as f64).collect();
    let y0: Vec<f64> = x0.iter().map(|x| 2.0 * x + 1.0).collect();
    let x: Vec<f64> = x0.iter().map(|v| v + sx * gaussian(&mut rng)).collect();
    let y: Vec<f64> = y0.iter().map(|v| v + sy * gaussian(&mut rng)).collect();
    let build = |x: &[f64], y: &[f64]| {
        let h = Mat::from_fn(n, 2, |i, j| if j == 0 { x[i] } else { 1.0 });
        let f = vec![
            StructureMatrix::shift(n, 2 * n, 0)
                .expect("in range")
                .scaled(-1.0),
            StructureMatrix::zeros(n, 2 * n),
            StructureMatrix::shift(n, 2 * n, n)
                .expect("in range")
                .scaled(-1.0),
        ];
        let q = NoiseMatrix::Diagonal([vec![sx * sx; n], vec![sy * sy; n]].concat());
        LinearCtls::new(h, y.to_vec(), f, q).expect("a valid line fit")
    };
    Instance {
        noisy: build(&x, &y),
        exact: build(&x0, &y0),
        truth: vec![2.0, 1.0],
    }
}

/// Samples per experiment of [`experiments`].
pub const EXPERIMENT_SAMPLES: usize = 20;

/// Several experiments on one errors-in-variables ARX system
/// ([`ARX_TRUTH`]), each with an output offset `c_b` of its own: experiment
/// `b` is a [`LinearCtls`] in `[c_b, θ]` whose samples' noise enters up to
/// three of its equations and none of another's (`Σ` block diagonal).
pub struct Experiments {
    pub layout: ParameterLayout,
    pub blocks: Vec<LinearCtls>,
}

impl CoupledBlockProblem for Experiments {
    type Block<'a> = &'a LinearCtls;

    fn layout(&self) -> &ParameterLayout {
        &self.layout
    }

    fn block(&self, b: usize) -> &LinearCtls {
        &self.blocks[b]
    }
}

/// One experiment's regression `y(t) = c + θᵀ[y(t−1) y(t−2) u(t−1) u(t−2)]`
/// over its `t` samples, `E = [noise of y, noise of u]`.
fn experiment(y: &[f64], u: &[f64], sigma_y: f64, sigma_u: f64) -> LinearCtls {
    let t = y.len();
    let n = t - 2;
    let h = Mat::from_fn(n, 5, |i, j| match j {
        0 => 1.0,
        1 => y[i + 1],
        2 => y[i],
        3 => u[i + 1],
        _ => u[i],
    });
    let z: Vec<f64> = (0..n).map(|i| y[i + 2]).collect();
    let k = 2 * t;
    // The offset's column is exact; the others are shifts of the signals.
    let mut f = vec![StructureMatrix::zeros(n, k)];
    f.extend(StructureMatrix::toeplitz(n, 2, k, 1).expect("in range"));
    f.extend(StructureMatrix::toeplitz(n, 2, k, t + 1).expect("in range"));
    f.push(StructureMatrix::shift(n, k, 2).expect("in range"));
    let f = f.into_iter().map(|m| m.scaled(-1.0)).collect();
    let q = NoiseMatrix::Diagonal([vec![sigma_y * sigma_y; t], vec![sigma_u * sigma_u; t]].concat());
    LinearCtls::new(h, z, f, q).expect("a valid experiment")
}

/// `count` experiments of [`EXPERIMENT_SAMPLES`] samples each, seeded: the
/// noisy problem, its noise-free twin and the truth `[c_0 … c_{count−1}, θ]`.
pub fn experiments(
    count: usize,
    sigma_y: f64,
    sigma_u: f64,
    seed: u64,
) -> (Experiments, Experiments, Vec<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let t = EXPERIMENT_SAMPLES;
    let burn = 50;
    let [a1, a2, b1, b2] = ARX_TRUTH;
    let (mut noisy, mut exact, mut offsets) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..count {
        let c = 2.0 * gaussian(&mut rng);
        let u0: Vec<f64> = (0..t + burn).map(|_| gaussian(&mut rng)).collect();
        let mut y0 = vec![c / (1.0 - a1 - a2); t + burn];
        for k in 2..t + burn {
            y0[k] = c + a1 * y0[k - 1] + a2 * y0[k - 2] + b1 * u0[k - 1] + b2 * u0[k - 2];
        }
        let (u0, y0) = (&u0[burn..], &y0[burn..]);
        let y: Vec<f64> = y0.iter().map(|v| v + sigma_y * gaussian(&mut rng)).collect();
        let u: Vec<f64> = u0.iter().map(|v| v + sigma_u * gaussian(&mut rng)).collect();
        noisy.push(experiment(&y, &u, sigma_y, sigma_u));
        exact.push(experiment(y0, u0, sigma_y, sigma_u));
        offsets.push(c);
    }
    let layout = ParameterLayout::uniform(count, 1, 4);
    let truth = [offsets, ARX_TRUTH.to_vec()].concat();
    (
        Experiments {
            layout: layout.clone(),
            blocks: noisy,
        },
        Experiments {
            layout,
            blocks: exact,
        },
        truth,
    )
}

impl Experiments {
    /// The whole problem as one [`LinearCtls`] in `[c_0 … c_{B−1}, θ]`:
    /// the blocks' equations and noise stacked (what the dense and sparse
    /// paths solve).
    pub fn whole(&self) -> LinearCtls {
        let count = self.blocks.len();
        let (rows, noise): (Vec<usize>, Vec<usize>) = self
            .blocks
            .iter()
            .map(|b| (b.h().nrows(), b.structure()[0].ncols()))
            .unzip();
        let (n, k) = (rows.iter().sum::<usize>(), noise.iter().sum::<usize>());
        let l = count + 4;
        let mut h = Mat::zeros(n, l);
        let mut z = Vec::with_capacity(n);
        let mut f: Vec<Vec<(usize, usize, f64)>> = vec![Vec::new(); l + 1];
        let mut q = Vec::with_capacity(k);
        let (mut r0, mut k0) = (0, 0);
        for (b, block) in self.blocks.iter().enumerate() {
            for i in 0..rows[b] {
                h[(r0 + i, b)] = block.h()[(i, 0)];
                for j in 0..4 {
                    h[(r0 + i, count + j)] = block.h()[(i, j + 1)];
                }
            }
            z.extend_from_slice(block.z());
            // Block column 0 is c_b's, columns 1–4 θ's, column 5 Z's.
            for (j, m) in block.structure().iter().enumerate() {
                let target = match j {
                    0 => b,
                    5 => l,
                    j => count + j - 1,
                };
                f[target].extend(m.entries().iter().map(|&(i, c, v)| (r0 + i, k0 + c, v)));
            }
            let NoiseMatrix::Diagonal(d) = ctls_core::CtlsProblem::noise_covariance(block) else {
                panic!("the experiments' noise is diagonal");
            };
            q.extend(d);
            r0 += rows[b];
            k0 += noise[b];
        }
        let f = f
            .into_iter()
            .map(|e| StructureMatrix::from_triplets(n, k, e).expect("in range"))
            .collect();
        LinearCtls::new(h, z, f, NoiseMatrix::Diagonal(q)).expect("a valid stacked problem")
    }

    /// The least-squares estimate, `O(N)`: `θ` from the regressions with
    /// each experiment's means removed, then each `c_b` from its
    /// experiment's mean residual (the LS solution of the whole problem).
    pub fn least_squares(&self) -> Vec<f64> {
        let (mut ata, mut atb) = ([[0.0; 4]; 4], [0.0; 4]);
        let mut means = Vec::with_capacity(self.blocks.len());
        for block in &self.blocks {
            let (h, z) = (block.h(), block.z());
            let n = z.len() as f64;
            let mut m = [0.0; 5];
            for i in 0..z.len() {
                for j in 0..4 {
                    m[j] += h[(i, j + 1)] / n;
                }
                m[4] += z[i] / n;
            }
            for i in 0..z.len() {
                let phi: Vec<f64> = (0..4).map(|j| h[(i, j + 1)] - m[j]).collect();
                for a in 0..4 {
                    for b in 0..4 {
                        ata[a][b] += phi[a] * phi[b];
                    }
                    atb[a] += phi[a] * (z[i] - m[4]);
                }
            }
            means.push(m);
        }
        let a = Mat::from_fn(4, 4, |i, j| ata[i][j]);
        let rhs = Mat::from_fn(4, 1, |i, _| atb[i]);
        let theta = ctls_core::faer::prelude::Solve::solve(
            &a.llt(ctls_core::faer::Side::Lower)
                .expect("informative regressors"),
            &rhs,
        );
        let mut x: Vec<f64> = means
            .iter()
            .map(|m| m[4] - (0..4).map(|j| theta[(j, 0)] * m[j]).sum::<f64>())
            .collect();
        x.extend((0..4).map(|j| theta[(j, 0)]));
        x
    }
}
