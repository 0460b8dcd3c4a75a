//! Finite-difference checks of the analytic gradient and Hessian.

use faer::Mat;

use crate::error::{CtlsError, Result, check_finite, check_len};
use crate::noise::Weighting;
use crate::problem::CtlsProblem;
use crate::row::{HessianEntry, Order};
use crate::separable::{SeparableProblem, record_row, validate_rows};
use crate::solver::objective::Objective;
use crate::solver::system::DenseSystem;
use crate::solver::{Curvature, Use, dense_objective, separable_objective};
use crate::writer::{RecordedRow, RowRecords, RowWriter, Sink};

/// Agreement of the analytic derivatives of the CTLS cost with central
/// finite differences at one point.
///
/// Errors are normwise relative: `‖analytic − fd‖_max / ‖fd‖_max`. The
/// gradient is differenced from the cost, the Hessian from the analytic
/// gradient, by central differences at `hⱼ` and `hⱼ/2` combined by
/// Richardson extrapolation (truncation error `O(h⁴)`), with
/// `hⱼ = rel · max(|xⱼ|, 1/dⱼ)`, `dⱼ` the Gauss–Newton column norm (so
/// `1/dⱼ` is about one standard deviation of unknown `j`). Because the best
/// step depends on the problem (rounding in a cost with cancelling terms
/// favours large steps, sharp curvature small ones), the check runs at
/// `rel`, `10·rel` and `rel/10` and reports the best agreement for the
/// gradient and for the Hessian; `rel = 1e-4` is a good centre. A wrong
/// term disagrees at every step.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct DerivativeCheck {
    /// The cost at the point.
    pub cost: f64,
    /// The analytic gradient.
    pub gradient: Vec<f64>,
    /// The central-difference gradient.
    pub fd_gradient: Vec<f64>,
    /// The analytic Hessian.
    pub hessian: Mat<f64>,
    /// The central-difference Hessian (symmetrised).
    pub fd_hessian: Mat<f64>,
    /// `‖g − g_fd‖_max / ‖g_fd‖_max`.
    pub gradient_error: f64,
    /// `‖H − H_fd‖_max / ‖H_fd‖_max`.
    pub hessian_error: f64,
}

/// Checks the derivatives of a general problem's CTLS cost at `x` (on the
/// dense path). A problem that states `B` sparsely is first checked for
/// agreement of [`perturbation_values`](CtlsProblem::perturbation_values)
/// with [`perturbation_map`](CtlsProblem::perturbation_map): a
/// disagreement is [`CtlsError::InvalidStructure`] naming the entry.
pub fn check_derivatives<P: CtlsProblem + ?Sized>(
    problem: &P,
    x: &[f64],
    weighting: Weighting,
    relative_step: f64,
) -> Result<DerivativeCheck> {
    check_len("point", problem.dimensions().parameters, x.len())?;
    check_finite("point", x)?;
    check_pattern(problem, x)?;
    let mut obj = dense_objective(problem, weighting, Use::Evaluate)?;
    run(&mut obj, x, relative_step)
}

/// Checks the derivatives of a separable problem's CTLS cost at `x`.
pub fn check_separable_derivatives<P: SeparableProblem + ?Sized>(
    problem: &P,
    x: &[f64],
    weighting: Weighting,
    relative_step: f64,
) -> Result<DerivativeCheck> {
    check_len("point", problem.layout().len(), x.len())?;
    check_finite("point", x)?;
    validate_rows(problem, x)?;
    let mut obj = separable_objective::<P, DenseSystem>(problem, weighting, Use::Evaluate)?;
    run(&mut obj, x, relative_step)
}

/// The sparse statement of `B` at `x` against the dense one.
fn check_pattern<P: CtlsProblem + ?Sized>(problem: &P, x: &[f64]) -> Result<()> {
    let Some(pattern) = problem.perturbation_pattern() else {
        return Ok(());
    };
    let d = problem.dimensions();
    let mut dense = Mat::<f64>::zeros(d.equations, d.noise);
    problem.perturbation_map(x, dense.as_mut());
    let mut values = vec![0.0; pattern.len()];
    problem.perturbation_values(x, &mut values);
    let mut sparse = Mat::<f64>::zeros(d.equations, d.noise);
    for (&(i, k), v) in pattern.iter().zip(&values) {
        if i >= d.equations || k >= d.noise {
            return Err(CtlsError::InvalidStructure {
                reason: format!(
                    "perturbation pattern position ({i}, {k}) is outside B ({} × {})",
                    d.equations, d.noise
                ),
            });
        }
        sparse[(i, k)] += v;
    }
    let scale = max_abs((0..d.equations * d.noise).map(|q| dense[(q % d.equations, q / d.equations)]));
    for k in 0..d.noise {
        for i in 0..d.equations {
            let (a, b) = (dense[(i, k)], sparse[(i, k)]);
            if (a - b).abs() > 1e-12 * scale.max(f64::MIN_POSITIVE) || !(a - b).is_finite() {
                return Err(CtlsError::InvalidStructure {
                    reason: format!(
                        "B({i}, {k}) is {a} by perturbation_map but {b} by perturbation_pattern and perturbation_values"
                    ),
                });
            }
        }
    }
    Ok(())
}

