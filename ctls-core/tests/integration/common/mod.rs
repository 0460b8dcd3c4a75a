//! Test problems shared by the integration tests.
#![allow(dead_code, missing_docs)]

use ctls_core::faer::{Mat, MatMut};
use ctls_core::{
    CtlsProblem, Dimensions, LinearCtls, NoiseMatrix, Order, ParameterLayout, Row as FixedRow, RowWriter,
    SeparableProblem, StructureMatrix,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

pub fn normal(rng: &mut ChaCha8Rng) -> f64 {
    StandardNormal.sample(rng)
}

pub fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    rng.random_range(lo..hi)
}

pub fn random_mat(rng: &mut ChaCha8Rng, n: usize, m: usize) -> Mat<f64> {
    Mat::from_fn(n, m, |_, _| normal(rng))
}

/// A random symmetric positive definite matrix `A Aᵀ/k + I`.
pub fn random_spd(rng: &mut ChaCha8Rng, k: usize) -> Mat<f64> {
    let a = random_mat(rng, k, k);
    let mut s = &a * a.transpose() * (1.0 / k as f64);
    for i in 0..k {
        s[(i, i)] += 1.0;
    }
    s
}

/// A random classical CTLS problem with `k ≥ n` noise components, sparse
/// random structure matrices and a diagonal or dense noise covariance.
pub fn random_linear(rng: &mut ChaCha8Rng, n: usize, l: usize, k: usize, dense_q: bool) -> LinearCtls {
    let h = random_mat(rng, n, l);
    let z: Vec<f64> = (0..n).map(|_| normal(rng)).collect();
    let f = (0..=l)
        .map(|j| {
            // F_{L+1} has a full diagonal so that every equation carries
            // noise and Σ is non-singular.
            let mut t: Vec<(usize, usize, f64)> = if j == l {
                (0..n).map(|i| (i, i, 1.0 + normal(rng).abs())).collect()
            } else {
                Vec::new()
            };
            for i in 0..n {
                for j in 0..k {
                    if rng.random_bool(0.4) {
                        t.push((i, j, normal(rng)));
                    }
                }
            }
            StructureMatrix::from_triplets(n, k, t).expect("valid triplets")
        })
        .collect();
    let q = if dense_q {
        NoiseMatrix::Dense(random_spd(rng, k))
    } else {
        NoiseMatrix::Diagonal((0..k).map(|_| uniform(rng, 0.5, 2.0)).collect())
    };
    LinearCtls::new(h, z, f, q).expect("valid problem")
}

/// A problem whose residual is quadratic in `X` (so `H` depends on `X`)
/// and whose perturbation map has linear and quadratic terms:
///
/// rᵢ = h₀ᵢ·x + ½ xᵀCᵢx − zᵢ,   B = B₀ + Σⱼ xⱼ B₁ⱼ + ½ Σⱼ xⱼ² B₂ⱼ.
pub struct Quadratic {
    pub n: usize,
    pub l: usize,
    pub k: usize,
    pub h0: Mat<f64>,
    pub c: Vec<Mat<f64>>,
    pub z: Vec<f64>,
    pub b0: Mat<f64>,
    pub b1: Vec<Mat<f64>>,
    pub b2: Vec<Mat<f64>>,
    pub q: NoiseMatrix,
}

impl Quadratic {
    pub fn random(rng: &mut ChaCha8Rng, n: usize, l: usize, k: usize) -> Self {
        let sym = |rng: &mut ChaCha8Rng| {
            let a = random_mat(rng, l, l);
            Mat::from_fn(l, l, |i, j| 0.3 * (a[(i, j)] + a[(j, i)]))
        };
        Self {
            n,
            l,
            k,
            h0: random_mat(rng, n, l),
            c: (0..n).map(|_| sym(rng)).collect(),
            z: (0..n).map(|_| normal(rng)).collect(),
            // A dominant [3I 0] keeps Σ = BWBᵀ away from singular, where the
            // cost is so sharply curved that no finite difference is accurate.
            b0: random_mat(rng, n, k) + Mat::from_fn(n, k, |i, j| if i == j { 3.0 } else { 0.0 }),
            b1: (0..l).map(|_| random_mat(rng, n, k) * 0.3).collect(),
            b2: (0..l).map(|_| random_mat(rng, n, k) * 0.2).collect(),
            q: NoiseMatrix::Dense(random_spd(rng, k)),
        }
    }

