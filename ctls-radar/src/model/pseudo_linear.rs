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

use ctls_core::{BlockProblem, HessianEntry, ParameterLayout, Row, RowWriter, SeparableProblem};

use super::frame::{Frame, PlanarUnknowns as Unknowns, Point2 as Point};
use crate::case::norm2;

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

    /// Target `p`'s DOA row.
    #[inline(always)]
    fn doa_row(&self, p: usize, x: &[f64], out: &mut impl RowSink) {
        let (ix, iy) = (self.unknowns.x(p), self.unknowns.y(p));
        let ia = self.unknowns.azimuth_bias(p);
        let (px, py) = (x[ix], x[iy]);
        let dth = self.azimuth_bias(x, p);
        // Values, gradients over (x, y, Δθ), Hessian entries (with Δθ only).
        let (r, b, gr, gb, hr, hb): (_, _, [f64; 3], [f64; 3], &[HessianEntry], &[HessianEntry]) =
            match self.form {
                DoaForm::Robust => {
                    let (s, c) = (self.frame.theta[p] - dth).sin_cos();
                    let r = s * px - c * py;
                    let b = -c * px - s * py;
                    (
                        r,
                        b,
                        [s, -c, b],
                        [-c, -s, -r],
                        &[(0, 2, -c), (1, 2, -s), (2, 2, -r)],
                        &[(0, 2, -s), (1, 2, c), (2, 2, -b)],
                    )
                }
                DoaForm::Tan => {
                    let th = self.frame.theta[p];
                    let (t, s2) = (th.tan(), 1.0 / th.cos().powi(2));
                    (
                        (t - dth * s2) * px - py,
                        -px * s2 * (1.0 - 2.0 * dth * t),
                        [t - dth * s2, -1.0, -px * s2],
                        [-s2 * (1.0 - 2.0 * dth * t), 0.0, 2.0 * px * s2 * t],
                        &[(0, 2, -s2)],
                        &[(0, 2, 2.0 * s2 * t)],
                    )
                }
            };
        match ia {
            Some(ia) => out.row::<3, 3, ANY>([ix, iy, ia], r, b, gr, gb, hr, hb),
            None => out.row::<2, 3, ANY>([ix, iy], r, b, gr, gb, &[], &[]),
        }
    }

    /// Target `p`'s unknowns and their values, loaded once for its rows.
    #[inline(always)]
    fn target(&self, p: usize, x: &[f64]) -> TargetVars {
        let (ix, iy) = (self.unknowns.x(p), self.unknowns.y(p));
        TargetVars {
            ix,
            iy,
            px: x[ix],
            py: x[iy],
            range: self.unknowns.auxiliary_range.then(|| {
                let ir = self.unknowns.range(p);
                (ir, x[ir])
            }),
        }
    }

    /// The range-sum row of the target `t` and transmitter `m`, which is at
    /// `q` with `‖q‖² = d2` and measured `u`.
    #[inline(always)]
    fn tdoa_row(
        &self,
        t: &TargetVars,
        m: usize,
        (q, u, d2): (Point, f64, f64),
        x: &[f64],
        out: &mut impl RowSink,
    ) {
        let (ix, iy, px, py) = (t.ix, t.iy, t.px, t.py);
        let id = self.unknowns.range_bias(m);
        let dl = id.map_or(0.0, |i| x[i]);
        let base = -2.0 * (q.x * px + q.y * py) + 2.0 * u * dl - dl * dl - (u * u - d2);
        if let Some((ir, rr)) = t.range {
            let (r, b) = (base + 2.0 * rr * (u - dl), 2.0 * (u - rr - dl));
            let gr = [-2.0 * q.x, -2.0 * q.y, 2.0 * (u - dl), 2.0 * (u - rr - dl)];
            let gb = [0.0, 0.0, -2.0, -2.0];
            match id {
                Some(id) => {
                    out.row::<4, 4, 3>([ix, iy, ir, id], r, b, gr, gb, &[(2, 3, -2.0), (3, 3, -2.0)], &[])
                }
                None => out.row::<3, 4, 3>([ix, iy, ir], r, b, gr, gb, &[], &[]),
            }
        } else {
            // R = ‖p‖ substituted: ∇R = n, ∇²R = (I − nnᵀ)/R.
            let rr = norm2(px, py);
            let (nx, ny) = (px / rr, py / rr);
            let (r, b) = (base + 2.0 * rr * (u - dl), 2.0 * (u - rr - dl));
            let k = 2.0 * (u - dl);
            let gr = [-2.0 * q.x + k * nx, -2.0 * q.y + k * ny, 2.0 * (u - rr - dl)];
            let gb = [-2.0 * nx, -2.0 * ny, -2.0];
            let (hxx, hxy, hyy) = ((1.0 - nx * nx) / rr, -nx * ny / rr, (1.0 - ny * ny) / rr);
            let hb = [(0, 0, -2.0 * hxx), (0, 1, -2.0 * hxy), (1, 1, -2.0 * hyy)];
            let hr = [
                (0, 0, k * hxx),
                (0, 1, k * hxy),
                (1, 1, k * hyy),
                (0, 2, -2.0 * nx),
                (1, 2, -2.0 * ny),
                (2, 2, -2.0),
            ];
            match id {
                Some(id) => out.row::<3, 3, 2>([ix, iy, id], r, b, gr, gb, &hr, &hb),
                None => out.row::<2, 3, 2>([ix, iy], r, b, gr, gb, &hr[..3], &hb),
            }
        }
    }
}

