//! The sparse path against the dense one on the same problems: banded
//! (Toeplitz/Hankel-like) and unstructured random sparse perturbation
//! maps, under both weightings; and the errors of a badly stated
//! structure.

use crate::common::{self, *};
use ctls_core::faer::Mat;
use ctls_core::{
    CtlsError, CtlsSolver, LinearCtls, NoiseMatrix, SolverOptions, Storage, StructureMatrix, Weighting,
};
use proptest::prelude::*;
use rand::RngExt;

fn solver_with(storage: Storage, weighting: Weighting) -> CtlsSolver {
    let mut o = SolverOptions::default();
    o.storage = storage;
    o.weighting = weighting;
    CtlsSolver::new(o).expect("valid options")
}

/// A random problem with banded structure: `N` equations over `K = N + L`
/// samples, column `j`'s noise the samples `i + L − 1 − j` scaled at
/// random (so `Σ` has bandwidth `L`), `Z`'s the samples `i + L`.
fn random_banded(seed: u64, n: usize, l: usize) -> (LinearCtls, Vec<f64>) {
    let mut r = rng(seed);
    let k = n + l;
    let truth: Vec<f64> = (0..l).map(|_| normal(&mut r)).collect();
    let h = random_mat(&mut r, n, l);
    let mut f: Vec<StructureMatrix> = (0..l)
        .map(|j| {
            let t = (0..n)
                .map(|i| (i, i + l - 1 - j, 0.5 + uniform(&mut r, 0.0, 1.0)))
                .collect();
            StructureMatrix::from_triplets(n, k, t).expect("in range")
        })
        .collect();
    f.push(StructureMatrix::shift(n, k, l).expect("in range").scaled(-1.0));
    let z: Vec<f64> = (0..n)
        .map(|i| (0..l).map(|j| h[(i, j)] * truth[j]).sum::<f64>() + 0.1 * normal(&mut r))
        .collect();
    let q = NoiseMatrix::Diagonal((0..k).map(|_| uniform(&mut r, 0.005, 0.02)).collect());
    (LinearCtls::new(h, z, f, q).expect("valid"), truth)
}

/// Relative difference, with an absolute floor of `1e-12 · scale`.
fn rel(a: f64, b: f64, scale: f64) -> f64 {
    (a - b).abs() / (a.abs().max(b.abs()).max(1e-12 * scale)).max(f64::MIN_POSITIVE)
}

/// Both paths do the same arithmetic up to the order of summation in
/// `Σ`'s factor and the products of the derivative matrices: rounding of
/// order 1e-15 relative per operation, amplified by the conditioning of
/// the Newton systems (≤ 1e4 here); the bound 1e-9 keeps two
/// orders of margin above what we measured (≤ 5e-12 over these cases).
const AGREE: f64 = 1e-9;

/// A random problem whose noise components each enter one equation
/// (1–3 per equation, each in several `Fⱼ`): `Σ` diagonal.
fn random_diagonal(seed: u64, n: usize, l: usize) -> (LinearCtls, Vec<f64>) {
    let mut r = rng(seed);
    let per_row: Vec<usize> = (0..n)
        .map(|_| 1 + (normal(&mut r).abs() * 1.5) as usize % 3)
        .collect();
    let k: usize = per_row.iter().sum();
    let mut first = vec![0; n];
    for i in 1..n {
        first[i] = first[i - 1] + per_row[i - 1];
    }
    let truth: Vec<f64> = (0..l).map(|_| normal(&mut r)).collect();
    let h = random_mat(&mut r, n, l);
    let f: Vec<StructureMatrix> = (0..=l)
        .map(|j| {
            let mut t = Vec::new();
            for i in 0..n {
                for c in first[i]..first[i] + per_row[i] {
                    // Z's noise on the first component of every row, so
                    // that every equation carries noise at any X.
                    if j == l && c == first[i] {
                        t.push((i, c, -1.0));
                    } else if j < l && r.random_bool(0.6) {
                        t.push((i, c, uniform(&mut r, -1.0, 1.0)));
                    }
                }
            }
            StructureMatrix::from_triplets(n, k, t).expect("in range")
        })
        .collect();
    let z: Vec<f64> = (0..n)
        .map(|i| (0..l).map(|j| h[(i, j)] * truth[j]).sum::<f64>() + 0.1 * normal(&mut r))
        .collect();
    let q = NoiseMatrix::Diagonal((0..k).map(|_| uniform(&mut r, 0.005, 0.02)).collect());
    (LinearCtls::new(h, z, f, q).expect("valid"), truth)
}

