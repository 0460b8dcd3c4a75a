//! The exact measurement model of a case, in 2D or 3D, on the rows that
//! are present, each with its own variance.
//!
//! With `r = (x, y, z)` receiver-relative, `s = ‖(x, y)‖`, `R = ‖r‖`:
//!
//! ```text
//! θ_p  = atan2(y, x)  + Δθ + ε        (azimuth, eq. 2 of the paper)
//! φ_p  = atan2(z, s)  + Δφ + ε        (elevation)
//! a_p  = z + ε                        (measured altitude)
//! u_mp = ‖r − q_m‖ + R + δ_m + e      (range sum, eq. 3)
//! ```
//!
//! An exact altitude fixes `z` (two position unknowns); under a geodetic
//! frame it holds the target on the surface `h(r) = a` of constant
//! ellipsoid height instead, `z = ζ(x, y)`, and every row is differentiated
//! through `ζ` (docs/radar.md §10). Each residual is `measured − model`
//! (angles wrapped) with perturbation coefficient −1, so the CTLS cost is
//! the negative log-likelihood `Σ (z − h)²/σ²`. A planar target (every
//! target of a 2D case) has its rows evaluated in the plane.

use ctls_core::{BlockProblem, Order, ParameterLayout, Row, RowWriter, SeparableProblem};
use nalgebra::Vector3;

use super::unknowns::{Kind, RowSpec, SurfacePoint, Unknowns};
use crate::case::{Altitude, Case, Dimension, norm2, wrap_angle};

/// A row's residual, its gradient in `(x, y, z)` and the residual
/// Hessian's `(xx, yy, zz, xy, xz, yz)`; the bias, if any, enters with
/// coefficient −1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Terms {
    pub residual: f64,
    pub grad: [f64; 3],
    pub hess: [f64; 6],
}

impl Terms {
    /// The terms of `ρ(x, y, ζ(x, y))` in `(x, y)`, the chain rule through
    /// the surface: `∂_a = g_a + g_z ζ_a` and
    /// `∂_ab = v_aᵀ H v_b + g_z ζ_ab` with `v_a = e_a + ζ_a e_z`.
    fn on_surface(&self, s: &SurfacePoint) -> Self {
        let [gx, gy, gz] = self.grad;
        let [hxx, hyy, hzz, hxy, hxz, hyz] = self.hess;
        let [zx, zy] = s.grad;
        Self {
            residual: self.residual,
            grad: [gx + gz * zx, gy + gz * zy, 0.0],
            hess: [
                hxx + 2.0 * hxz * zx + hzz * zx * zx + gz * s.hess[0],
                hyy + 2.0 * hyz * zy + hzz * zy * zy + gz * s.hess[1],
                0.0,
                hxy + hxz * zy + hyz * zx + hzz * zx * zy + gz * s.hess[2],
                0.0,
                0.0,
            ],
        }
    }
}

/// A target's relative position with `‖r‖`, `1/‖r‖` and `1/‖r‖³`,
/// computed once for all its rows, and the surface that holds it.
pub(super) struct TargetAt {
    r: Vector3<f64>,
    big_r: f64,
    inv_r: f64,
    inv_r3: f64,
    surface: Option<SurfacePoint>,
}

impl TargetAt {
    #[inline]
    pub(super) fn new(r: &Vector3<f64>) -> Self {
        let big_r = r.norm();
        let inv_r = 1.0 / big_r;
        Self {
            r: *r,
            big_r,
            inv_r,
            inv_r3: inv_r * inv_r * inv_r,
            surface: None,
        }
    }

    /// Target `p` at `x`.
    #[inline]
    fn of(u: &Unknowns, p: usize, x: &[f64]) -> Self {
        match u.surface_in(p, x) {
            Some(s) => {
                let i = u.position_indices(p).start;
                Self::at_surface(&Vector3::new(x[i], x[i + 1], s.z), s)
            }
            None => Self::new(&u.position(p, x)),
        }
    }

