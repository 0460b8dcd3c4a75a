//! Finite-difference checks of the analytic gradient and Hessian.

use faer::Mat;

use crate::error::{CtlsError, Result, check_finite, check_len};
use crate::noise::Weighting;
use crate::problem::CtlsProblem;
use crate::separable::{SeparableProblem, validate_rows};
use crate::solver::objective::Objective;
use crate::solver::system::DenseSystem;
use crate::solver::{Curvature, dense_objective, separable_objective};

/// Agreement of the analytic derivatives of the CTLS cost with central
/// finite differences at one point.
///
/// Errors are normwise relative: `‖analytic − fd‖_max / ‖fd‖_max`. The
/// gradient is differenced from the cost, the Hessian from the analytic
/// gradient, by central differences at `hⱼ` and `hⱼ/2` combined by
/// Richardson extrapolation (truncation error `O(h⁴)`), with
/// `hⱼ = rel · max(|xⱼ|, 1/dⱼ)`, `dⱼ` the Gauss–Newton column norm (so
/// `1/dⱼ` is about one standard deviation of unknown `j`). `rel = 1e-4`
/// balances truncation (`~1e-16`) against rounding (`~ε/rel ≈ 1e-12`).
#[derive(Debug, Clone)]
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

/// Checks the derivatives of a general problem's CTLS cost at `x`.
pub fn check_derivatives<P: CtlsProblem + ?Sized>(
    problem: &P,
    x: &[f64],
    weighting: Weighting,
    relative_step: f64,
) -> Result<DerivativeCheck> {
    check_len("point", problem.dimensions().parameters, x.len())?;
    let mut obj = dense_objective(problem, weighting, false)?;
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
    let mut obj = separable_objective::<P, DenseSystem>(problem, weighting, false)?;
    run(&mut obj, x, relative_step)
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
    let hessian = sys.matrix().clone();
    let h: Vec<f64> = (0..n)
        .map(|j| {
            let sd = if gn[j] > 0.0 { 1.0 / gn[j].sqrt() } else { 1.0 };
            rel * x[j].abs().max(sd)
        })
        .collect();
    let mut fd_gradient = vec![0.0; n];
    let mut fd_hessian = Mat::<f64>::zeros(n, n);
    let mut xp = x.to_vec();
    let (mut gp, mut gm) = (vec![0.0; n], vec![0.0; n]);
    let mut scratch = DenseSystem::new(n);
    let mut column = vec![0.0; n];
    for j in 0..n {
        // Richardson extrapolation of central differences at h and h/2:
        // (4 D(h/2) − D(h)) / 3 cancels the O(h²) truncation term.
        for (weight, hj) in [(-1.0 / 3.0, h[j]), (4.0 / 3.0, 0.5 * h[j])] {
            xp[j] = x[j] + hj;
            let fp = obj.cost(&xp).map_err(bad)?;
            obj.linearize(&xp, Curvature::GaussNewton, &mut gp, &mut scratch, &mut gn)
                .map_err(bad)?;
            xp[j] = x[j] - hj;
            let fm = obj.cost(&xp).map_err(bad)?;
            obj.linearize(&xp, Curvature::GaussNewton, &mut gm, &mut scratch, &mut gn)
                .map_err(bad)?;
            xp[j] = x[j];
            fd_gradient[j] += weight * (fp - fm) / (2.0 * hj);
            for i in 0..n {
                column[i] = (gp[i] - gm[i]) / (2.0 * hj);
                fd_hessian[(i, j)] += weight * column[i];
            }
        }
    }
    let fd_hessian = Mat::from_fn(n, n, |i, j| 0.5 * (fd_hessian[(i, j)] + fd_hessian[(j, i)]));
    let gradient_error = max_abs(g.iter().zip(&fd_gradient).map(|(a, b)| a - b))
        / max_abs(fd_gradient.iter().copied()).max(f64::MIN_POSITIVE);
    let hessian_error = max_abs((0..n * n).map(|k| hessian[(k % n, k / n)] - fd_hessian[(k % n, k / n)]))
        / max_abs((0..n * n).map(|k| fd_hessian[(k % n, k / n)])).max(f64::MIN_POSITIVE);
    Ok(DerivativeCheck {
        cost,
        gradient: g,
        fd_gradient,
        hessian,
        fd_hessian,
        gradient_error,
        hessian_error,
    })
}
