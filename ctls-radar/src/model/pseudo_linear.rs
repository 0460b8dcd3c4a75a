//! The pseudo-linear DOA/TDOA equations (the seed paper's eqs. 5–7) as a
//! separable CTLS problem.
//!
//! Receiver at the origin, target `p = (x, y)`, `R = ‖p‖`, transmitter
//! `q_m`, `d_m = ‖q_m‖`, measured range sum `u` and azimuth `θ`.
//!
//! TDOA row (eq. 5, without its stray `l`): squaring
//! `‖p − q_m‖ = u − R − δ_m − e` and using `‖p − q_m‖² = R² − 2q_mᵀp + d_m²`
//! gives, at the measured data,
//!
//! ```text
//! r = −2 q_mᵀp + 2uR + (2u − 2R − δ)δ − (u² − d_m²),   b = ∂r/∂e = 2(u − R − δ).
//! ```
//!
//! DOA row, robust form: `r = sin(θ − Δθ) x − cos(θ − Δθ) y`,
//! `b = −cos(θ − Δθ) x − sin(θ − Δθ) y ≈ −R`: exact in `Δθ`, bounded
//! everywhere. Paper form (eq. 6, first order in `Δθ`):
//! `r = (tan θ − Δθ sec²θ) x − y`, `b = −x sec²θ (1 − 2Δθ tan θ)`: singular
//! at `θ = ±π/2`.
//!
//! With `auxiliary_range` the unknown `R_p` is free (the paper's CTLS
//! step); without it `R_p = ‖p‖` is substituted (the dependency imposed
//! exactly — the alternative to the dependent LS of §3.2).

use ctls_core::{BlockRow, BlockRows, Order, ParameterLayout, RowJet, SeparableProblem};

use super::sink::{BlockSink, RowSink};
use crate::geometry::{Frame, norm2};
use crate::state::Unknowns;

/// Which form of the DOA equation the pseudo-linear model uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub enum DoaForm {
    /// `sin(θ − Δθ) x − cos(θ − Δθ) y = 0`: exact in the bias, no
    /// singularity. The default.
    #[default]
    Robust,
    /// The seed paper's eq. 6, `tan θ x − y − x Δθ / cos²θ = 0`: a
    /// first-order expansion in `Δθ`, singular at azimuth `±π/2`.
    Tan,
}

/// The pseudo-linear model of one case.
#[derive(Debug, Clone)]
pub(crate) struct PseudoLinear<'a> {
    frame: &'a Frame,
    pub unknowns: Unknowns,
    layout: ParameterLayout,
    form: DoaForm,
    /// `Gᵢᵢ` of each target's tan-form DOA row at the reference point the
    /// model was built with (the only entries that depend on the unknowns;
    /// empty for the robust form).
    tan_gram: Vec<f64>,
}

impl<'a> PseudoLinear<'a> {
    /// The model for `frame`, with the Frobenius Gram diagonal evaluated at
    /// `reference` (a parameter vector of this model).
    pub fn new(frame: &'a Frame, unknowns: Unknowns, form: DoaForm, reference: &[f64]) -> Self {
        let layout = unknowns.layout();
        let mut model = Self {
            frame,
            unknowns,
            layout,
            form,
            tan_gram: Vec::new(),
        };
        if form == DoaForm::Tan && model.unknowns.doa_rows {
            model.tan_gram = (0..frame.targets())
                .map(|p| model.gram_entry(p * model.rows_per_target(), reference))
                .collect();
        }
        model
    }

    pub fn rows_per_target(&self) -> usize {
        self.frame.transmitters() + usize::from(self.unknowns.doa_rows)
    }

    /// Target and row within it: `None` for the azimuth row, else the
    /// transmitter.
    fn locate_row(&self, row: usize) -> (usize, Option<usize>) {
        let (p, j) = (row / self.rows_per_target(), row % self.rows_per_target());
        match (self.unknowns.doa_rows, j) {
            (true, 0) => (p, None),
            (true, j) => (p, Some(j - 1)),
            (false, m) => (p, Some(m)),
        }
    }

    fn azimuth_bias(&self, x: &[f64], p: usize) -> f64 {
        self.unknowns.azimuth_bias(p).map_or(0.0, |i| x[i])
    }

    fn range_bias(&self, x: &[f64], m: usize) -> f64 {
        self.unknowns.range_bias(m).map_or(0.0, |i| x[i])
    }