/// A target's unknowns (position, auxiliary range) and their values.
struct TargetVars {
    ix: usize,
    iy: usize,
    px: f64,
    py: f64,
    /// `(index, value)` of the auxiliary range, when it is an unknown.
    range: Option<(usize, f64)>,
}

/// `L` of a row whose places are not declared.
const ANY: usize = usize::MAX;

/// One row as the model states it: its parameters, value, perturbation
/// coefficient, their gradients (the first `N` of `M` entries) and Hessian
/// entries.
pub(crate) struct RowTerms<'h, const N: usize, const M: usize> {
    vars: [usize; N],
    residual: f64,
    perturbation: f64,
    gr: [f64; M],
    gb: [f64; M],
    hr: &'h [HessianEntry],
    hb: &'h [HessianEntry],
}

/// Where the model's rows go: the solver's writer, or a stage that reads
/// their values and gradients (the dependent LS) without the writer.
pub(crate) trait RowSink {
    /// Takes a row whose first `L` parameters are the target's and the
    /// rest shared (`ANY`: not declared).
    fn take<const N: usize, const M: usize, const L: usize>(&mut self, row: RowTerms<'_, N, M>);

    /// [`take`](Self::take) of the row with these terms.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn row<const N: usize, const M: usize, const L: usize>(
        &mut self,
        vars: [usize; N],
        residual: f64,
        perturbation: f64,
        gr: [f64; M],
        gb: [f64; M],
        hr: &[HessianEntry],
        hb: &[HessianEntry],
    ) {
        self.take::<N, M, L>(RowTerms {
            vars,
            residual,
            perturbation,
            gr,
            gb,
            hr,
            hb,
        });
    }
}

impl RowSink for RowWriter<'_> {
    /// Pushes the row (the solver reads the Hessian entries only when it
    /// asks for them).
    #[inline(always)]
    fn take<const N: usize, const M: usize, const L: usize>(&mut self, t: RowTerms<'_, N, M>) {
        let row = Row {
            vars: t.vars,
            residual: t.residual,
            perturbation: t.perturbation,
            grad_residual: std::array::from_fn(|k| t.gr[k]),
            grad_perturbation: std::array::from_fn(|k| t.gb[k]),
        };
        if L == ANY {
            self.push(&row, t.hr, t.hb);
        } else {
            self.push_local_first::<N, L>(&row, t.hr, t.hb);
        }
    }
}

/// The rows' parameters, values, perturbation coefficients and residual
/// gradients, handed to `f` with their equation.
struct Reader<F> {
    next: usize,
    f: F,
}

impl<F: FnMut(usize, &[usize], f64, f64, &[f64])> RowSink for Reader<F> {
    #[inline(always)]
    fn take<const N: usize, const M: usize, const L: usize>(&mut self, t: RowTerms<'_, N, M>) {
        (self.f)(self.next, &t.vars, t.residual, t.perturbation, &t.gr[..N.min(M)]);
        self.next += 1;
    }
}

impl PseudoLinear<'_> {
    /// Calls `f(equation, parameters, r, b, ∇r)` for every row at `x`, in
    /// equation order: the rows the solver is given, read without it.
    pub(crate) fn for_each_gradient_row(&self, x: &[f64], f: impl FnMut(usize, &[usize], f64, f64, &[f64])) {
        let mut reader = Reader { next: 0, f };
        for p in 0..self.frame.targets() {
            self.target_rows(p, x, &mut reader);
        }
    }

    /// Target `p`'s rows: the azimuth (if kept), then the range sums.
    #[inline(always)]
    fn target_rows(&self, p: usize, x: &[f64], out: &mut impl RowSink) {
        if self.unknowns.doa_rows {
            self.doa_row(p, x, out);
        }
        let t = self.target(p, x);
        let (q, d2) = (&self.frame.q, &self.frame.d2);
        for (m, ((&q, &u), &d2)) in q.iter().zip(self.frame.u(p)).zip(d2).enumerate() {
            self.tdoa_row(&t, m, (q, u, d2), x, out);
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

    fn evaluate_row(&self, row: usize, x: &[f64], out: &mut RowWriter<'_>) {
        match self.locate_row(row) {
            (p, None) => self.doa_row(p, x, out),
            (p, Some(m)) => {
                let measured = (self.frame.q[m], self.frame.u(p)[m], self.frame.d2[m]);
                self.tdoa_row(&self.target(p, x), m, measured, x, out)
            }
        }
    }

    fn blocks(&self) -> Option<&dyn BlockProblem> {
        Some(self)
    }
}

impl BlockProblem for PseudoLinear<'_> {
    fn block_rows(&self, p: usize) -> std::ops::Range<usize> {
        let n = self.rows_per_target();
        p * n..(p + 1) * n
    }

    /// A target's rows: the azimuth (if kept), then the range sums.
    fn evaluate_block(&self, p: usize, x: &[f64], out: &mut RowWriter<'_>) {
        self.target_rows(p, x, out);
    }
}