    /// At `r` on the surface point `s`.
    pub(super) fn at_surface(r: &Vector3<f64>, s: SurfacePoint) -> Self {
        Self {
            surface: Some(s),
            ..Self::new(r)
        }
    }
}

/// The exact model of a case.
#[derive(Debug, Clone)]
pub(crate) struct Exact<'a> {
    case: &'a Case,
    pub unknowns: Unknowns,
    /// Transmitters relative to the receiver.
    pub(super) q: Vec<Vector3<f64>>,
    rows: Vec<RowSpec>,
    /// Target `p`'s rows are `block_rows[p]..block_rows[p + 1]`.
    block_rows: Vec<usize>,
    /// Per target: evaluated in the plane (a 2D case's target with two
    /// position unknowns).
    planar: Vec<bool>,
}

impl<'a> Exact<'a> {
    /// The estimator's model: spent angles left out.
    pub fn new(case: &'a Case) -> Self {
        Self::build(case, false)
    }

    /// The full model: every row present, every bias an unknown.
    pub fn with_spent_rows(case: &'a Case) -> Self {
        Self::build(case, true)
    }

    fn build(case: &'a Case, keep_spent: bool) -> Self {
        let unknowns = Unknowns::new(case, keep_spent);
        let rx = *case.receiver();
        // At most two angles, an altitude, M range sums and three priors
        // a target: one allocation.
        let mut rows = Vec::with_capacity(case.target_count() * (case.transmitter_count() + 6));
        let mut block_rows = Vec::with_capacity(case.target_count() + 1);
        for (p, t) in case.targets().iter().enumerate() {
            block_rows.push(rows.len());
            let kept = |kind| keep_spent || !unknowns.spent(p, kind);
            let s = t.sighting();
            if let Some(a) = s.azimuth.filter(|_| kept(Kind::Azimuth)) {
                rows.push(RowSpec {
                    kind: Kind::Azimuth,
                    value: wrap_angle(a.value),
                    variance: a.std * a.std,
                });
            }
            if let Some(e) = s.elevation.filter(|_| kept(Kind::Elevation)) {
                rows.push(RowSpec {
                    kind: Kind::Elevation,
                    value: e.value,
                    variance: e.std * e.std,
                });
            }
            if let Some(Altitude::Measured(a)) = t.altitude {
                rows.push(RowSpec {
                    kind: Kind::Altitude,
                    // On the ellipsoid the row compares heights, not z.
                    value: if case.surface().is_some() {
                        a.value
                    } else {
                        a.value - rx.z
                    },
                    variance: a.std * a.std,
                });
            }
            for (m, u) in s.bistatic_range.iter().enumerate() {
                if let Some(u) = u {
                    rows.push(RowSpec {
                        kind: Kind::Range(m),
                        value: u.value,
                        variance: u.std * u.std,
                    });
                }
            }
            if let Some(prior) = t.reference.and_then(|r| Some((r.position - rx, r.std?))) {
                for k in 0..unknowns.position_count(p) {
                    rows.push(RowSpec {
                        kind: Kind::Prior(k),
                        value: prior.0[k],
                        variance: prior.1 * prior.1,
                    });
                }
            }
            // An exact reference's rows without a bias unknown carry no
            // information.
            if unknowns.is_known(p) {
                let start = block_rows[p];
                let mut k = start;
                for i in start..rows.len() {
                    let bias = match rows[i].kind {
                        Kind::Azimuth => unknowns.azimuth_bias(p),
                        Kind::Elevation => unknowns.elevation_bias(p),
                        Kind::Range(m) => unknowns.range_bias(m),
                        Kind::Altitude | Kind::Prior(_) => None,
                    };
                    if bias.is_some() {
                        rows[k] = rows[i];
                        k += 1;
                    }
                }
                rows.truncate(k);
            }
        }
        block_rows.push(rows.len());
        let planar = (0..case.target_count())
            .map(|p| case.dimension() == Dimension::Two && unknowns.position_count(p) == 2)
            .collect();
        Self {
            planar,
            case,
            unknowns,
            q: case.transmitters().iter().map(|q| q - rx).collect(),
            rows,
            block_rows,
        }
    }