/// The solutions, costs, perturbations and covariances of two storages
/// under weighting `w`, compared: the worst relative difference.
fn disagreement(p: &LinearCtls, x0: &[f64], w: Weighting, a: Storage, b: Storage) -> f64 {
    let da = solver_with(a, w).solve(p, x0).expect("solves");
    let db = solver_with(b, w).solve(p, x0).expect("solves");
    assert!(da.report.termination.converged() && db.report.termination.converged());
    assert_eq!(da.perturbation.len(), db.perturbation.len());
    let xs = da.x.iter().map(|v| v.abs()).fold(1.0, f64::max);
    let mut worst = rel(da.cost, db.cost, 1.0);
    for (u, v) in da.x.iter().zip(&db.x) {
        worst = worst.max(rel(*u, *v, xs));
    }
    let es = da.perturbation.iter().map(|v| v.abs()).fold(0.0, f64::max);
    for (u, v) in da.perturbation.iter().zip(&db.perturbation) {
        worst = worst.max((u - v).abs() / es.max(f64::MIN_POSITIVE));
    }
    let (ca, cb) = (
        da.covariance.as_ref().expect("covariance"),
        db.covariance.as_ref().expect("covariance"),
    );
    for i in 0..x0.len() {
        for j in 0..x0.len() {
            let scale = (ca.get(i, i) * ca.get(j, j)).sqrt();
            worst = worst.max((ca.get(i, j) - cb.get(i, j)).abs() / scale);
        }
    }
    worst
}

proptest! {
    #![proptest_config(common::proptest_config(48))]

    #[test]
    fn diagonal_problems_agree_on_every_path(seed in any::<u64>(), n in 24usize..60, l in 1usize..7) {
        let (p, truth) = random_diagonal(seed, n, l);
        let auto = CtlsSolver::new(SolverOptions::default()).expect("valid");
        prop_assert_eq!(auto.storage_for(&p).expect("valid"), Storage::Separable);
        let ml = Weighting::MaximumLikelihood;
        let d = disagreement(&p, &truth, ml, Storage::Dense, Storage::Separable)
            .max(disagreement(&p, &truth, ml, Storage::Sparse, Storage::Separable));
        prop_assert!(d < AGREE, "disagreement {d:e}");
    }

    #[test]
    fn banded_problems_agree(seed in any::<u64>(), n in 24usize..80, l in 1usize..5,
                             frobenius in any::<bool>()) {
        let (p, truth) = random_banded(seed, n, l);
        let w = if frobenius { Weighting::Frobenius } else { Weighting::MaximumLikelihood };
        let d = disagreement(&p, &truth, w, Storage::Dense, Storage::Sparse);
        prop_assert!(d < AGREE, "disagreement {d:e}");
    }

    #[test]
    fn random_sparse_problems_agree(seed in any::<u64>(), n in 24usize..40, l in 1usize..4, extra in 0usize..4) {
        let mut r = rng(seed);
        let p = random_linear(&mut r, n, l, n + extra, false);
        let x0 = p.least_squares().expect("full rank");
        let d = disagreement(&p, &x0, Weighting::MaximumLikelihood, Storage::Dense, Storage::Sparse);
        prop_assert!(d < AGREE, "disagreement {d:e}");
    }
}