fn max_abs(v: impl Iterator<Item = f64>) -> f64 {
    v.fold(0.0, |m, a| m.max(a.abs()))
}

fn run<O: Objective<System = DenseSystem>>(obj: &mut O, x: &[f64], rel: f64) -> Result<DerivativeCheck> {
    check_finite("point", x)?;
    if !(rel.is_finite() && rel > 0.0) {
        return Err(CtlsError::InvalidOption {
            option: "relative_step",
            reason: "must be finite and positive",
        });
    }
    let n = x.len();
    let bad = |reason| CtlsError::BadStart { reason };
    let mut g = vec![0.0; n];
    let mut gn = vec![0.0; n];
    let mut sys = DenseSystem::new(n);
    let cost = obj
        .linearize(x, Curvature::Newton, &mut g, &mut sys, &mut gn)
        .map_err(bad)?;
    let hessian = sys.matrix();
    let sd: Vec<f64> = gn
        .iter()
        .map(|&v| if v > 0.0 { 1.0 / v.sqrt() } else { 1.0 })
        .collect();
    // Rounding favours large steps, curvature small ones: try several and
    // keep, for the gradient and the Hessian separately, the best agreement.
    // (A cost of huge dynamic range, e.g. the tan-form DOA rows under the
    // Frobenius weighting, leaves cost differences rounding-dominated at
    // the default step: the error then falls as the step grows.)
    let mut best: Option<DerivativeCheck> = None;
    for factor in [1.0, 10.0, 0.1, 100.0] {
        let h: Vec<f64> = (0..n).map(|j| factor * rel * x[j].abs().max(sd[j])).collect();
        let (fd_gradient, fd_hessian) = differences(obj, x, &h, &mut gn).map_err(bad)?;
        let gradient_error = max_abs(g.iter().zip(&fd_gradient).map(|(a, b)| a - b))
            / max_abs(fd_gradient.iter().copied()).max(f64::MIN_POSITIVE);
        let hessian_error = max_abs((0..n * n).map(|k| hessian[(k % n, k / n)] - fd_hessian[(k % n, k / n)]))
            / max_abs((0..n * n).map(|k| fd_hessian[(k % n, k / n)])).max(f64::MIN_POSITIVE);
        match &mut best {
            None => {
                best = Some(DerivativeCheck {
                    cost,
                    gradient: g.clone(),
                    fd_gradient,
                    hessian: hessian.clone(),
                    fd_hessian,
                    gradient_error,
                    hessian_error,
                })
            }
            Some(b) => {
                if gradient_error < b.gradient_error {
                    b.gradient_error = gradient_error;
                    b.fd_gradient = fd_gradient;
                }
                if hessian_error < b.hessian_error {
                    b.hessian_error = hessian_error;
                    b.fd_hessian = fd_hessian;
                }
            }
        }
    }
    best.ok_or(CtlsError::NonFinite {
        what: "derivative check",
    })
}

/// Richardson-extrapolated central differences at steps `h` and `h/2`:
/// `(4 D(h/2) − D(h)) / 3` cancels the `O(h²)` truncation term.
fn differences<O: Objective<System = DenseSystem>>(
    obj: &mut O,
    x: &[f64],
    h: &[f64],
    gn: &mut [f64],
) -> std::result::Result<(Vec<f64>, Mat<f64>), crate::Breakdown> {
    let n = x.len();
    let mut fd_gradient = vec![0.0; n];
    let mut fd_hessian = Mat::<f64>::zeros(n, n);
    let mut xp = x.to_vec();
    let (mut gp, mut gm) = (vec![0.0; n], vec![0.0; n]);
    let mut scratch = DenseSystem::new(n);
    for j in 0..n {
        for (weight, hj) in [(-1.0 / 3.0, h[j]), (4.0 / 3.0, 0.5 * h[j])] {
            xp[j] = x[j] + hj;
            let fp = obj.cost(&xp)?;
            obj.linearize(&xp, Curvature::GaussNewton, &mut gp, &mut scratch, gn)?;
            xp[j] = x[j] - hj;
            let fm = obj.cost(&xp)?;
            obj.linearize(&xp, Curvature::GaussNewton, &mut gm, &mut scratch, gn)?;
            xp[j] = x[j];
            fd_gradient[j] += weight * (fp - fm) / (2.0 * hj);
            for i in 0..n {
                fd_hessian[(i, j)] += weight * (gp[i] - gm[i]) / (2.0 * hj);
            }
        }
    }
    let sym = Mat::from_fn(n, n, |i, j| 0.5 * (fd_hessian[(i, j)] + fd_hessian[(j, i)]));
    Ok((fd_gradient, sym))
}

