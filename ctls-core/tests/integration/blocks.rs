//! Rows stated a block at a time against the same rows stated one at a
//! time: the same numbers to the bit, and broken block statements reported.

use crate::common::{self, *};
use ctls_core::{
    BlockProblem, Breakdown, CtlsError, LinearSolver, ParameterLayout, RowWriter, SeparableProblem,
    Weighting, check_block_rows,
};
use proptest::prelude::*;

/// How a block statement of [`RandomRows`] may be broken.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Fault {
    None,
    /// Block 1 pushes one row too few.
    MissingRow,
    /// Row 0 of block 1 claims a parameter of block 0.
    ForeignParameter,
    /// Row 0 of block 1 has one gradient entry off by 1e-6 relative.
    WrongGradient,
}

/// [`RandomRows`] with its rows also stated a block at a time
/// (`rows_per_block` rows per block, in order).
struct Blocked<'a> {
    rows: &'a RandomRows,
    rows_per_block: usize,
    fault: Fault,
}

impl SeparableProblem for Blocked<'_> {
    fn layout(&self) -> &ParameterLayout {
        self.rows.layout()
    }
    fn equations(&self) -> usize {
        self.rows.equations()
    }
    fn noise_variance(&self, row: usize) -> f64 {
        self.rows.noise_variance(row)
    }
    fn frobenius_gram(&self, row: usize) -> Option<f64> {
        self.rows.frobenius_gram(row)
    }
    fn evaluate_row(&self, row: usize, x: &[f64], out: &mut RowWriter<'_>) {
        self.rows.evaluate_row(row, x, out)
    }
    fn blocks(&self) -> Option<&dyn BlockProblem> {
        Some(self)
    }
}

impl BlockProblem for Blocked<'_> {
    fn block_rows(&self, b: usize) -> std::ops::Range<usize> {
        b * self.rows_per_block..(b + 1) * self.rows_per_block
    }
    fn evaluate_block(&self, b: usize, x: &[f64], out: &mut RowWriter<'_>) {
        for i in self.block_rows(b) {
            let first_of_block_1 = b == 1 && i == self.rows_per_block;
            if self.fault == Fault::MissingRow && first_of_block_1 {
                continue;
            }
            let row = &self.rows.rows[i];
            let mut v = row.values(x, out.order());
            let mut vars = row.vars.clone();
            if first_of_block_1 {
                match self.fault {
                    Fault::ForeignParameter => vars[0] = 0,
                    Fault::WrongGradient => v.grad_r[0] *= 1.0 + 1e-6,
                    _ => {}
                }
            }
            push(out, &vars, &v);
        }
    }
}

/// Both statements give the same solve, bit for bit: iterates, cost,
/// report and covariance (the block path sums every term in the row path's
/// order), with either linear solver and either weighting.
///
/// A case where both statements fail alike (an error, no covariance)
/// compares less, so those are counted: the random problems are built
/// solvable, and more than 5 % of such comparisons fails the test.
#[test]
fn block_rows_solve_exactly_as_single_rows() {
    const CASES: u32 = 48;
    let skipped = std::cell::Cell::new(0usize);
    let mut runner = proptest::test_runner::TestRunner::new(common::proptest_config(CASES));
    let strategy = (
        any::<u64>(),
        2usize..6,
        1usize..4,
        0usize..4,
        any::<bool>(),
        any::<bool>(),
    );
    let outcome = runner.run(&strategy, |(seed, blocks, bs, shared, frobenius, schur)| {
        let mut r = rng(seed);
        let rows_per_block = bs + shared + 2;
        let p = RandomRows::random(&mut r, blocks, bs, shared, rows_per_block);
        let blocked = Blocked {
            rows: &p,
            rows_per_block,
            fault: Fault::None,
        };
        let x0: Vec<f64> = (0..p.layout.len()).map(|_| 0.3 * normal(&mut r)).collect();
        let check = check_block_rows(&blocked, &x0).expect("valid statement");
        prop_assert!(check.worst_equation.is_none(), "{check:?}");
        let w = if frobenius {
            Weighting::Frobenius
        } else {
            Weighting::MaximumLikelihood
        };
        let ls = if schur {
            LinearSolver::Schur
        } else {
            LinearSolver::Dense
        };
        let (a, b) = (
            solver(ls, w).solve_separable(&p, &x0),
            solver(ls, w).solve_separable(&blocked, &x0),
        );
        prop_assert_eq!(a.is_ok(), b.is_ok());
        let (Ok(a), Ok(b)) = (a, b) else {
            skipped.set(skipped.get() + 1);
            return Ok(());
        };
        prop_assert_eq!(&a.x, &b.x);
        prop_assert_eq!(a.cost.to_bits(), b.cost.to_bits());
        prop_assert_eq!(a.report.iterations, b.report.iterations);
        prop_assert_eq!(a.report.termination, b.report.termination);
        match (&a.covariance, &b.covariance) {
            (Ok(ca), Ok(cb)) => prop_assert_eq!(ca.to_dense(), cb.to_dense()),
            (ca, cb) => {
                prop_assert_eq!(ca.is_ok(), cb.is_ok());
                skipped.set(skipped.get() + 1);
            }
        }
        // The solve's covariance (its information assembled with the last
        // linearisation when that was expected to be the last) is the one a
        // separate information pass at the solution gives.
        let separate = solver(ls, w).covariance_separable(&blocked, &b.x);
        match (&b.covariance, &separate) {
            (Ok(cb), Ok(cs)) => prop_assert_eq!(cb.to_dense(), cs.to_dense()),
            (cb, cs) => {
                prop_assert_eq!(cb.is_ok(), cs.is_ok());
                skipped.set(skipped.get() + 1);
            }
        }
        Ok(())
    });
    outcome.unwrap_or_else(|e| panic!("{e}"));
    let skipped = skipped.get();
    eprintln!("block_rows_solve_exactly_as_single_rows: {skipped} comparisons skipped over {CASES} cases");
    assert!(
        skipped * 20 <= CASES as usize,
        "{skipped} of {CASES} cases compared less"
    );
}

