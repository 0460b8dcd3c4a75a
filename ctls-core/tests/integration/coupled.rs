//! The coupled-block path (noise shared by the equations of one block)
//! against the dense and sparse paths on the same problem stated whole,
//! and its input errors.

use crate::problems;

use ctls_core::{
    CoupledBlockProblem, CtlsError, CtlsSolver, LinearCtls, LinearSolver, ParameterLayout, SolverOptions,
    Storage,
};
use proptest::prelude::*;

fn solver(storage: Storage, linear_solver: LinearSolver) -> CtlsSolver {
    let mut o = SolverOptions::default();
    o.storage = storage;
    o.linear_solver = linear_solver;
    o.gradient_tolerance = 1e-12;
    CtlsSolver::new(o).expect("valid options")
}

fn rel(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-300);
    a.iter().zip(b).fold(0.0f64, |m, (x, y)| m.max((x - y).abs())) / scale
}

/// The Schur and dense solves of the blocks, and the dense and sparse
/// solves of the whole problem, agree: estimate, cost, perturbation and
/// covariance to 1e-9.
fn assert_paths_agree(count: usize, seed: u64) {
    let (noisy, _, _) = problems::experiments(count, 0.3, 0.2, seed);
    let whole = noisy.whole();
    let start = noisy.least_squares();
    let ls = whole.least_squares().expect("full rank");
    assert!(
        rel(&start, &ls) < 1e-9,
        "O(N) LS {:.2e} from the dense LS",
        rel(&start, &ls)
    );
    let schur = solver(Storage::Auto, LinearSolver::Schur)
        .solve_coupled(&noisy, &start)
        .expect("solves");
    assert!(schur.report.termination.converged(), "{:?}", schur.report);
    let blocks_dense = solver(Storage::Auto, LinearSolver::Dense)
        .solve_coupled(&noisy, &start)
        .expect("solves");
    let dense = solver(Storage::Dense, LinearSolver::Auto)
        .solve(&whole, &start)
        .expect("solves");
    let sparse = solver(Storage::Sparse, LinearSolver::Auto)
        .solve(&whole, &start)
        .expect("solves");
    for (name, other) in [
        ("blocks, dense system", &blocks_dense),
        ("whole, dense", &dense),
        ("whole, sparse", &sparse),
    ] {
        assert!(
            rel(&schur.x, &other.x) < 1e-9,
            "{name}: x {:.2e}",
            rel(&schur.x, &other.x)
        );
        assert!(
            (schur.cost - other.cost).abs() <= 1e-9 * other.cost,
            "{name}: cost {} vs {}",
            schur.cost,
            other.cost
        );
        assert!(
            rel(&schur.perturbation, &other.perturbation) < 1e-9,
            "{name}: E* {:.2e}",
            rel(&schur.perturbation, &other.perturbation)
        );
        let (a, b) = (
            schur.covariance.as_ref().expect("covariance"),
            other.covariance.as_ref().expect("covariance"),
        );
        let l = schur.x.len();
        let worst = (0..l)
            .flat_map(|i| (0..l).map(move |j| (i, j)))
            .map(|(i, j)| (a.get(i, j) - b.get(i, j)).abs() / (b.get(i, i) * b.get(j, j)).sqrt())
            .fold(0.0, f64::max);
        assert!(worst < 1e-9, "{name}: covariance {worst:.2e}");
    }
}

#[test]
fn coupled_blocks_agree_with_the_dense_and_sparse_paths() {
    assert_paths_agree(6, 1);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]
    #[test]
    fn coupled_blocks_agree_with_the_whole_problem(count in 2usize..9, seed in 0u64..1000) {
        assert_paths_agree(count, seed);
    }
}

#[test]
fn the_bound_of_the_blocks_is_the_bound_of_the_whole_problem() {
    let (_, exact, truth) = problems::experiments(5, 0.3, 0.2, 3);
    let s = solver(Storage::Auto, LinearSolver::Auto);
    let a = s.cramer_rao_bound_coupled(&exact, &truth).expect("bound");
    let b = s.cramer_rao_bound(&exact.whole(), &truth).expect("bound");
    for i in 0..truth.len() {
        assert!((a.get(i, i) - b.get(i, i)).abs() <= 1e-9 * b.get(i, i), "{i}");
    }
}