    /// `Σⱼ Fⱼ(i, i)²` of row `i` at `x`: the squared sensitivities of the
    /// row's coefficients (and of `Z`) to its noise term.
    fn gram_entry(&self, row: usize, x: &[f64]) -> f64 {
        let (p, m) = self.locate_row(row);
        let Some(m) = m else {
            return match self.form {
                // ∂/∂ε of [sin φ, −cos φ]: unit length.
                DoaForm::Robust => 1.0,
                DoaForm::Tan => {
                    let th = self.frame.theta[p];
                    let (t, s2) = (th.tan(), 1.0 / th.cos().powi(2));
                    let dth = self.azimuth_bias(x, p);
                    let fx = s2 * (1.0 - 2.0 * dth * t);
                    let fa = 2.0 * x[self.unknowns.x(p)] * s2 * t;
                    let g = fx * fx
                        + if self.unknowns.azimuth_bias(p).is_some() {
                            fa * fa
                        } else {
                            0.0
                        };
                    if g.is_finite() { g } else { f64::MAX }
                }
            };
        };
        let u = self.frame.u(p)[m];
        // F for R (−2), for δ (−2, when present) and for Z (−2u).
        let fd = if self.unknowns.range_bias(m).is_some() {
            4.0
        } else {
            0.0
        };
        4.0 + fd + 4.0 * u * u
    }

    fn doa_row<S: RowSink>(&self, p: usize, x: &[f64], jet: &mut S) {
        let (ix, iy) = (self.unknowns.x(p), self.unknowns.y(p));
        let ia = self.unknowns.azimuth_bias(p);
        let (px, py) = (x[ix], x[iy]);
        let dth = self.azimuth_bias(x, p);
        match ia {
            Some(ia) => jet.vars(&[ix, iy, ia]),
            None => jet.vars(&[ix, iy]),
        }
        let order = jet.order();
        match self.form {
            DoaForm::Robust => {
                let (s, c) = (self.frame.theta[p] - dth).sin_cos();
                let r = s * px - c * py;
                let b = -c * px - s * py;
                jet.value(r, b);
                if order >= Order::Gradient {
                    jet.grad(0, s, -c);
                    jet.grad(1, -c, -s);
                    if ia.is_some() {
                        jet.grad(2, b, -r);
                    }
                }
                if order >= Order::Hessian && ia.is_some() {
                    jet.hess_residual(0, 2, -c);
                    jet.hess_residual(1, 2, -s);
                    jet.hess_residual(2, 2, -r);
                    jet.hess_perturbation(0, 2, -s);
                    jet.hess_perturbation(1, 2, c);
                    jet.hess_perturbation(2, 2, -b);
                }
            }
            DoaForm::Tan => {
                let th = self.frame.theta[p];
                let (t, s2) = (th.tan(), 1.0 / th.cos().powi(2));
                jet.value((t - dth * s2) * px - py, -px * s2 * (1.0 - 2.0 * dth * t));
                if order >= Order::Gradient {
                    jet.grad(0, t - dth * s2, -s2 * (1.0 - 2.0 * dth * t));
                    jet.grad(1, -1.0, 0.0);
                    if ia.is_some() {
                        jet.grad(2, -px * s2, 2.0 * px * s2 * t);
                    }
                }
                if order >= Order::Hessian && ia.is_some() {
                    jet.hess_residual(0, 2, -s2);
                    jet.hess_perturbation(0, 2, 2.0 * s2 * t);
                }
            }
        }
    }

    fn tdoa_row<S: RowSink>(&self, p: usize, m: usize, x: &[f64], jet: &mut S) {
        let (ix, iy) = (self.unknowns.x(p), self.unknowns.y(p));
        let id = self.unknowns.range_bias(m);
        let q = self.frame.q[m];
        let u = self.frame.u(p)[m];
        let (px, py) = (x[ix], x[iy]);
        let dl = self.range_bias(x, m);
        let base = -2.0 * (q.x * px + q.y * py) + 2.0 * u * dl - dl * dl - (u * u - self.frame.d2[m]);
        let order = jet.order();
        if self.unknowns.auxiliary_range {
            let ir = self.unknowns.range(p);
            let rr = x[ir];
            match id {
                Some(id) => jet.vars(&[ix, iy, ir, id]),
                None => jet.vars(&[ix, iy, ir]),
            }
            jet.value(base + 2.0 * rr * (u - dl), 2.0 * (u - rr - dl));
            if order >= Order::Gradient {
                jet.grad(0, -2.0 * q.x, 0.0);
                jet.grad(1, -2.0 * q.y, 0.0);
                jet.grad(2, 2.0 * (u - dl), -2.0);
                if id.is_some() {
                    jet.grad(3, 2.0 * (u - rr - dl), -2.0);
                }
            }
            if order >= Order::Hessian && id.is_some() {
                jet.hess_residual(2, 3, -2.0);
                jet.hess_residual(3, 3, -2.0);
            }
        } else {
            // R = ‖p‖ substituted: ∇R = n, ∇²R = (I − nnᵀ)/R.
            let rr = norm2(px, py);
            let (nx, ny) = (px / rr, py / rr);
            match id {
                Some(id) => jet.vars(&[ix, iy, id]),
                None => jet.vars(&[ix, iy]),
            }
            jet.value(base + 2.0 * rr * (u - dl), 2.0 * (u - rr - dl));
            if order >= Order::Gradient {
                let k = 2.0 * (u - dl);
                jet.grad(0, -2.0 * q.x + k * nx, -2.0 * nx);
                jet.grad(1, -2.0 * q.y + k * ny, -2.0 * ny);
                if id.is_some() {
                    jet.grad(2, 2.0 * (u - rr - dl), -2.0);
                }
            }
            if order >= Order::Hessian {
                let (hxx, hxy, hyy) = ((1.0 - nx * nx) / rr, -nx * ny / rr, (1.0 - ny * ny) / rr);
                let k = 2.0 * (u - dl);
                jet.hess_residual(0, 0, k * hxx);
                jet.hess_residual(0, 1, k * hxy);
                jet.hess_residual(1, 1, k * hyy);
                jet.hess_perturbation(0, 0, -2.0 * hxx);
                jet.hess_perturbation(0, 1, -2.0 * hxy);
                jet.hess_perturbation(1, 1, -2.0 * hyy);
                if id.is_some() {
                    jet.hess_residual(0, 2, -2.0 * nx);
                    jet.hess_residual(1, 2, -2.0 * ny);
                    jet.hess_residual(2, 2, -2.0);
                }
            }
        }
    }
}