/// A linearisation of a problem with a block statement is stated by blocks
/// too (its rows frozen as they are pushed): the same one-step solve, bit
/// for bit, as the linearisation of the same rows one at a time.
#[test]
fn linearized_block_rows_solve_exactly_as_single_rows() {
    for seed in 0..24 {
        let mut r = rng(1000 + seed);
        let rows_per_block = 6;
        let p = RandomRows::random(&mut r, 4, 2, 3, rows_per_block);
        let blocked = Blocked {
            rows: &p,
            rows_per_block,
            fault: Fault::None,
        };
        let x0: Vec<f64> = (0..p.layout.len()).map(|_| 0.3 * normal(&mut r)).collect();
        let weights = ctls_core::LinearWeights::Ctls(Weighting::MaximumLikelihood);
        let (a, b) = (
            ctls_core::Linearized::new(&p, &x0, weights).expect("finite"),
            ctls_core::Linearized::new(&blocked, &x0, weights).expect("finite"),
        );
        assert!(b.blocks().is_some() && a.blocks().is_none());
        // Away from x₀ too, where the frozen rows' residuals move.
        let x1: Vec<f64> = x0.iter().map(|v| v + 0.1 * normal(&mut r)).collect();
        for x in [&x0, &x1] {
            assert!(check_block_rows(&b, x).expect("valid").worst_equation.is_none());
        }
        for ls in [LinearSolver::Schur, LinearSolver::Dense] {
            let (sa, sb) = (
                solver(ls, Weighting::MaximumLikelihood).solve_separable(&a, &x0),
                solver(ls, Weighting::MaximumLikelihood).solve_separable(&b, &x0),
            );
            let (Ok(sa), Ok(sb)) = (sa, sb) else {
                panic!("seed {seed}: a linear problem with positive weights solves");
            };
            assert_eq!(sa.x, sb.x, "seed {seed}");
            assert_eq!(sa.cost.to_bits(), sb.cost.to_bits(), "seed {seed}");
        }
    }
}

/// Three blocks of two, two shared unknowns, five rows per block.
fn small() -> (RandomRows, usize, Vec<f64>) {
    let mut r = rng(7);
    let p = RandomRows::random(&mut r, 3, 2, 2, 5);
    let x0: Vec<f64> = (0..p.layout.len()).map(|_| 0.3 * normal(&mut r)).collect();
    (p, 5, x0)
}