    /// Sets row `i`'s variance to `base`'s divided by `weights[i]` (the
    /// weighted LS of one IRLS step), in place: `self` is a clone of `base`.
    pub fn reweigh(&mut self, base: &Self, weights: &[f64]) {
        for ((row, b), w) in self.rows.iter_mut().zip(&base.rows).zip(weights) {
            row.variance = b.variance / *w;
        }
    }

    /// Every row's whitened residual `(measured − model)/σ` at `x`.
    pub fn whitened(&self, x: &[f64]) -> Vec<f64> {
        let mut out = Vec::with_capacity(self.rows.len());
        for p in 0..self.unknowns.targets() {
            let at = TargetAt::new(&self.unknowns.position(p, x));
            for spec in self.target_rows(p) {
                let b = self.bias_of(p, spec.kind).map_or(0.0, |i| x[i]);
                out.push(self.terms_at(spec, &at, b).residual / spec.variance.sqrt());
            }
        }
        out
    }

    /// `rows − unknowns`: the χ² degrees of freedom of the cost.
    pub fn degrees_of_freedom(&self) -> usize {
        self.rows.len().saturating_sub(self.unknowns.len())
    }

    /// The `k` sources of the largest misfit at `x`, by RMS whitened
    /// residual: each transmitter over its range sums, each target's
    /// angles, altitude and prior. Named as the contract names them, with
    /// the RMS in σ.
    pub fn worst_rows(&self, x: &[f64], k: usize) -> Vec<(String, f64)> {
        let e = self.whitened(x);
        let nm = self.q.len();
        // Per transmitter: Σe² and count; then each other row alone.
        let mut by_transmitter = vec![(0.0, 0usize); nm];
        let mut sources: Vec<(String, f64)> = Vec::new();
        for p in 0..self.unknowns.targets() {
            let start = self.row_start(p);
            for (j, spec) in self.target_rows(p).iter().enumerate() {
                let v = e[start + j];
                match spec.kind {
                    Kind::Range(m) => {
                        by_transmitter[m].0 += v * v;
                        by_transmitter[m].1 += 1;
                    }
                    Kind::Azimuth => sources.push((format!("targets[{p}].azimuth"), v.abs())),
                    Kind::Elevation => sources.push((format!("targets[{p}].elevation"), v.abs())),
                    Kind::Altitude => sources.push((format!("targets[{p}].altitude"), v.abs())),
                    Kind::Prior(c) => sources.push((format!("targets[{p}].known_position[{c}]"), v.abs())),
                }
            }
        }
        for (m, (sum, n)) in by_transmitter.into_iter().enumerate() {
            if n > 0 {
                sources.push((format!("transmitters[{m}]: range sums"), (sum / n as f64).sqrt()));
            }
        }
        sources.sort_by(|a, b| b.1.total_cmp(&a.1));
        sources.truncate(k);
        sources
    }

    pub fn case(&self) -> &Case {
        self.case
    }

    /// Transmitter `m` relative to the receiver.
    pub fn q(&self, m: usize) -> Vector3<f64> {
        self.q[m]
    }

    /// A measured altitude row's value as a receiver-relative `z`: exact in
    /// a local frame, the height less the receiver's under a geodetic one
    /// (a start's approximation: the ellipsoid curves away by `s²/2R`).
    pub fn altitude_as_z(&self, value: f64) -> f64 {
        match self.case.surface() {
            Some(_) => value - self.case.height_of(self.case.receiver()),
            None => value,
        }
    }

    /// The index of target `p`'s first row.
    pub fn row_start(&self, p: usize) -> usize {
        self.block_rows[p]
    }