impl SeparableProblem for PseudoLinear<'_> {
    fn layout(&self) -> &ParameterLayout {
        &self.layout
    }

    fn equations(&self) -> usize {
        self.frame.targets() * self.rows_per_target()
    }

    fn max_row_vars(&self) -> usize {
        4
    }

    fn noise_variance(&self, row: usize) -> f64 {
        match self.locate_row(row) {
            (_, None) => self.frame.var_theta,
            (_, Some(_)) => self.frame.var_u,
        }
    }

    fn frobenius_gram(&self, row: usize) -> Option<f64> {
        match (self.form, self.locate_row(row)) {
            (DoaForm::Tan, (p, None)) => Some(self.tan_gram[p]),
            // Independent of the unknowns: no reference point needed.
            _ => Some(self.gram_entry(row, &[])),
        }
    }

    fn evaluate_row(&self, row: usize, x: &[f64], jet: &mut RowJet) {
        match self.locate_row(row) {
            (p, None) => self.doa_row(p, x, jet),
            (p, Some(m)) => self.tdoa_row(p, m, x, jet),
        }
    }

    fn evaluates_blocks(&self) -> bool {
        true
    }

    fn block_rows(&self, p: usize) -> std::ops::Range<usize> {
        let n = self.rows_per_target();
        p * n..(p + 1) * n
    }

    /// A target's rows, the same statements as [`evaluate_row`]'s; the
    /// range sums with the auxiliary range (the CTLS step's and the LS
    /// start's rows) written out at their fixed size with the target's
    /// unknowns loaded once.
    fn evaluate_block(&self, p: usize, x: &[f64], rows: &mut BlockRows<'_>) {
        let order = rows.order();
        if self.unknowns.doa_rows {
            let mut row = BlockSink::new(order);
            self.doa_row(p, x, &mut row);
            row.push(rows);
        }
        if !self.unknowns.auxiliary_range {
            for m in 0..self.frame.transmitters() {
                let mut row = BlockSink::new(order);
                self.tdoa_row(p, m, x, &mut row);
                row.push(rows);
            }
            return;
        }
        let (ix, iy, ir) = (self.unknowns.x(p), self.unknowns.y(p), self.unknowns.range(p));
        let (px, py, rr) = (x[ix], x[iy], x[ir]);
        let hessian = order >= Order::Hessian;
        for (m, &u) in self.frame.u(p).iter().enumerate() {
            let q = self.frame.q[m];
            let id = self.unknowns.range_bias(m);
            let dl = id.map_or(0.0, |i| x[i]);
            // tdoa_row's expressions, term for term.
            let base = -2.0 * (q.x * px + q.y * py) + 2.0 * u * dl - dl * dl - (u * u - self.frame.d2[m]);
            let residual = base + 2.0 * rr * (u - dl);
            let perturbation = 2.0 * (u - rr - dl);
            let (gx, gy, gr) = (-2.0 * q.x, -2.0 * q.y, 2.0 * (u - dl));
            match id {
                Some(id) => {
                    let row = BlockRow {
                        vars: [ix, iy, ir, id],
                        residual,
                        perturbation,
                        grad_residual: [gx, gy, gr, 2.0 * (u - rr - dl)],
                        grad_perturbation: [0.0, 0.0, -2.0, -2.0],
                    };
                    let hess: &[_] = if hessian {
                        &[(2, 3, -2.0), (3, 3, -2.0)]
                    } else {
                        &[]
                    };
                    rows.push(&row, hess, &[]);
                }
                None => {
                    let row = BlockRow {
                        vars: [ix, iy, ir],
                        residual,
                        perturbation,
                        grad_residual: [gx, gy, gr],
                        grad_perturbation: [0.0, 0.0, -2.0],
                    };
                    rows.push(&row, &[], &[]);
                }
            }
        }
    }
}