/// A block that pushes too few rows, or a row claiming another block's
/// parameter, is an invalid row of the problem's statement, named.
#[test]
fn broken_block_statements_are_reported() {
    for fault in [Fault::MissingRow, Fault::ForeignParameter] {
        let (p, rows_per_block, x0) = small();
        let blocked = Blocked {
            rows: &p,
            rows_per_block,
            fault,
        };
        for ls in [LinearSolver::Schur, LinearSolver::Dense] {
            // The missing row is noticed where the block ends.
            let expected = if fault == Fault::MissingRow { 9 } else { 5 };
            match solver(ls, Weighting::MaximumLikelihood).solve_separable(&blocked, &x0) {
                Err(CtlsError::InvalidLayout { reason }) => {
                    let named = Breakdown::InvalidRow { equation: expected }.to_string();
                    assert_eq!(reason, named, "{fault:?}");
                }
                other => panic!("{fault:?}: expected an invalid row, got {other:?}"),
            }
        }
    }
    let (p, rows_per_block, x0) = small();
    let missing = Blocked {
        rows: &p,
        rows_per_block,
        fault: Fault::MissingRow,
    };
    assert!(matches!(
        check_block_rows(&missing, &x0),
        Err(CtlsError::InvalidLayout { .. })
    ));
    // A problem without a block statement has nothing to check.
    assert!(matches!(
        check_block_rows(&p, &x0),
        Err(CtlsError::InvalidLayout { .. })
    ));
}

/// The checker finds a block statement that differs from the row one, and
/// where.
#[test]
fn the_checker_finds_a_wrong_derivative() {
    let (p, rows_per_block, x0) = small();
    let wrong = Blocked {
        rows: &p,
        rows_per_block,
        fault: Fault::WrongGradient,
    };
    let check = check_block_rows(&wrong, &x0).expect("valid statement");
    assert_eq!(check.worst_equation, Some(rows_per_block));
    assert!(
        (check.max_relative_difference - 1e-6).abs() < 1e-9,
        "{}",
        check.max_relative_difference
    );
}

/// How [`Declared`] states its rows.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Declaration {
    /// `push`: the solver finds where each parameter lives.
    Plain,
    /// `push_local_first::<3, 2>`: two of the block's, then a shared one.
    LocalFirst,
    /// `push` with the block's two unknowns swapped.
    SwappedPlain,
    /// `push_local_first::<3, 2>` with the block's two unknowns swapped
    /// (not the block's first ones in order).
    Swapped,
    /// `push_local_first::<3, 3>`, though the last parameter is shared.
    Wrong,
}

/// Rows `a x_{b,0}² + c x_{b,1} + x_s − z` over blocks of two unknowns
/// and two shared ones (`s` alternating), a block at a time.
struct Declared {
    layout: ParameterLayout,
    a: Vec<f64>,
    c: Vec<f64>,
    z: Vec<f64>,
    rows_per_block: usize,
    how: Declaration,
}

impl Declared {
    fn row(&self, i: usize, x: &[f64]) -> ctls_core::Row<3> {
        let b = i / self.rows_per_block;
        let (i0, i1, is) = (2 * b, 2 * b + 1, self.layout.shared_start() + i % 2);
        let (a, c) = (self.a[i], self.c[i]);
        ctls_core::Row {
            vars: [i0, i1, is],
            residual: a * x[i0] * x[i0] + c * x[i1] + x[is] - self.z[i],
            perturbation: -1.0,
            grad_residual: [2.0 * a * x[i0], c, 1.0],
            grad_perturbation: [0.0; 3],
        }
    }
}

impl SeparableProblem for Declared {
    fn layout(&self) -> &ParameterLayout {
        &self.layout
    }
    fn equations(&self) -> usize {
        self.z.len()
    }
    fn noise_variance(&self, _row: usize) -> f64 {
        0.01
    }
    fn evaluate_row(&self, row: usize, x: &[f64], out: &mut RowWriter<'_>) {
        out.push(&self.row(row, x), &[(0, 0, 2.0 * self.a[row])], &[]);
    }
    fn blocks(&self) -> Option<&dyn BlockProblem> {
        Some(self)
    }
}

impl BlockProblem for Declared {
    fn block_rows(&self, b: usize) -> std::ops::Range<usize> {
        b * self.rows_per_block..(b + 1) * self.rows_per_block
    }
    fn evaluate_block(&self, b: usize, x: &[f64], out: &mut RowWriter<'_>) {
        for i in self.block_rows(b) {
            let row = self.row(i, x);
            let hess = [(0, 0, 2.0 * self.a[i])];
            match self.how {
                Declaration::Plain => out.push(&row, &hess, &[]),
                Declaration::LocalFirst => out.push_local_first::<3, 2>(&row, &hess, &[]),
                Declaration::SwappedPlain | Declaration::Swapped => {
                    let swapped = ctls_core::Row {
                        vars: [row.vars[1], row.vars[0], row.vars[2]],
                        grad_residual: [row.grad_residual[1], row.grad_residual[0], row.grad_residual[2]],
                        ..row
                    };
                    let hess = [(1, 1, hess[0].2)];
                    if self.how == Declaration::Swapped {
                        out.push_local_first::<3, 2>(&swapped, &hess, &[]);
                    } else {
                        out.push(&swapped, &hess, &[]);
                    }
                }
                Declaration::Wrong => out.push_local_first::<3, 3>(&row, &hess, &[]),
            }
        }
    }
}