    /// Target `p`'s rows.
    pub fn target_rows(&self, p: usize) -> &[RowSpec] {
        &self.rows[self.block_rows[p]..self.block_rows[p + 1]]
    }

    fn target_of(&self, row: usize) -> usize {
        self.block_rows.partition_point(|&s| s <= row) - 1
    }

    /// The bias unknown of a row, if any.
    pub fn bias_of(&self, p: usize, kind: Kind) -> Option<usize> {
        match kind {
            Kind::Azimuth => self.unknowns.azimuth_bias(p),
            Kind::Elevation => self.unknowns.elevation_bias(p),
            Kind::Altitude | Kind::Prior(_) => None,
            Kind::Range(m) => self.unknowns.range_bias(m),
        }
    }

    /// The row's residual alone at the relative position `r`, `‖r‖` given
    /// (the value of [`terms`](Self::terms)' residual, without the
    /// derivatives).
    #[inline]
    pub fn residual(&self, spec: &RowSpec, r: &Vector3<f64>, big_r: f64, bias: f64) -> f64 {
        match spec.kind {
            Kind::Range(m) => spec.value - (r - self.q[m]).norm() - big_r - bias,
            Kind::Azimuth => wrap_angle(spec.value - r.y.atan2(r.x) - bias),
            Kind::Elevation => wrap_angle(spec.value - r.z.atan2((r.x * r.x + r.y * r.y).sqrt()) - bias),
            Kind::Prior(k) => spec.value - r[k],
            Kind::Altitude => match self.case.surface() {
                None => spec.value - r.z,
                Some(_) => self.terms(spec, r, bias).residual,
            },
        }
    }

    /// The row's terms at the relative position `r` with bias `bias`.
    #[inline]
    pub fn terms(&self, spec: &RowSpec, r: &Vector3<f64>, bias: f64) -> Terms {
        self.terms_at(spec, &TargetAt::new(r), bias)
    }

    /// [`terms`](Self::terms) with the target's `‖r‖` and its powers
    /// computed once for all its rows; on a surface that holds the target,
    /// in `(x, y)` through it.
    #[inline]
    pub(super) fn terms_at(&self, spec: &RowSpec, at: &TargetAt, bias: f64) -> Terms {
        let t = self.space_terms(spec, at, bias);
        match &at.surface {
            Some(s) => t.on_surface(s),
            None => t,
        }
    }