/// A block stated over the wrong number of unknowns is named.
#[test]
fn a_block_over_the_wrong_unknowns_is_an_error_naming_it() {
    struct Wrong(problems::Experiments, ParameterLayout);
    impl CoupledBlockProblem for Wrong {
        type Block<'a> = &'a LinearCtls;
        fn layout(&self) -> &ParameterLayout {
            &self.1
        }
        fn block(&self, b: usize) -> &LinearCtls {
            &self.0.blocks[b]
        }
    }
    let (noisy, _, _) = problems::experiments(3, 0.3, 0.2, 1);
    // Two shared unknowns where the blocks have four.
    let wrong = Wrong(noisy, ParameterLayout::uniform(3, 1, 2));
    let err = solver(Storage::Auto, LinearSolver::Auto)
        .solve_coupled(&wrong, &[0.0; 5])
        .expect_err("refused");
    assert!(
        matches!(&err, CtlsError::InvalidLayout { reason } if reason.contains("block 0 is stated over 5 unknowns")),
        "{err}"
    );
}

/// `p` with its unknowns taken in the order `cols` (new unknown `j` is old
/// `cols[j]`) and its noise components renumbered by `comps` (old
/// component `c` becomes `comps[c]`).
fn shuffled(p: &LinearCtls, cols: &[usize], comps: &[usize]) -> LinearCtls {
    use ctls_core::faer::Mat;
    use ctls_core::{CtlsProblem, NoiseMatrix, StructureMatrix};
    let (n, l, k) = (p.h().nrows(), p.h().ncols(), comps.len());
    let h = Mat::from_fn(n, l, |i, j| p.h()[(i, cols[j])]);
    let f = cols
        .iter()
        .chain(std::iter::once(&l))
        .map(|&j| {
            let e = p.structure()[j]
                .entries()
                .iter()
                .map(|&(i, c, v)| (i, comps[c], v))
                .collect();
            StructureMatrix::from_triplets(n, k, e).expect("in range")
        })
        .collect();
    let NoiseMatrix::Diagonal(q) = p.noise_covariance() else {
        panic!("diagonal noise");
    };
    let mut qs = vec![0.0; k];
    for (c, v) in q.iter().enumerate() {
        qs[comps[c]] = *v;
    }
    LinearCtls::new(h, p.z().to_vec(), f, NoiseMatrix::Diagonal(qs)).expect("valid")
}