    fn db(&self, x: &[f64], j: usize) -> Mat<f64> {
        &self.b1[j] + &self.b2[j] * x[j]
    }
}

impl CtlsProblem for Quadratic {
    fn dimensions(&self) -> Dimensions {
        Dimensions {
            equations: self.n,
            parameters: self.l,
            noise: self.k,
        }
    }

    fn residual(&self, x: &[f64], r: &mut [f64]) {
        for i in 0..self.n {
            let mut v = -self.z[i];
            for j in 0..self.l {
                v += self.h0[(i, j)] * x[j];
                for m in 0..self.l {
                    v += 0.5 * x[j] * self.c[i][(j, m)] * x[m];
                }
            }
            r[i] = v;
        }
    }

    fn jacobian(&self, x: &[f64], mut jac: MatMut<'_, f64>) {
        for i in 0..self.n {
            for j in 0..self.l {
                jac[(i, j)] = self.h0[(i, j)] + (0..self.l).map(|m| self.c[i][(j, m)] * x[m]).sum::<f64>();
            }
        }
    }

    fn perturbation_map(&self, x: &[f64], mut b: MatMut<'_, f64>) {
        let mut m = self.b0.clone();
        for j in 0..self.l {
            m += &self.b1[j] * x[j] + &self.b2[j] * (0.5 * x[j] * x[j]);
        }
        b.copy_from(&m);
    }

    fn perturbation_map_derivatives(
        &self,
        x: &[f64],
        e: &[f64],
        lambda: &[f64],
        mut be_x: MatMut<'_, f64>,
        mut btl_x: MatMut<'_, f64>,
    ) {
        for j in 0..self.l {
            let d = self.db(x, j);
            for i in 0..self.n {
                be_x[(i, j)] = (0..self.k).map(|c| d[(i, c)] * e[c]).sum();
            }
            for c in 0..self.k {
                btl_x[(c, j)] = (0..self.n).map(|i| d[(i, c)] * lambda[i]).sum();
            }
        }
    }

    fn lagrangian_hessian(&self, _x: &[f64], lambda: &[f64], e: &[f64], mut hess: MatMut<'_, f64>) {
        for i in 0..self.n {
            for a in 0..self.l {
                for b in 0..self.l {
                    hess[(a, b)] += lambda[i] * self.c[i][(a, b)];
                }
            }
        }
        for j in 0..self.l {
            let mut v = 0.0;
            for i in 0..self.n {
                for c in 0..self.k {
                    v += lambda[i] * self.b2[j][(i, c)] * e[c];
                }
            }
            hess[(j, j)] += v;
        }
    }

    fn noise_covariance(&self) -> NoiseMatrix {
        self.q.clone()
    }
}

/// A separable problem with random smooth rows: row `i` touches the
/// parameters of one local block and up to two shared ones;
/// rᵢ = αᵢ + gᵢᵀv + ½vᵀCᵢv + βᵢ sin(v₀), bᵢ = b₀ᵢ + dᵢᵀv + ½vᵀDᵢv.
pub struct RandomRows {
    pub layout: ParameterLayout,
    pub rows: Vec<Row>,
}

pub struct Row {
    pub vars: Vec<usize>,
    pub alpha: f64,
    pub g: Vec<f64>,
    pub c: Vec<f64>,
    pub beta: f64,
    pub b0: f64,
    pub d: Vec<f64>,
    pub dd: Vec<f64>,
    pub variance: f64,
    pub gram: f64,
}

impl RandomRows {
    pub fn random(
        rng: &mut ChaCha8Rng,
        blocks: usize,
        block_size: usize,
        shared: usize,
        rows_per_block: usize,
    ) -> Self {
        let layout = ParameterLayout::uniform(blocks, block_size, shared);
        let mut rows = Vec::new();
        for blk in 0..blocks {
            for _ in 0..rows_per_block {
                let mut vars: Vec<usize> = layout.block(blk).collect();
                for s in 0..shared {
                    if rng.random_bool(0.6) {
                        vars.push(layout.shared_start() + s);
                    }
                }
                // Every other row lists its unknowns shared-first and in
                // decreasing order: assembly has a fast path for rows in
                // increasing order, and both paths must agree.
                if rows.len() % 2 == 1 {
                    vars.reverse();
                }
                rows.push(Row::random(rng, vars));
            }
        }
        Self { layout, rows }
    }
}