    /// The row's terms in `(x, y, z)`.
    #[inline]
    fn space_terms(&self, spec: &RowSpec, at: &TargetAt, bias: f64) -> Terms {
        let r = &at.r;
        let (x, y, z) = (r.x, r.y, r.z);
        match spec.kind {
            Kind::Range(m) => {
                let a = r - self.q[m];
                let rho = a.norm();
                let iq = 1.0 / rho;
                let iq3 = iq * iq * iq;
                let (ir, ir3) = (at.inv_r, at.inv_r3);
                let g = a * iq + r * ir;
                // −∇²h = −(I/ρ − aaᵀ/ρ³) − (I/R − rrᵀ/R³).
                let d = iq + ir;
                let off = |i: usize, j: usize| a[i] * a[j] * iq3 + r[i] * r[j] * ir3;
                Terms {
                    residual: spec.value - rho - at.big_r - bias,
                    grad: [-g.x, -g.y, -g.z],
                    hess: [
                        off(0, 0) - d,
                        off(1, 1) - d,
                        off(2, 2) - d,
                        off(0, 1),
                        off(0, 2),
                        off(1, 2),
                    ],
                }
            }
            Kind::Azimuth => {
                let inv_s2 = 1.0 / (x * x + y * y);
                let inv_s4 = inv_s2 * inv_s2;
                Terms {
                    residual: wrap_angle(spec.value - y.atan2(x) - bias),
                    grad: [y * inv_s2, -x * inv_s2, 0.0],
                    hess: [
                        -2.0 * x * y * inv_s4,
                        2.0 * x * y * inv_s4,
                        0.0,
                        (x * x - y * y) * inv_s4,
                        0.0,
                        0.0,
                    ],
                }
            }
            Kind::Elevation => {
                let s2 = x * x + y * y;
                let s = s2.sqrt();
                let r2 = s2 + z * z;
                let (inv_r2, inv_s) = (1.0 / r2, 1.0 / s);
                let inv_r4 = inv_r2 * inv_r2;
                // φ = atan2(z, s): its derivatives in (s, z), then the chain
                // rule through s = ‖(x, y)‖.
                let f_s = -z * inv_r2;
                let f_ss = 2.0 * s * z * inv_r4;
                let f_sz = (z * z - s2) * inv_r4;
                let f_zz = -2.0 * s * z * inv_r4;
                let (cx, cy) = (x * inv_s, y * inv_s);
                let inv_s3 = inv_s * inv_s * inv_s;
                let hxx = f_ss * cx * cx + f_s * y * y * inv_s3;
                let hyy = f_ss * cy * cy + f_s * x * x * inv_s3;
                let hxy = f_ss * cx * cy - f_s * x * y * inv_s3;
                Terms {
                    residual: wrap_angle(spec.value - z.atan2(s) - bias),
                    grad: [-f_s * cx, -f_s * cy, -s * inv_r2],
                    hess: [-hxx, -hyy, -f_zz, -hxy, -f_sz * cx, -f_sz * cy],
                }
            }
            Kind::Altitude => match self.case.surface() {
                None => Terms {
                    residual: spec.value - z,
                    grad: [0.0, 0.0, -1.0],
                    hess: [0.0; 6],
                },
                Some(enu) => {
                    let (h, g, hh) = enu.height(&(r + self.case.receiver()));
                    Terms {
                        residual: spec.value - h,
                        grad: [-g.x, -g.y, -g.z],
                        hess: [
                            -hh[(0, 0)],
                            -hh[(1, 1)],
                            -hh[(2, 2)],
                            -hh[(0, 1)],
                            -hh[(0, 2)],
                            -hh[(1, 2)],
                        ],
                    }
                }
            },
            Kind::Prior(k) => {
                let mut grad = [0.0; 3];
                grad[k] = -1.0;
                Terms {
                    residual: spec.value - r[k],
                    grad,
                    hess: [0.0; 6],
                }
            }
        }
    }

    /// Pushes one row of target `p` at `x`.
    #[inline]
    fn push(&self, p: usize, spec: &RowSpec, at: &TargetAt, x: &[f64], out: &mut RowWriter<'_>) {
        let ip = self.unknowns.position_indices(p).start;
        let bias = self.bias_of(p, spec.kind);
        let t = self.terms_at(spec, at, bias.map_or(0.0, |i| x[i]));
        match (self.unknowns.position_count(p), bias) {
            (0, None) => {}
            (0, Some(b)) => push_row(out, [b], &t, true),
            (2, None) => push_row(out, [ip, ip + 1], &t, false),
            (2, Some(b)) => push_row(out, [ip, ip + 1, b], &t, true),
            (_, None) => push_row(out, [ip, ip + 1, ip + 2], &t, false),
            (_, Some(b)) => push_row(out, [ip, ip + 1, ip + 2, b], &t, true),
        }
    }
}