/// A whole `LinearCtls` whose noise couples the equations of each
/// experiment only is routed by blocks, whatever the order of its unknowns
/// and noise components; the solution, its perturbation (in the problem's
/// own components) and its covariance (in its own unknowns) are those of
/// the sparse path to 1e-9.
#[test]
fn a_block_local_linear_ctls_is_routed_by_blocks_in_its_own_order() {
    let count = 40;
    let (noisy, exact, truth) = problems::experiments(count, 0.3, 0.2, 7);
    let whole = noisy.whole();
    let (l, k) = (count + 4, whole.structure()[0].ncols());
    // Unknowns reversed, noise components rotated by a third.
    let cols: Vec<usize> = (0..l).rev().collect();
    let comps: Vec<usize> = (0..k).map(|c| (c + k / 3) % k).collect();
    let mixed = shuffled(&whole, &cols, &comps);
    let auto = solver(Storage::Auto, LinearSolver::Auto);
    assert_eq!(auto.storage_for(&mixed).expect("valid"), Storage::Blocks);
    assert_eq!(auto.storage_for(&whole).expect("valid"), Storage::Blocks);
    let start = noisy.least_squares();
    let mixed_start: Vec<f64> = cols.iter().map(|&j| start[j]).collect();
    let by_blocks = auto.solve(&mixed, &mixed_start).expect("solves");
    let sparse = solver(Storage::Sparse, LinearSolver::Auto)
        .solve(&whole, &start)
        .expect("solves");
    let x: Vec<f64> = cols.iter().map(|&j| sparse.x[j]).collect();
    assert!(rel(&by_blocks.x, &x) < 1e-9, "x {:.2e}", rel(&by_blocks.x, &x));
    let mut e = vec![0.0; k];
    for (c, v) in sparse.perturbation.iter().enumerate() {
        e[comps[c]] = *v;
    }
    assert!(
        rel(&by_blocks.perturbation, &e) < 1e-9,
        "E* {:.2e}",
        rel(&by_blocks.perturbation, &e)
    );
    let (a, b) = (
        by_blocks.covariance.as_ref().expect("covariance"),
        sparse.covariance.as_ref().expect("covariance"),
    );
    for i in 0..l {
        for j in 0..l {
            let d = (a.get(i, j) - b.get(cols[i], cols[j])).abs();
            assert!(
                d <= 1e-9 * (b.get(cols[i], cols[i]) * b.get(cols[j], cols[j])).sqrt(),
                "({i}, {j})"
            );
        }
    }
    // The bound, through the general entry point, likewise.
    let mixed_exact = shuffled(&exact.whole(), &cols, &comps);
    let mixed_truth: Vec<f64> = cols.iter().map(|&j| truth[j]).collect();
    let bound = auto.cramer_rao_bound(&mixed_exact, &mixed_truth).expect("bound");
    let reference = auto.cramer_rao_bound_coupled(&exact, &truth).expect("bound");
    for i in 0..l {
        let (u, v) = (bound.get(i, i), reference.get(cols[i], cols[i]));
        assert!((u - v).abs() <= 1e-9 * v, "{i}: {u} vs {v}");
    }
}

/// Few local unknowns, one group, or a dense `Q`: no statement by blocks;
/// asking for the block path then names the option.
#[test]
fn problems_without_a_statement_by_blocks_keep_their_path() {
    let auto = solver(Storage::Auto, LinearSolver::Auto);
    let (few, _, _) = problems::experiments(10, 0.3, 0.2, 1);
    assert_eq!(auto.storage_for(&few.whole()).expect("valid"), Storage::Sparse);
    let arx = problems::arx(300, 0.5, 0.3, 1);
    assert_eq!(auto.storage_for(&arx.noisy).expect("valid"), Storage::Sparse);
    let err = solver(Storage::Blocks, LinearSolver::Auto)
        .solve(&arx.noisy, &[0.0; 4])
        .expect_err("no statement by blocks");
    assert!(
        matches!(&err, CtlsError::InvalidOption { option: "storage", reason } if reason.contains("statement by blocks")),
        "{err}"
    );
}

