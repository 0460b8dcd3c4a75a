//! The exact nonlinear measurement model (the seed paper's eqs. 2–3) as a
//! separable problem with constant perturbation coefficients: its CTLS
//! cost is the negative log-likelihood `Σ (z − h(X))² / σ²`.
//!
//! ```text
//! θ_p  = atan2(y_p, x_p) + Δθ_p + ε_p
//! u_mp = ‖r_p − q_m‖ + ‖r_p‖ + δ_m + e_mp
//! ```
//!
//! The residual is `z − h(X)` (the azimuth one wrapped to `(−π, π]`) and
//! `b = −1`, so the optimal perturbation is the residual itself: the
//! estimated noise.

use ctls_core::{BlockProblem, ParameterLayout, Row, RowWriter, SeparableProblem};

use crate::geometry::{Frame, Point, norm2, wrap_angle};
use crate::state::Unknowns;

/// The exact measurement model of one case.
#[derive(Debug, Clone)]
pub(crate) struct Exact<'a> {
    frame: &'a Frame,
    pub unknowns: Unknowns,
    layout: ParameterLayout,
}

impl<'a> Exact<'a> {
    pub fn new(frame: &'a Frame, unknowns: Unknowns) -> Self {
        debug_assert!(!unknowns.auxiliary_range);
        let layout = unknowns.layout();
        Self {
            frame,
            unknowns,
            layout,
        }
    }

    /// The azimuth rows are left out with `unknowns.doa_rows` off (the
    /// range-sum-only model, without azimuth biases).
    fn rows_per_target(&self) -> usize {
        self.frame.transmitters() + usize::from(self.unknowns.doa_rows)
    }

    /// Eq. 2 at `r_p = (px, py)`: residual, gradient in `(x, y)` and the
    /// entries `(xx, yy, xy)` of the residual's Hessian (the bias enters
    /// with coefficient −1).
    #[inline(always)]
    fn doa_terms(&self, p: usize, px: f64, py: f64, dth: f64) -> RowTerms {
        // One division per row: the rest multiply by 1/r².
        let inv_r2 = 1.0 / (px * px + py * py);
        let inv_r4 = inv_r2 * inv_r2;
        // −∇²atan2(y, x).
        RowTerms {
            residual: wrap_angle(self.frame.theta[p] - py.atan2(px) - dth),
            grad: [py * inv_r2, -px * inv_r2],
            hess: [
                -2.0 * px * py * inv_r4,
                2.0 * px * py * inv_r4,
                (px * px - py * py) * inv_r4,
            ],
        }
    }

    /// Eq. 3 for transmitter `m`, with `‖r_p‖` and its reciprocal given
    /// (a block computes them once).
    #[inline(always)]
    fn tdoa_terms(q: Point, u: f64, at: &TargetPoint, dl: f64) -> RowTerms {
        let (px, py) = (at.x, at.y);
        let (ax, ay) = (px - q.x, py - q.y);
        let rho = norm2(ax, ay);
        // Two divisions per row (one for ‖r_p‖, shared by the target's
        // rows): the rest multiply by the reciprocals.
        let inv_rho = 1.0 / rho;
        let (q3, r3) = (inv_rho * inv_rho * inv_rho, at.inv_r3);
        RowTerms {
            residual: u - rho - at.r - dl,
            grad: [-ax * inv_rho - px * at.inv_r, -ay * inv_rho - py * at.inv_r],
            hess: [
                -(ay * ay * q3 + py * py * r3),
                -(ax * ax * q3 + px * px * r3),
                ax * ay * q3 + px * py * r3,
            ],
        }
    }

    /// Target `p`'s azimuth row (eq. 2).
    #[inline(always)]
    fn push_doa(&self, p: usize, px: f64, py: f64, x: &[f64], out: &mut RowWriter<'_>) {
        let (ix, iy) = (self.unknowns.x(p), self.unknowns.y(p));
        let ia = self.unknowns.azimuth_bias(p);
        let t = self.doa_terms(p, px, py, ia.map_or(0.0, |i| x[i]));
        match ia {
            Some(ia) => push_row::<3, false>(out, [ix, iy, ia], &t),
            None => push_row::<2, false>(out, [ix, iy], &t),
        }
    }

    /// A range sum (eq. 3) of the target at `at` (unknowns `ix`, `iy`):
    /// transmitter at `q`, measured `u`, the range bias (if any)
    /// parameter `id`.
    #[inline(always)]
    fn push_tdoa(
        (ix, iy): (usize, usize),
        at: &TargetPoint,
        (q, u): (Point, f64),
        id: Option<usize>,
        x: &[f64],
        out: &mut RowWriter<'_>,
    ) {
        let t = Self::tdoa_terms(q, u, at, id.map_or(0.0, |i| x[i]));
        match id {
            Some(id) => push_row::<3, true>(out, [ix, iy, id], &t),
            None => push_row::<2, true>(out, [ix, iy], &t),
        }
    }
}