/// Pushes `t` as a row over the position unknowns and, if `with_bias`,
/// the bias as the last variable (coefficient −1).
#[inline(always)]
fn push_row<const N: usize>(out: &mut RowWriter<'_>, vars: [usize; N], t: &Terms, with_bias: bool) {
    let npos = N - usize::from(with_bias);
    let mut grad = [0.0; N];
    if out.order() >= Order::Gradient {
        grad[..npos].copy_from_slice(&t.grad[..npos]);
        if with_bias {
            grad[N - 1] = -1.0;
        }
    }
    let row = Row {
        vars,
        residual: t.residual,
        perturbation: -1.0,
        grad_residual: grad,
        grad_perturbation: [0.0; N],
    };
    let [xx, yy, zz, xy, xz, yz] = t.hess;
    let full = [
        (0, 0, xx),
        (1, 1, yy),
        (0, 1, xy),
        (2, 2, zz),
        (0, 2, xz),
        (1, 2, yz),
    ];
    let hess: &[_] = if out.order() < Order::Hessian || npos == 0 {
        &[]
    } else if npos == 2 {
        &full[..3]
    } else {
        &full
    };
    out.push(&row, hess, &[]);
}

impl SeparableProblem for Exact<'_> {
    fn layout(&self) -> &ParameterLayout {
        self.unknowns.layout()
    }

    fn equations(&self) -> usize {
        self.rows.len()
    }

    fn noise_variance(&self, row: usize) -> f64 {
        self.rows[row].variance
    }

    fn evaluate_row(&self, row: usize, x: &[f64], out: &mut RowWriter<'_>) {
        let p = self.target_of(row);
        if self.planar(p) {
            let i = self.unknowns.block_start(p);
            let at = PlanarPoint::new(x[i], x[i + 1]);
            self.push_planar(i, self.unknowns.azimuth_bias(p), &self.rows[row], &at, x, out);
            return;
        }
        let at = TargetAt::of(&self.unknowns, p, x);
        self.push(p, &self.rows[row], &at, x, out);
    }

    fn blocks(&self) -> Option<&dyn BlockProblem> {
        Some(self)
    }
}

impl BlockProblem for Exact<'_> {
    fn block_rows(&self, p: usize) -> std::ops::Range<usize> {
        self.block_rows[p]..self.block_rows[p + 1]
    }

    fn evaluate_block(&self, p: usize, x: &[f64], out: &mut RowWriter<'_>) {
        if self.planar(p) {
            let i = self.unknowns.block_start(p);
            let at = PlanarPoint::new(x[i], x[i + 1]);
            let azimuth = self.unknowns.azimuth_bias(p);
            for spec in self.target_rows(p) {
                self.push_planar(i, azimuth, spec, &at, x, out);
            }
            return;
        }
        let at = TargetAt::of(&self.unknowns, p, x);
        for spec in self.target_rows(p) {
            self.push(p, spec, &at, x, out);
        }
    }
}

/// A planar target's receiver-relative position with `‖r‖`, `1/‖r‖` and
/// `1/‖r‖³`, computed once for all its rows.
struct PlanarPoint {
    x: f64,
    y: f64,
    r: f64,
    inv_r: f64,
    inv_r3: f64,
}

impl PlanarPoint {
    #[inline(always)]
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

/// A planar row in the target's position: residual, gradient and the
/// residual Hessian's `(xx, yy, xy)`.
struct PlanarTerms {
    residual: f64,
    grad: [f64; 2],
    hess: [f64; 3],
}

impl Exact<'_> {
    /// Whether target `p` is evaluated in the plane: a 2D case's target
    /// with its two position unknowns.
    #[inline(always)]
    fn planar(&self, p: usize) -> bool {
        self.planar[p]
    }

    /// Eq. 2 in the plane: residual, gradient in `(x, y)` and the entries
    /// `(xx, yy, xy)` of the residual's Hessian (the bias enters with
    /// coefficient −1).
    #[inline(always)]
    fn planar_azimuth(theta: f64, at: &PlanarPoint, bias: f64) -> PlanarTerms {
        let (px, py) = (at.x, at.y);
        // One division per row: the rest multiply by 1/r².
        let inv_r2 = 1.0 / (px * px + py * py);
        let inv_r4 = inv_r2 * inv_r2;
        // −∇²atan2(y, x).
        PlanarTerms {
            residual: wrap_angle(theta - py.atan2(px) - bias),
            grad: [py * inv_r2, -px * inv_r2],
            hess: [
                -2.0 * px * py * inv_r4,
                2.0 * px * py * inv_r4,
                (px * px - py * py) * inv_r4,
            ],
        }
    }