/// `groups` groups of three points on `y = c_g + 2x`, noisy in `x` and `y`,
/// each group's three `y` sharing one more noise term (a common reading):
/// by blocks over `[c_g, a]`, and stated whole over `[c_0 … c_{G−1}, a]`.
/// The common term also enters the intercept's column (with half the
/// weight), so that the Frobenius Gram matrix `Σⱼ FⱼᵀFⱼ` is invertible: with
/// `y`'s alone its seven components would have six rows.
fn common_readings(groups: usize) -> (problems::Experiments, LinearCtls, Vec<f64>) {
    use ctls_core::faer::Mat;
    use ctls_core::{NoiseMatrix, StructureMatrix};
    let sigma2 = 0.05f64 * 0.05;
    let jitter = |k: usize| 0.05 * ((k as f64 * 12.9898).sin() * 43_758.545).fract();
    let (n, k) = (3 * groups, 7 * groups);
    let (mut blocks, mut h, mut z) = (Vec::new(), Mat::zeros(n, groups + 1), Vec::new());
    let mut f: Vec<Vec<(usize, usize, f64)>> = vec![Vec::new(); groups + 2];
    let mut start = Vec::new();
    for g in 0..groups {
        let c = (g as f64 * 0.7).sin();
        let x: Vec<f64> = (0..3).map(|i| 1.0 + 1.5 * i as f64 + jitter(7 * g + i)).collect();
        let y: Vec<f64> = (0..3)
            .map(|i| c + 2.0 * (1.0 + 1.5 * i as f64) + jitter(7 * g + 3 + i) + jitter(7 * g + 6))
            .collect();
        let hb = Mat::from_fn(3, 2, |i, j| if j == 0 { 1.0 } else { x[i] });
        let fx: Vec<_> = (0..3).map(|i| (i, i, -1.0)).collect();
        let fz: Vec<_> = (0..3).flat_map(|i| [(i, 3 + i, -1.0), (i, 6, -1.0)]).collect();
        let fc: Vec<_> = (0..3).map(|i| (i, 6, -0.5)).collect();
        let fb = vec![
            StructureMatrix::from_triplets(3, 7, fc.clone()).expect("in range"),
            StructureMatrix::from_triplets(3, 7, fx.clone()).expect("in range"),
            StructureMatrix::from_triplets(3, 7, fz.clone()).expect("in range"),
        ];
        blocks
            .push(LinearCtls::new(hb, y.clone(), fb, NoiseMatrix::Diagonal(vec![sigma2; 7])).expect("valid"));
        for i in 0..3 {
            h[(3 * g + i, g)] = 1.0;
            h[(3 * g + i, groups)] = x[i];
        }
        z.extend_from_slice(&y);
        f[g].extend(fc.iter().map(|&(i, c, v)| (3 * g + i, 7 * g + c, v)));
        f[groups].extend(fx.iter().map(|&(i, c, v)| (3 * g + i, 7 * g + c, v)));
        f[groups + 1].extend(fz.iter().map(|&(i, c, v)| (3 * g + i, 7 * g + c, v)));
        start.push(c + 0.1);
    }
    start.push(1.9);
    let f = f
        .into_iter()
        .map(|e| StructureMatrix::from_triplets(n, k, e).expect("in range"))
        .collect();
    let whole = LinearCtls::new(h, z, f, NoiseMatrix::Diagonal(vec![sigma2; k])).expect("valid");
    let layout = ParameterLayout::uniform(groups, 1, 1);
    (problems::Experiments { layout, blocks }, whole, start)
}

/// Under the paper's Frobenius weighting (`W = G⁻¹`, the sandwich
/// covariance) the blocks agree with the whole problem on the dense path.
#[test]
fn coupled_blocks_agree_with_the_dense_path_under_the_frobenius_weighting() {
    let (blocks, whole, start) = common_readings(6);
    let frobenius = |storage, linear_solver| {
        let mut o = SolverOptions::default();
        o.storage = storage;
        o.linear_solver = linear_solver;
        o.gradient_tolerance = 1e-12;
        o.weighting = ctls_core::Weighting::Frobenius;
        CtlsSolver::new(o).expect("valid options")
    };
    let by_blocks = frobenius(Storage::Auto, LinearSolver::Schur)
        .solve_coupled(&blocks, &start)
        .expect("solves");
    let dense = frobenius(Storage::Dense, LinearSolver::Auto)
        .solve(&whole, &start)
        .expect("solves");
    assert!(by_blocks.report.termination.converged(), "{:?}", by_blocks.report);
    assert!(
        rel(&by_blocks.x, &dense.x) < 1e-9,
        "x {:.2e}",
        rel(&by_blocks.x, &dense.x)
    );
    assert!((by_blocks.x[6] - 2.0).abs() < 0.1, "slope {}", by_blocks.x[6]);
    let (a, b) = (
        by_blocks.covariance.as_ref().expect("covariance"),
        dense.covariance.as_ref().expect("covariance"),
    );
    for i in 0..by_blocks.x.len() {
        for j in 0..by_blocks.x.len() {
            let d = (a.get(i, j) - b.get(i, j)).abs();
            assert!(d <= 1e-9 * (b.get(i, i) * b.get(j, j)).sqrt(), "({i}, {j})");
        }
    }
}
