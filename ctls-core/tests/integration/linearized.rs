//! The linearisation of a separable problem: its rows against the inner
//! problem's, and its solve against the normal equations formed directly.

use crate::common::*;
use ctls_core::faer::Mat;
use ctls_core::faer::linalg::solvers::Solve;
use ctls_core::{
    CtlsSolver, LinearWeights, Linearized, Order, RowRecords, SeparableProblem, SolverOptions, Termination,
    Weighting,
};

fn eval<P: SeparableProblem>(p: &P, row: usize, x: &[f64], order: Order) -> (f64, f64, Vec<usize>, Vec<f64>) {
    let mut rows = RowRecords::default();
    rows.record(p, x, order).expect("states its rows");
    let r = rows.get(row);
    (r.residual, r.perturbation, r.vars.to_vec(), r.grad_r.to_vec())
}

#[test]
fn rows_are_the_first_order_expansion_at_the_point() {
    let mut rng = rng(11);
    let problem = RandomRows::random(&mut rng, 4, 2, 2, 5);
    let l = problem.layout().len();
    let x0: Vec<f64> = (0..l).map(|_| 0.3 * normal(&mut rng)).collect();
    let x: Vec<f64> = (0..l).map(|_| 0.3 * normal(&mut rng)).collect();
    let lin =
        Linearized::new(&problem, &x0, LinearWeights::Ctls(Weighting::MaximumLikelihood)).expect("valid");
    for row in 0..problem.equations() {
        let (r0, b0, vars, g0) = eval(&problem, row, &x0, Order::Gradient);
        let expected = r0
            + vars
                .iter()
                .zip(&g0)
                .map(|(&v, g)| g * (x[v] - x0[v]))
                .sum::<f64>();
        // Values only asked for: the residual away from x₀ still needs ∇r.
        for order in [Order::Value, Order::Gradient, Order::Hessian] {
            let (r, b, lv, lg) = eval(&lin, row, &x, order);
            assert!(
                (r - expected).abs() <= 1e-13 * (1.0 + expected.abs()),
                "row {row}: {r} vs {expected}"
            );
            // b frozen at its value at x₀.
            assert_eq!(b.to_bits(), b0.to_bits(), "b = {b} vs {b0}");
            assert_eq!(lv, vars);
            if order >= Order::Gradient {
                assert!(lg.iter().zip(&g0).all(|(a, b)| (a - b).abs() <= 1e-15 * b.abs()));
            }
        }
        // The row keeps b(x₀) and the inner variance: weight 1/(w b(x₀)²).
        assert_eq!(
            lin.noise_variance(row).to_bits(),
            problem.noise_variance(row).to_bits()
        );
    }
    // Unit weights: b = −1 and variance 1, every row weighted 1.
    let unit = Linearized::new(&problem, &x0, LinearWeights::Unit).expect("valid");
    for row in 0..problem.equations() {
        let (_, b, _, _) = eval(&unit, row, &x, Order::Gradient);
        assert_eq!(
            (b.to_bits(), unit.noise_variance(row).to_bits()),
            ((-1.0f64).to_bits(), 1.0f64.to_bits())
        );
    }
}

#[test]
fn one_step_solves_the_weighted_normal_equations() {
    let mut rng = rng(12);
    let problem = RandomRows::random(&mut rng, 5, 2, 3, 6);
    let l = problem.layout().len();
    let x0: Vec<f64> = (0..l).map(|_| 0.2 * normal(&mut rng)).collect();
    let lin =
        Linearized::new(&problem, &x0, LinearWeights::Ctls(Weighting::MaximumLikelihood)).expect("valid");
    let solver = CtlsSolver::new({
        let mut o = SolverOptions::default();
        o.covariance = false;
        o
    })
    .expect("valid options");
    let solution = solver.solve_separable(&lin, &x0).expect("solves");
    assert_eq!(solution.report.termination, Termination::LinearSolve);
    // (JᵀWJ) d = −JᵀW r at x₀, formed densely.
    let (mut a, mut rhs) = (Mat::<f64>::zeros(l, l), Mat::<f64>::zeros(l, 1));
    for row in 0..problem.equations() {
        let (r, _, vars, g) = eval(&problem, row, &x0, Order::Gradient);
        let (_, b0, _, _) = eval(&problem, row, &x0, Order::Value);
        let w = 1.0 / (lin.noise_variance(row) * b0 * b0);
        for (j, &vj) in vars.iter().enumerate() {
            rhs[(vj, 0)] -= w * g[j] * r;
            for (k, &vk) in vars.iter().enumerate() {
                a[(vj, vk)] += w * g[j] * g[k];
            }
        }
    }
    let d = a
        .llt(ctls_core::faer::Side::Lower)
        .expect("positive definite")
        .solve(&rhs);
    for i in 0..l {
        let expected = x0[i] + d[(i, 0)];
        assert!(
            (solution.x[i] - expected).abs() <= 1e-10 * (1.0 + expected.abs()),
            "x[{i}] = {} vs {expected}",
            solution.x[i]
        );
    }
}