#[test]
fn auto_takes_the_sparse_path_where_it_can() {
    let (p, _) = random_banded(1, 40, 3);
    let auto = CtlsSolver::new(SolverOptions::default()).expect("valid");
    assert_eq!(auto.storage_for(&p).expect("valid"), Storage::Sparse);
    let (small, _) = random_banded(1, Storage::SPARSE_FROM - 1, 3);
    assert_eq!(auto.storage_for(&small).expect("valid"), Storage::Dense);
    // A dense Q has no sparse Σ: Auto falls back, Sparse refuses.
    let mut r = rng(2);
    let dense_q = random_linear(&mut r, 30, 2, 32, true);
    assert_eq!(auto.storage_for(&dense_q).expect("valid"), Storage::Dense);
    let err = solver_with(Storage::Sparse, Weighting::MaximumLikelihood)
        .solve(&dense_q, &[0.0, 0.0])
        .expect_err("no sparse path");
    assert!(
        matches!(
            err,
            CtlsError::InvalidOption {
                option: "storage",
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn an_equation_without_noise_is_named() {
    let n = 30;
    let h = Mat::from_fn(n, 1, |i, _| i as f64);
    let z: Vec<f64> = (0..n).map(|i| 2.0 * i as f64).collect();
    // Equation 7 carries no noise term.
    let cols: Vec<usize> = (0..n).filter(|&i| i != 7).collect();
    let f1 =
        StructureMatrix::from_triplets(n, n, cols.iter().map(|&i| (i, i, 1.0)).collect()).expect("valid");
    let p = LinearCtls::new(
        h,
        z,
        vec![f1, StructureMatrix::zeros(n, n)],
        NoiseMatrix::scaled_identity(n, 1.0),
    )
    .expect("valid");
    let err = solver_with(Storage::Sparse, Weighting::MaximumLikelihood)
        .solve(&p, &[1.0])
        .expect_err("singular Σ");
    assert!(err.to_string().contains("equation 7 carries no noise"), "{err}");
}

#[test]
fn structure_errors_name_the_index_and_the_matrix() {
    let err = StructureMatrix::from_triplets(3, 3, vec![(0, 0, 1.0), (1, 3, 1.0)]).expect_err("out of range");
    assert_eq!(
        err.to_string(),
        "invalid structure: triplet 1 has column 3, but the matrix has 3 columns"
    );
    let err = StructureMatrix::toeplitz(4, 3, 10, 1).expect_err("negative sample");
    assert!(err.to_string().contains("`first` must be at least 2"), "{err}");
    let err = StructureMatrix::hankel(4, 3, 5, 0).expect_err("past the end");
    assert!(
        err.to_string().contains("needs samples 2..6 but E has 5"),
        "{err}"
    );
    let h = Mat::from_fn(4, 1, |i, _| i as f64);
    let f = vec![
        StructureMatrix::shift(4, 8, 0).expect("valid"),
        StructureMatrix::zeros(3, 8),
    ];
    let err = LinearCtls::new(h, vec![0.0; 4], f, NoiseMatrix::scaled_identity(8, 1.0)).expect_err("3 rows");
    assert_eq!(
        err.to_string(),
        "invalid structure: structure matrix F2 (of Z) has 3 rows, H has 4"
    );
}

#[test]
fn least_squares_and_tls_on_exact_data_are_the_truth() {
    let mut r = rng(3);
    let (n, l) = (12, 3);
    let h = random_mat(&mut r, n, l);
    let truth = [0.5, -1.25, 2.0];
    let z: Vec<f64> = (0..n)
        .map(|i| (0..l).map(|j| h[(i, j)] * truth[j]).sum())
        .collect();
    let f = (0..=l)
        .map(|j| StructureMatrix::shift(n, n * (l + 1), j * n).expect("valid"))
        .collect();
    let p = LinearCtls::new(h, z, f, NoiseMatrix::scaled_identity(n * (l + 1), 1.0)).expect("valid");
    for x in [
        p.least_squares().expect("LS"),
        p.total_least_squares().expect("TLS"),
    ] {
        for (a, b) in x.iter().zip(&truth) {
            assert!((a - b).abs() < 1e-12, "{x:?}");
        }
    }
}

/// A line `y = a·x` through points that lie on a vertical line: the CTLS
/// cost decreases towards its value at `a = ∞`, and the run is named
/// divergent after a dozen steps, not at the divergence limit.
#[test]
fn a_run_to_infinity_is_reported_as_diverged_early() {
    let n = 30;
    let h = Mat::from_fn(n, 1, |i, _| 1.0 + 1e-3 * ((i * 7 % 11) as f64 - 5.0));
    let z: Vec<f64> = (0..n).map(|i| i as f64 - 14.5).collect();
    let f = vec![
        StructureMatrix::shift(n, 2 * n, 0).expect("valid").scaled(-1.0),
        StructureMatrix::shift(n, 2 * n, n).expect("valid").scaled(-1.0),
    ];
    let p = LinearCtls::new(h, z, f, NoiseMatrix::scaled_identity(2 * n, 1.0)).expect("valid");
    for storage in [Storage::Dense, Storage::Sparse] {
        let s = solver_with(storage, Weighting::MaximumLikelihood)
            .solve(&p, &[1.0])
            .expect("solves");
        assert_eq!(
            s.report.termination,
            ctls_core::Termination::Diverged,
            "{storage:?}: {:?}",
            s.report
        );
        assert!(
            s.report.iterations <= 30,
            "{storage:?}: {} iterations",
            s.report.iterations
        );
    }
}

/// The derivative checker compares a sparse statement of `B` with the
/// dense one and names the entry where they part.
#[test]
fn checker_finds_a_pattern_that_disagrees_with_the_map() {
    struct Wrong(LinearCtls);
    impl ctls_core::CtlsProblem for Wrong {
        fn dimensions(&self) -> ctls_core::Dimensions {
            self.0.dimensions()
        }
        fn residual(&self, x: &[f64], r: &mut [f64]) {
            self.0.residual(x, r)
        }
        fn jacobian(&self, x: &[f64], j: ctls_core::faer::MatMut<'_, f64>) {
            self.0.jacobian(x, j)
        }
        fn perturbation_map(&self, x: &[f64], b: ctls_core::faer::MatMut<'_, f64>) {
            self.0.perturbation_map(x, b)
        }
        fn perturbation_pattern(&self) -> Option<Vec<(usize, usize)>> {
            self.0.perturbation_pattern()
        }
        fn perturbation_values(&self, x: &[f64], v: &mut [f64]) {
            self.0.perturbation_values(x, v);
            v[3] += 0.5;
        }
        fn perturbation_map_derivatives(
            &self,
            x: &[f64],
            e: &[f64],
            l: &[f64],
            be: ctls_core::faer::MatMut<'_, f64>,
            bl: ctls_core::faer::MatMut<'_, f64>,
        ) {
            self.0.perturbation_map_derivatives(x, e, l, be, bl)
        }
        fn lagrangian_hessian(&self, x: &[f64], l: &[f64], e: &[f64], h: ctls_core::faer::MatMut<'_, f64>) {
            self.0.lagrangian_hessian(x, l, e, h)
        }
        fn noise_covariance(&self) -> NoiseMatrix {
            self.0.noise_covariance()
        }
    }
    let (p, truth) = random_banded(5, 30, 2);
    assert!(ctls_core::check_derivatives(&p, &truth, Weighting::MaximumLikelihood, 1e-4).is_ok());
    let err = ctls_core::check_derivatives(&Wrong(p), &truth, Weighting::MaximumLikelihood, 1e-4)
        .expect_err("a wrong value");
    assert!(err.to_string().contains("by perturbation_map but"), "{err}");
}