/// Rows with their places declared solve to the same bits as the same
/// rows pushed plainly; a wrong declaration is an invalid row, named.
#[test]
fn declared_places_solve_exactly_as_undeclared_ones() {
    for seed in 0..12 {
        let mut r = rng(2000 + seed);
        let (blocks, rows_per_block) = (3 + (seed as usize % 3), 5);
        let n = blocks * rows_per_block;
        let z: Vec<f64> = (0..n).map(|_| 2.0 + 0.3 * normal(&mut r)).collect();
        let stated = |how| Declared {
            layout: ParameterLayout::uniform(blocks, 2, 2),
            a: (0..n)
                .map(|i| 1.0 + 0.3 * ((i % rows_per_block) as f64).powi(2))
                .collect(),
            c: (0..n).map(|i| 1.0 + 0.1 * i as f64).collect(),
            z: z.clone(),
            rows_per_block,
            how,
        };
        let (plain, wrong) = (stated(Declaration::Plain), stated(Declaration::Wrong));
        let x0: Vec<f64> = (0..plain.layout.len())
            .map(|_| 1.0 + 0.2 * normal(&mut r))
            .collect();
        let s = solver(LinearSolver::Schur, Weighting::MaximumLikelihood);
        // (The order of a row's parameters is part of its statement: the
        // curvature's products are formed in that order.)
        for (undeclared, declared) in [
            (Declaration::Plain, Declaration::LocalFirst),
            (Declaration::SwappedPlain, Declaration::Swapped),
        ] {
            let a = s.solve_separable(&stated(undeclared), &x0).expect("solves");
            let b = s.solve_separable(&stated(declared), &x0).expect("solves");
            assert_eq!(a.x, b.x, "seed {seed} {declared:?}");
            assert_eq!(a.cost.to_bits(), b.cost.to_bits(), "seed {seed} {declared:?}");
            assert_eq!(
                a.report.iterations, b.report.iterations,
                "seed {seed} {declared:?}"
            );
            let (ca, cb) = (
                a.covariance.as_ref().expect("covariance"),
                b.covariance.as_ref().expect("covariance"),
            );
            for i in 0..plain.layout.len() {
                assert_eq!(
                    ca.get(i, i).to_bits(),
                    cb.get(i, i).to_bits(),
                    "seed {seed} {declared:?}"
                );
            }
        }
        match s.solve_separable(&wrong, &x0) {
            Err(CtlsError::InvalidLayout { reason }) => {
                assert_eq!(reason, Breakdown::InvalidRow { equation: 0 }.to_string());
            }
            other => panic!("seed {seed}: expected an invalid row, got {other:?}"),
        }
    }
}

/// An information matrix with an exact null direction (each block's
/// `x_{b,1}` against the two shared unknowns, when every `c` is 1) has no
/// covariance on either path (on the block path, whether its factorisation
/// or its condition test stops it: the bound that skips the estimate must
/// not let it through).
#[test]
fn a_singular_information_matrix_has_no_covariance_on_either_path() {
    let (blocks, rows_per_block) = (4, 5);
    let n = blocks * rows_per_block;
    let p = Declared {
        layout: ParameterLayout::uniform(blocks, 2, 2),
        a: (0..n)
            .map(|i| 1.0 + 0.3 * ((i % rows_per_block) as f64).powi(2))
            .collect(),
        c: vec![1.0; n],
        z: vec![2.0; n],
        rows_per_block,
        how: Declaration::LocalFirst,
    };
    let x: Vec<f64> = (0..p.layout.len()).map(|i| 1.0 + 0.1 * i as f64).collect();
    for ls in [LinearSolver::Schur, LinearSolver::Dense] {
        let c = solver(ls, Weighting::MaximumLikelihood).covariance_separable(&p, &x);
        assert!(
            matches!(
                c,
                Err(CtlsError::Covariance(ctls_core::CovarianceError::Singular))
            ),
            "{ls:?}: {c:?}"
        );
    }
}