impl Row {
    fn random(rng: &mut ChaCha8Rng, vars: Vec<usize>) -> Self {
        let n = vars.len();
        let sym = |rng: &mut ChaCha8Rng, s: f64| {
            let a: Vec<f64> = (0..n * n).map(|_| normal(rng)).collect();
            (0..n * n)
                .map(|jk| s * (a[jk] + a[(jk % n) * n + jk / n]))
                .collect::<Vec<_>>()
        };
        Self {
            alpha: normal(rng),
            g: (0..n).map(|_| normal(rng)).collect(),
            c: sym(rng, 0.2),
            beta: 0.5 * normal(rng),
            b0: 3.0 + uniform(rng, 0.0, 1.0),
            d: (0..n).map(|_| 0.2 * normal(rng)).collect(),
            dd: sym(rng, 0.05),
            variance: uniform(rng, 0.5, 2.0),
            gram: uniform(rng, 0.5, 2.0),
            vars,
        }
    }
}

impl SeparableProblem for RandomRows {
    fn layout(&self) -> &ParameterLayout {
        &self.layout
    }

    fn equations(&self) -> usize {
        self.rows.len()
    }

    fn noise_variance(&self, row: usize) -> f64 {
        self.rows[row].variance
    }

    fn frobenius_gram(&self, row: usize) -> Option<f64> {
        Some(self.rows[row].gram)
    }

    fn evaluate_row(&self, row: usize, x: &[f64], out: &mut RowWriter<'_>) {
        let rw = &self.rows[row];
        let v = rw.values(x, out.order());
        push(out, &rw.vars, &v);
    }
}

/// Pushes a row of [`RandomRows`] at its size.
pub fn push(out: &mut RowWriter<'_>, vars: &[usize], v: &RowValues) {
    fn fixed<const N: usize>(out: &mut RowWriter<'_>, vars: &[usize], v: &RowValues) {
        let row = FixedRow::<N> {
            vars: std::array::from_fn(|k| vars[k]),
            residual: v.residual,
            perturbation: v.perturbation,
            grad_residual: std::array::from_fn(|k| v.grad_r.get(k).copied().unwrap_or(0.0)),
            grad_perturbation: std::array::from_fn(|k| v.grad_b.get(k).copied().unwrap_or(0.0)),
        };
        out.push(&row, &v.hess_r, &v.hess_b);
    }
    match vars.len() {
        1 => fixed::<1>(out, vars, v),
        2 => fixed::<2>(out, vars, v),
        3 => fixed::<3>(out, vars, v),
        4 => fixed::<4>(out, vars, v),
        5 => fixed::<5>(out, vars, v),
        n => {
            assert_eq!(n, 6, "rows of RandomRows touch at most 6 parameters");
            fixed::<6>(out, vars, v)
        }
    }
}

/// One row of [`RandomRows`] at a point, for either statement of the rows.
pub struct RowValues {
    pub residual: f64,
    pub perturbation: f64,
    pub grad_r: Vec<f64>,
    pub grad_b: Vec<f64>,
    pub hess_r: Vec<(usize, usize, f64)>,
    pub hess_b: Vec<(usize, usize, f64)>,
}

