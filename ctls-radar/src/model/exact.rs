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

use ctls_core::{Order, ParameterLayout, RowJet, SeparableProblem};

use crate::geometry::{Frame, norm2, wrap_angle};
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

    fn doa_row(&self, p: usize, x: &[f64], jet: &mut RowJet) {
        let (ix, iy) = (self.unknowns.x(p), self.unknowns.y(p));
        let ia = self.unknowns.azimuth_bias(p);
        let (px, py) = (x[ix], x[iy]);
        let dth = ia.map_or(0.0, |i| x[i]);
        match ia {
            Some(ia) => jet.set_vars(&[ix, iy, ia]),
            None => jet.set_vars(&[ix, iy]),
        }
        jet.residual = wrap_angle(self.frame.theta[p] - py.atan2(px) - dth);
        jet.perturbation = -1.0;
        // One division per row: the rest multiply by 1/r².
        let inv_r2 = 1.0 / (px * px + py * py);
        if jet.order() >= Order::Gradient {
            let g = jet.grad_residual();
            g[0] = py * inv_r2;
            g[1] = -px * inv_r2;
            if ia.is_some() {
                g[2] = -1.0;
            }
        }
        if jet.order() >= Order::Hessian {
            // −∇²atan2(y, x).
            let inv_r4 = inv_r2 * inv_r2;
            jet.add_hess_residual(0, 0, -2.0 * px * py * inv_r4);
            jet.add_hess_residual(1, 1, 2.0 * px * py * inv_r4);
            jet.add_hess_residual(0, 1, (px * px - py * py) * inv_r4);
        }
    }

    fn tdoa_row(&self, p: usize, m: usize, x: &[f64], jet: &mut RowJet) {
        let (ix, iy) = (self.unknowns.x(p), self.unknowns.y(p));
        let id = self.unknowns.range_bias(m);
        let q = self.frame.q[m];
        let (px, py) = (x[ix], x[iy]);
        let dl = id.map_or(0.0, |i| x[i]);
        match id {
            Some(id) => jet.set_vars(&[ix, iy, id]),
            None => jet.set_vars(&[ix, iy]),
        }
        let (ax, ay) = (px - q.x, py - q.y);
        let rho = norm2(ax, ay);
        let rr = norm2(px, py);
        jet.residual = self.frame.u(p)[m] - rho - rr - dl;
        jet.perturbation = -1.0;
        if jet.order() >= Order::Gradient {
            // Two divisions per row: the rest multiply by the reciprocals.
            let (inv_rho, inv_rr) = (1.0 / rho, 1.0 / rr);
            let g = jet.grad_residual();
            g[0] = -ax * inv_rho - px * inv_rr;
            g[1] = -ay * inv_rho - py * inv_rr;
            if id.is_some() {
                g[2] = -1.0;
            }
            if jet.order() >= Order::Hessian {
                let (q3, r3) = (inv_rho * inv_rho * inv_rho, inv_rr * inv_rr * inv_rr);
                jet.add_hess_residual(0, 0, -(ay * ay * q3 + py * py * r3));
                jet.add_hess_residual(1, 1, -(ax * ax * q3 + px * px * r3));
                jet.add_hess_residual(0, 1, ax * ay * q3 + px * py * r3);
            }
        }
    }
}

impl SeparableProblem for Exact<'_> {
    fn layout(&self) -> &ParameterLayout {
        &self.layout
    }

    fn equations(&self) -> usize {
        self.frame.targets() * self.rows_per_target()
    }

    fn max_row_vars(&self) -> usize {
        3
    }

    fn noise_variance(&self, row: usize) -> f64 {
        if self.unknowns.doa_rows && row.is_multiple_of(self.rows_per_target()) {
            self.frame.var_theta
        } else {
            self.frame.var_u
        }
    }

    fn evaluate_row(&self, row: usize, x: &[f64], jet: &mut RowJet) {
        let (p, j) = (row / self.rows_per_target(), row % self.rows_per_target());
        if !self.unknowns.doa_rows {
            self.tdoa_row(p, j, x, jet);
        } else if j == 0 {
            self.doa_row(p, x, jet);
        } else {
            self.tdoa_row(p, j - 1, x, jet);
        }
    }
}