/// A target's receiver-relative position with `‖r_p‖`, `1/‖r_p‖` and
/// `1/‖r_p‖³`, computed once for all its rows.
struct TargetPoint {
    x: f64,
    y: f64,
    r: f64,
    inv_r: f64,
    inv_r3: f64,
}

impl TargetPoint {
    fn new(x: f64, y: f64) -> Self {
        let r = norm2(x, y);
        let inv_r = 1.0 / r;
        Self {
            x,
            y,
            r,
            inv_r,
            inv_r3: inv_r * inv_r * inv_r,
        }
    }
}

/// One exact-model row in the target's position: residual, gradient and
/// the residual Hessian's `(xx, yy, xy)`.
struct RowTerms {
    residual: f64,
    grad: [f64; 2],
    hess: [f64; 3],
}

/// Pushes `t` as a row over `vars` = `(x, y)` or `(x, y, bias)`
/// (the bias entering with coefficient −1); `SHARED_BIAS`: the bias, if
/// any, is a shared unknown (a range bias), so the row's places are
/// declared. The derivatives go with every row (the solver reads only
/// those it asks for): fixed entries let the row's sums unroll.
#[inline(always)]
fn push_row<const N: usize, const SHARED_BIAS: bool>(
    out: &mut RowWriter<'_>,
    vars: [usize; N],
    t: &RowTerms,
) {
    let mut grad = [0.0; N];
    grad[0] = t.grad[0];
    grad[1] = t.grad[1];
    if N == 3 {
        grad[N - 1] = -1.0;
    }
    let row = Row {
        vars,
        residual: t.residual,
        perturbation: -1.0,
        grad_residual: grad,
        grad_perturbation: [0.0; N],
    };
    let hess = [(0, 0, t.hess[0]), (1, 1, t.hess[1]), (0, 1, t.hess[2])];
    if SHARED_BIAS {
        out.push_local_first::<N, 2>(&row, &hess, &[]);
    } else {
        out.push(&row, &hess, &[]);
    }
}

impl SeparableProblem for Exact<'_> {
    fn layout(&self) -> &ParameterLayout {
        &self.layout
    }

    fn equations(&self) -> usize {
        self.frame.targets() * self.rows_per_target()
    }

    fn noise_variance(&self, row: usize) -> f64 {
        if self.unknowns.doa_rows && row.is_multiple_of(self.rows_per_target()) {
            self.frame.var_theta
        } else {
            self.frame.var_u
        }
    }

    fn evaluate_row(&self, row: usize, x: &[f64], out: &mut RowWriter<'_>) {
        let (p, j) = (row / self.rows_per_target(), row % self.rows_per_target());
        let (ix, iy) = (self.unknowns.x(p), self.unknowns.y(p));
        let (px, py) = (x[ix], x[iy]);
        if self.unknowns.doa_rows && j == 0 {
            self.push_doa(p, px, py, x, out);
        } else {
            let m = j - usize::from(self.unknowns.doa_rows);
            let measured = (self.frame.q[m], self.frame.u(p)[m]);
            let id = self.unknowns.range_bias(m);
            Self::push_tdoa((ix, iy), &TargetPoint::new(px, py), measured, id, x, out);
        }
    }

    fn blocks(&self) -> Option<&dyn BlockProblem> {
        Some(self)
    }
}

impl BlockProblem for Exact<'_> {
    fn block_rows(&self, p: usize) -> std::ops::Range<usize> {
        let n = self.rows_per_target();
        p * n..(p + 1) * n
    }

    /// A target's rows: the azimuth (if kept), then one range sum per
    /// transmitter, with `‖r_p‖` computed once.
    fn evaluate_block(&self, p: usize, x: &[f64], out: &mut RowWriter<'_>) {
        let (ix, iy) = (self.unknowns.x(p), self.unknowns.y(p));
        let at = TargetPoint::new(x[ix], x[iy]);
        if self.unknowns.doa_rows {
            self.push_doa(p, at.x, at.y, x, out);
        }
        // The range biases are consecutive parameters.
        let first_bias = self.unknowns.range_bias(0);
        for (m, (&q, &u)) in self.frame.q.iter().zip(self.frame.u(p)).enumerate() {
            Self::push_tdoa((ix, iy), &at, (q, u), first_bias.map(|i| i + m), x, out);
        }
    }
}