    /// Eq. 3 in the plane for the transmitter at `q`, with `‖r‖` and its
    /// reciprocal shared by the target's rows.
    #[inline(always)]
    fn planar_range(q: &Vector3<f64>, u: f64, at: &PlanarPoint, bias: f64) -> PlanarTerms {
        let (px, py) = (at.x, at.y);
        let (ax, ay) = (px - q.x, py - q.y);
        let rho = norm2(ax, ay);
        // Two divisions per row (one for ‖r‖, shared by the target's
        // rows): the rest multiply by the reciprocals.
        let inv_rho = 1.0 / rho;
        let (q3, r3) = (inv_rho * inv_rho * inv_rho, at.inv_r3);
        PlanarTerms {
            residual: u - rho - at.r - bias,
            grad: [-ax * inv_rho - px * at.inv_r, -ay * inv_rho - py * at.inv_r],
            hess: [
                -(ay * ay * q3 + py * py * r3),
                -(ax * ax * q3 + px * px * r3),
                ax * ay * q3 + px * py * r3,
            ],
        }
    }

    /// Pushes one row of a planar target at `x` (its unknowns from `ix`,
    /// its azimuth bias `azimuth`).
    #[inline(always)]
    fn push_planar(
        &self,
        ix: usize,
        azimuth: Option<usize>,
        spec: &RowSpec,
        at: &PlanarPoint,
        x: &[f64],
        out: &mut RowWriter<'_>,
    ) {
        let iy = ix + 1;
        let bias = match spec.kind {
            Kind::Range(m) => self.unknowns.range_bias(m),
            Kind::Azimuth => azimuth,
            _ => None,
        };
        let b = bias.map_or(0.0, |i| x[i]);
        let (t, shared) = match spec.kind {
            Kind::Azimuth => (Self::planar_azimuth(spec.value, at, b), false),
            Kind::Range(m) => (Self::planar_range(&self.q[m], spec.value, at, b), true),
            Kind::Prior(k) => {
                let mut grad = [0.0; 2];
                grad[k] = -1.0;
                let r = [at.x, at.y];
                let t = PlanarTerms {
                    residual: spec.value - r[k],
                    grad,
                    hess: [0.0; 3],
                };
                (t, false)
            }
            // A 2D case has no heights.
            Kind::Elevation | Kind::Altitude => return,
        };
        match (bias, shared) {
            (Some(b), true) => push_planar_row::<3, true>(out, [ix, iy, b], &t),
            (Some(b), false) => push_planar_row::<3, false>(out, [ix, iy, b], &t),
            (None, _) => push_planar_row::<2, false>(out, [ix, iy], &t),
        }
    }
}

/// Pushes `t` as a row over `vars` = `(x, y)` or `(x, y, bias)` (the bias
/// entering with coefficient −1); `SHARED_BIAS`: the bias is a shared
/// unknown (a range bias), so the row's places are declared. The
/// derivatives go with every row (the solver reads only those it asks
/// for): fixed entries let the row's sums unroll.
#[inline(always)]
fn push_planar_row<const N: usize, const SHARED_BIAS: bool>(
    out: &mut RowWriter<'_>,
    vars: [usize; N],
    t: &PlanarTerms,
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

/// The median (the mean of the middle two for an even count); `None` for
/// no values.
pub(crate) fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    // Selection, not a sort: linear in the count (the robust weights take
    // the median of every row's residual).
    let n = v.len();
    let (below, mid, _) = v.select_nth_unstable_by(n / 2, f64::total_cmp);
    let hi = *mid;
    Some(if n % 2 == 1 {
        hi
    } else {
        let lo = below.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        0.5 * (lo + hi)
    })
}