/// Agreement of a separable problem's block evaluation
/// ([`BlockProblem::evaluate_block`](crate::BlockProblem::evaluate_block)) with its row evaluation
/// ([`SeparableProblem::evaluate_row`]) at one point.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct BlockRowCheck {
    /// The largest difference between the two over every residual,
    /// perturbation coefficient and their first and second derivatives,
    /// relative to the larger of the two magnitudes (0 where both are 0).
    pub max_relative_difference: f64,
    /// The equation where it occurs (`None` if the paths agree exactly).
    pub worst_equation: Option<usize>,
}

/// Compares the block and row evaluations of `problem` at `x`, to second
/// order: a problem that states its rows both ways should agree to
/// rounding (the radar models agree exactly).
///
/// Errors if the problem has no block evaluation, if its blocks' rows do
/// not cover the equations in order, or if a block pushes another number
/// of rows than it declared.
pub fn check_block_rows<P: SeparableProblem + ?Sized>(problem: &P, x: &[f64]) -> Result<BlockRowCheck> {
    let layout = problem.layout();
    check_len("point", layout.len(), x.len())?;
    check_finite("point", x)?;
    let invalid = |reason: String| CtlsError::InvalidLayout { reason };
    let Some(blocks) = problem.blocks() else {
        return Err(invalid("the problem evaluates rows one at a time only".into()));
    };
    let mut worst = BlockRowCheck {
        max_relative_difference: 0.0,
        worst_equation: None,
    };
    let mut note = |a: f64, b: f64, row: usize| {
        let scale = a.abs().max(b.abs());
        // Exact agreement is the expectation, so it is tested exactly.
        #[allow(clippy::float_cmp)]
        let same = a == b;
        let d = if same {
            0.0
        } else if scale > 0.0 && scale.is_finite() {
            (a - b).abs() / scale
        } else {
            f64::INFINITY
        };
        if d > worst.max_relative_difference {
            worst.max_relative_difference = d;
            worst.worst_equation = Some(row);
        }
    };
    let mut next = 0;
    let (mut recorded, mut row) = (RowRecords::default(), RowRecords::default());
    for b in 0..layout.blocks() {
        let rows = blocks.block_rows(b);
        if rows.start != next || rows.end < rows.start || rows.end > problem.equations() {
            return Err(invalid(format!(
                "block {b}'s rows {rows:?} do not follow on from equation {next}"
            )));
        }
        next = rows.end;
        recorded.clear();
        let mut record = |_: usize, row: &RecordedRow<'_>| recorded.push(row);
        let mut out = RowWriter::new(Order::Hessian, rows.start, rows.len(), Sink::Visit(&mut record));
        blocks.evaluate_block(b, x, &mut out);
        out.finish()
            .map_err(|_| invalid(format!("block {b} did not push its {} rows", rows.len())))?;
        for (k, i) in rows.enumerate() {
            row.clear();
            record_row(problem, i, x, Order::Hessian, &mut row)?;
            compare_row(&recorded.get(k), &row.get(0), i, &mut note);
        }
    }
    if next != problem.equations() {
        return Err(invalid(format!(
            "the blocks' rows end at equation {next} of {}",
            problem.equations()
        )));
    }
    Ok(worst)
}

/// Notes every value and derivative of the two statements of row `i`,
/// matched by parameter.
fn compare_row(rec: &RecordedRow<'_>, p: &RecordedRow<'_>, i: usize, note: &mut impl FnMut(f64, f64, usize)) {
    note(rec.residual, p.residual, i);
    note(rec.perturbation, p.perturbation, i);
    let mut all: Vec<usize> = rec.vars.iter().chain(p.vars).copied().collect();
    all.sort_unstable();
    all.dedup();
    let at = |vars: &[usize], v: usize| vars.iter().position(|&u| u == v);
    let hess = |list: &[HessianEntry], j: Option<usize>, k: Option<usize>| match (j, k) {
        (Some(j), Some(k)) => list
            .iter()
            .filter(|e| (e.0.max(e.1), e.0.min(e.1)) == (j.max(k), j.min(k)))
            .map(|e| e.2)
            .sum::<f64>(),
        _ => 0.0,
    };
    for (jj, &vj) in all.iter().enumerate() {
        let (bj, rj) = (at(rec.vars, vj), at(p.vars, vj));
        note(
            bj.map_or(0.0, |q| rec.grad_r[q]),
            rj.map_or(0.0, |q| p.grad_r[q]),
            i,
        );
        note(
            bj.map_or(0.0, |q| rec.grad_b[q]),
            rj.map_or(0.0, |q| p.grad_b[q]),
            i,
        );
        for &vk in &all[..=jj] {
            let (bk, rk) = (at(rec.vars, vk), at(p.vars, vk));
            note(hess(rec.hess_r, bj, bk), hess(p.hess_r, rj, rk), i);
            note(hess(rec.hess_b, bj, bk), hess(p.hess_b, rj, rk), i);
        }
    }
}