impl Row {
    pub fn values(&self, x: &[f64], order: Order) -> RowValues {
        let rw = self;
        let n = rw.vars.len();
        let v: Vec<f64> = rw.vars.iter().map(|&i| x[i]).collect();
        let quad = |m: &[f64]| -> f64 {
            let mut s = 0.0;
            for j in 0..n {
                for k in 0..n {
                    s += 0.5 * v[j] * m[j + k * n] * v[k];
                }
            }
            s
        };
        let mut out = RowValues {
            residual: rw.alpha
                + (0..n).map(|j| rw.g[j] * v[j]).sum::<f64>()
                + quad(&rw.c)
                + rw.beta * v[0].sin(),
            perturbation: rw.b0 + (0..n).map(|j| rw.d[j] * v[j]).sum::<f64>() + quad(&rw.dd),
            grad_r: vec![0.0; n],
            grad_b: vec![0.0; n],
            hess_r: Vec::new(),
            hess_b: Vec::new(),
        };
        if order >= Order::Gradient {
            out.grad_r = (0..n)
                .map(|j| rw.g[j] + (0..n).map(|k| rw.c[j + k * n] * v[k]).sum::<f64>())
                .collect();
            out.grad_b = (0..n)
                .map(|j| rw.d[j] + (0..n).map(|k| rw.dd[j + k * n] * v[k]).sum::<f64>())
                .collect();
            out.grad_r[0] += rw.beta * v[0].cos();
        }
        if order >= Order::Hessian {
            for j in 0..n {
                for k in 0..=j {
                    let extra = if j == 0 && k == 0 {
                        -rw.beta * v[0].sin()
                    } else {
                        0.0
                    };
                    out.hess_r.push((j, k, rw.c[j + k * n] + extra));
                    out.hess_b.push((j, k, rw.dd[j + k * n]));
                }
            }
        }
        out
    }
}

/// The classical TLS solution of `H X ≈ Z` from the SVD of `[H Z]`.
pub fn svd_tls(h: &Mat<f64>, z: &[f64]) -> Vec<f64> {
    let (n, l) = (h.nrows(), h.ncols());
    let c = Mat::from_fn(n, l + 1, |i, j| if j < l { h[(i, j)] } else { z[i] });
    let svd = c.svd().expect("svd converges");
    // Singular values are in non-increasing order: the last column of V.
    let v = svd.V().col(l);
    (0..l).map(|j| -v[j] / v[l]).collect()
}

/// Least squares `argmin ‖H X − Z‖`.
pub fn least_squares(h: &Mat<f64>, z: &[f64]) -> Vec<f64> {
    use ctls_core::faer::linalg::solvers::SolveLstsq;
    let n = h.nrows();
    let rhs = Mat::from_fn(n, 1, |i, _| z[i]);
    let x = h.qr().solve_lstsq(&rhs);
    (0..h.ncols()).map(|j| x[(j, 0)]).collect()
}

/// Forward linear prediction of a noisy sequence `y`:
/// y_{i+L} = Σⱼ aⱼ y_{i+L−j}; every sample's noise enters both `H`
/// (Hankel) and `Z`. Returns the CTLS problem with `Q = σ² I`.
pub fn linear_prediction(y: &[f64], l: usize, sigma: f64) -> LinearCtls {
    let k = y.len();
    let n = k - l;
    let h = Mat::from_fn(n, l, |i, j| y[i + l - 1 - j]);
    let z: Vec<f64> = (0..n).map(|i| y[i + l]).collect();
    // The noise-free sample is the measured one minus its noise.
    let mut f: Vec<StructureMatrix> = (0..l)
        .map(|j| {
            StructureMatrix::from_triplets(n, k, (0..n).map(|i| (i, i + l - 1 - j, -1.0)).collect())
                .expect("valid")
        })
        .collect();
    f.push(StructureMatrix::from_triplets(n, k, (0..n).map(|i| (i, i + l, -1.0)).collect()).expect("valid"));
    LinearCtls::new(h, z, f, NoiseMatrix::scaled_identity(k, sigma * sigma)).expect("valid")
}

/// A solver with default options but the given linear solver and
/// weighting.
pub fn solver(
    linear_solver: ctls_core::LinearSolver,
    weighting: ctls_core::Weighting,
) -> ctls_core::CtlsSolver {
    ctls_core::CtlsSolver::new({
        let mut o = ctls_core::SolverOptions::default();
        o.linear_solver = linear_solver;
        o.weighting = weighting;
        o
    })
    .expect("valid options")
}

/// The property tests' configuration: `cases` cases from a fixed seed, so
/// that `cargo test` explores the same cases on every machine; set
/// `PROPTEST_RNG_SEED` to explore others.
pub fn proptest_config(cases: u32) -> proptest::test_runner::Config {
    let mut config = proptest::test_runner::Config::with_cases(cases);
    if config.rng_seed == proptest::test_runner::RngSeed::Random {
        config.rng_seed = proptest::test_runner::RngSeed::Fixed(20_261_213);
    }
    config
}
