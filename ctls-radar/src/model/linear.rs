//! The pseudo-linear equations of a case — the seed paper's eqs. 5–7 in
//! 2D or 3D, on the rows present, angle biases held — solved as a
//! weighted linear LS in passes: the start of a case the paper's pipeline
//! cannot take.
//!
//! Receiver at the origin, target `r`, `R = ‖r‖` an unknown of its own,
//! transmitter `q_m`, `d_m = ‖q_m‖`. Squaring `‖r − q_m‖ = u − δ_m − R`
//! gives
//!
//! ```text
//! 2 q_mᵀ r − 2(u − δ_m) R − 2u δ_m + δ_m² + u² − d_m² = 0,
//! ```
//!
//! linear in `(r, R, δ_m)` but for `δ_m R` and `δ_m²`, which are linearised
//! at the previous pass's `(δ⁰, R⁰)`:
//! `2qᵀr − 2(u − δ⁰)R − 2(u − δ⁰ − R⁰)δ + u² − d² − δ⁰² − 2δ⁰R⁰ = 0`.
//! The angles give exact pseudo-linear rows — azimuth
//! `sin θ′ x − cos θ′ y = 0`, elevation `z − R sin φ′ = 0`, with
//! `θ′ = θ − Δθ`, `φ′ = φ − Δφ` — a measured altitude is `z = a`, an exact
//! one a constant. Angle biases are held: a target's own is the only
//! unknown its angle row would fix, so that row is left out; a common one
//! is updated between passes as the median misfit. Each row is weighted
//! by the first-order noise it carries: `2(u − δ⁰ − R⁰)σ_u`, `R⁰_h σ_θ`,
//! `R⁰ cos φ′ σ_φ`, `σ_a`. Where the equations stop being exact: the
//! auxiliary `R` is free of `‖r‖` (the paper's step 2; the ML solve that
//! follows imposes it), and the weights are first order in the noise.

use ctls_core::{
    Order, ParameterLayout, Row, RowWriter, SeparableProblem, SolverOptions, Termination, Weighting,
    Workspace,
};
use nalgebra::Vector3;

use super::exact::{Exact, median};
use super::unknowns::Kind;
use crate::case::RangeBias;
use crate::robust::Loss;

/// One row of the system: target, kind, measured value, its noise σ.
#[derive(Debug, Clone, Copy)]
struct Equation {
    target: usize,
    /// The exact model's row of the same measurement.
    row: usize,
    kind: Kind,
    value: f64,
    std: f64,
}

/// The linearised system of one pass.
pub(crate) struct System<'a> {
    model: &'a Exact<'a>,
    pub(crate) layout: ParameterLayout,
    /// Per target: the first index of `[x, y, (z), R]`.
    pub(crate) block_start: Vec<usize>,
    /// Per target: its height where the system holds it — known exactly,
    /// or free but measured by no row of its own (no elevation, no
    /// altitude): then the range sums alone would fix it, which they do
    /// badly (not at all when the sensors are coplanar), so it is held and
    /// set from `R` between passes.
    z_held: Vec<Option<f64>>,
    /// Per target: its height where it is a constant of the pass — known
    /// exactly, or on its surface of constant ellipsoid height under the
    /// previous pass's horizontal position.
    z_plane: Vec<Option<f64>>,
    /// Per transmitter: the index of `δ_m`, if it is an unknown.
    pub(crate) delta: Vec<Option<usize>>,
    equations: Vec<Equation>,
    /// The linearisation point: `δ⁰_m` and, per target, `R⁰` and `R⁰_h`.
    delta0: Vec<f64>,
    range0: Vec<f64>,
    horizontal0: Vec<f64>,
    /// The shared angle biases held in this pass, by their index in the
    /// model's unknowns.
    held: Vec<f64>,
    /// Per target: the position of a reference (exact, or its prior's
    /// mean), which the system leaves out.
    reference: Vec<Option<Vector3<f64>>>,
    /// IRLS weights of a robust loss, by the exact model's rows.
    weights: Vec<f64>,
}

impl System<'_> {
    pub(crate) fn free_z(&self, p: usize) -> bool {
        self.z_held[p].is_none()
    }

    /// Target `p`'s position in a solution `x`: a held height is the one
    /// the range `R` implies, on the side it started (a floor keeps it off
    /// the plane, where it would carry no gradient).
    fn position(&self, p: usize, x: &[f64]) -> Vector3<f64> {
        if let Some(r) = self.reference[p] {
            return r;
        }
        let b = self.block_start[p];
        let z = match (self.z_plane[p], self.z_held[p]) {
            (Some(z), _) => z,
            (None, Some(z0)) => {
                let range = x[self.range_index(p)].abs();
                let h2 = x[b] * x[b] + x[b + 1] * x[b + 1];
                let z = (range * range - h2).max((0.05 * range).powi(2)).sqrt();
                if z0 < 0.0 { -z } else { z }
            }
            (None, None) => x[b + 2],
        };
        Vector3::new(x[b], x[b + 1], z)
    }

    /// The angle bias held for target `p`'s row of this kind.
    fn held_bias(&self, p: usize, kind: Kind) -> f64 {
        self.model.bias_of(p, kind).map_or(0.0, |i| self.held[i])
    }

    pub(crate) fn range_index(&self, p: usize) -> usize {
        self.block_start[p] + if self.free_z(p) { 3 } else { 2 }
    }

    /// The noise σ of equation `i` at the linearisation point.
    fn row_std(&self, e: &Equation) -> f64 {
        let p = e.target;
        let floor = 1e-6 * (1.0 + self.range0[p]);
        match e.kind {
            Kind::Range(m) => 2.0 * (e.value - self.delta0[m] - self.range0[p]).abs().max(floor) * e.std,
            Kind::Azimuth => self.horizontal0[p].max(floor) * e.std,
            Kind::Elevation => {
                (self.range0[p] * (e.value - self.held_bias(p, Kind::Elevation)).cos())
                    .abs()
                    .max(floor)
                    * e.std
            }
            Kind::Altitude | Kind::Prior(_) => e.std,
        }
    }
}

/// Pushes a linear row: `residual` at `x`, gradient `grad` over `vars`.
fn push_linear(out: &mut RowWriter<'_>, vars: &[usize], grad: &[f64], residual: f64) {
    fn push<const N: usize>(out: &mut RowWriter<'_>, vars: &[usize], grad: &[f64], residual: f64) {
        let mut row = Row::new([0; N]);
        row.vars.copy_from_slice(vars);
        row.residual = residual;
        row.perturbation = -1.0;
        if out.order() >= Order::Gradient {
            row.grad_residual.copy_from_slice(grad);
        }
        out.push(&row, &[], &[]);
    }
    match vars.len() {
        1 => push::<1>(out, vars, grad, residual),
        2 => push::<2>(out, vars, grad, residual),
        3 => push::<3>(out, vars, grad, residual),
        4 => push::<4>(out, vars, grad, residual),
        _ => push::<5>(out, vars, grad, residual),
    }
}

impl SeparableProblem for System<'_> {
    fn layout(&self) -> &ParameterLayout {
        &self.layout
    }

    fn equations(&self) -> usize {
        self.equations.len()
    }

    fn noise_variance(&self, row: usize) -> f64 {
        let e = &self.equations[row];
        let s = self.row_std(e);
        s * s / self.weights[e.row]
    }

    fn is_linear(&self) -> bool {
        true
    }

    fn evaluate_row(&self, row: usize, x: &[f64], out: &mut RowWriter<'_>) {
        let e = self.equations[row];
        let p = e.target;
        let b = self.block_start[p];
        let ir = self.range_index(p);
        let z_known = self.z_held[p];
        let (mut vars, mut grad) = ([0usize; 5], [0.0; 5]);
        let mut n = 0;
        let mut term = |vars: &mut [usize; 5], grad: &mut [f64; 5], i: usize, g: f64| {
            vars[n] = i;
            grad[n] = g;
            n += 1;
        };
        let residual = match e.kind {
            Kind::Range(m) => {
                let q = self.model.q(m);
                let u = e.value;
                let d0 = self.delta0[m];
                term(&mut vars, &mut grad, b, 2.0 * q.x);
                term(&mut vars, &mut grad, b + 1, 2.0 * q.y);
                let mut f = 2.0 * q.x * x[b] + 2.0 * q.y * x[b + 1];
                match z_known {
                    None => {
                        term(&mut vars, &mut grad, b + 2, 2.0 * q.z);
                        f += 2.0 * q.z * x[b + 2];
                    }
                    Some(z) => f += 2.0 * q.z * z,
                }
                term(&mut vars, &mut grad, ir, -2.0 * (u - d0));
                f += -2.0 * (u - d0) * x[ir] + u * u - q.norm_squared();
                if let Some(id) = self.delta[m] {
                    let r0 = self.range0[p];
                    let c = -2.0 * (u - d0 - r0);
                    term(&mut vars, &mut grad, id, c);
                    f += c * x[id] - d0 * d0 - 2.0 * d0 * r0;
                }
                f
            }
            Kind::Azimuth => {
                let (s, c) = (e.value - self.held_bias(p, Kind::Azimuth)).sin_cos();
                term(&mut vars, &mut grad, b, s);
                term(&mut vars, &mut grad, b + 1, -c);
                s * x[b] - c * x[b + 1]
            }
            Kind::Elevation => {
                let s = (e.value - self.held_bias(p, Kind::Elevation)).sin();
                let mut f = -s * x[ir];
                match z_known {
                    None => {
                        term(&mut vars, &mut grad, b + 2, 1.0);
                        f += x[b + 2];
                    }
                    Some(z) => f += z,
                }
                term(&mut vars, &mut grad, ir, -s);
                f
            }
            Kind::Altitude => {
                term(&mut vars, &mut grad, b + 2, 1.0);
                x[b + 2] - e.value
            }
            // References are left out of the system (`system`).
            Kind::Prior(k) => {
                term(&mut vars, &mut grad, b + k, 1.0);
                x[b + k] - e.value
            }
        };
        push_linear(out, &vars[..n], &grad[..n], residual);
    }
}

/// The same equations with nothing linearised — `δ_m R` and `δ_m²` exact,
/// each row's noise coefficient `b` a function of the unknowns (range sum
/// `2(u − R − δ_m)`, azimuth `cos θ′ x + sin θ′ y`, elevation `−R cos φ′`)
/// — for Newton on the CTLS cost `Σ f²/(b²σ²)`: the paper's step 2 (eq. 14)
/// in 2D or 3D on the rows present, angle biases held.
pub(crate) struct Ctls<'a>(pub(crate) System<'a>);

impl SeparableProblem for Ctls<'_> {
    fn layout(&self) -> &ParameterLayout {
        &self.0.layout
    }

    fn equations(&self) -> usize {
        self.0.equations.len()
    }

    fn noise_variance(&self, row: usize) -> f64 {
        let s = self.0.equations[row].std;
        s * s
    }

    fn evaluate_row(&self, row: usize, x: &[f64], out: &mut RowWriter<'_>) {
        let sys = &self.0;
        let e = sys.equations[row];
        let p = e.target;
        let b = sys.block_start[p];
        let ir = sys.range_index(p);
        let z_known = sys.z_held[p];
        let (mut vars, mut grad, mut grad_b) = ([0usize; 5], [0.0; 5], [0.0; 5]);
        let mut n = 0;
        let mut term =
            |vars: &mut [usize; 5], grad: &mut [f64; 5], grad_b: &mut [f64; 5], i: usize, g: f64, gb: f64| {
                vars[n] = i;
                grad[n] = g;
                grad_b[n] = gb;
                n += 1;
            };
        let mut hess: [(usize, usize, f64); 2] = [(0, 0, 0.0); 2];
        let mut nh = 0;
        let (residual, perturbation) = match e.kind {
            Kind::Range(m) => {
                let q = sys.model.q(m);
                let u = e.value;
                let big_r = x[ir];
                let d = sys.delta[m].map_or(0.0, |i| x[i]);
                term(&mut vars, &mut grad, &mut grad_b, b, 2.0 * q.x, 0.0);
                term(&mut vars, &mut grad, &mut grad_b, b + 1, 2.0 * q.y, 0.0);
                let mut f = 2.0 * q.x * x[b] + 2.0 * q.y * x[b + 1];
                match z_known {
                    None => {
                        term(&mut vars, &mut grad, &mut grad_b, b + 2, 2.0 * q.z, 0.0);
                        f += 2.0 * q.z * x[b + 2];
                    }
                    Some(z) => f += 2.0 * q.z * z,
                }
                // Places of R and δ in the row: after x, y (and z).
                let kr = if z_known.is_none() { 3 } else { 2 };
                term(&mut vars, &mut grad, &mut grad_b, ir, -2.0 * (u - d), -2.0);
                f += -2.0 * (u - d) * big_r - 2.0 * u * d + d * d + u * u - q.norm_squared();
                if let Some(id) = sys.delta[m] {
                    let kd = kr + 1;
                    term(
                        &mut vars,
                        &mut grad,
                        &mut grad_b,
                        id,
                        -2.0 * (u - d - big_r),
                        -2.0,
                    );
                    // ∂²f/∂R∂δ = 2, ∂²f/∂δ² = 2.
                    hess[0] = (kr, kd, 2.0);
                    hess[1] = (kd, kd, 2.0);
                    nh = 2;
                }
                (f, 2.0 * (u - big_r - d))
            }
            Kind::Azimuth => {
                let (s, c) = (e.value - sys.held_bias(p, Kind::Azimuth)).sin_cos();
                term(&mut vars, &mut grad, &mut grad_b, b, s, c);
                term(&mut vars, &mut grad, &mut grad_b, b + 1, -c, s);
                (s * x[b] - c * x[b + 1], c * x[b] + s * x[b + 1])
            }
            Kind::Elevation => {
                let (s, c) = (e.value - sys.held_bias(p, Kind::Elevation)).sin_cos();
                let mut f = -s * x[ir];
                match z_known {
                    None => {
                        term(&mut vars, &mut grad, &mut grad_b, b + 2, 1.0, 0.0);
                        f += x[b + 2];
                    }
                    Some(z) => f += z,
                }
                term(&mut vars, &mut grad, &mut grad_b, ir, -s, -c);
                (f, -c * x[ir])
            }
            Kind::Altitude => {
                term(&mut vars, &mut grad, &mut grad_b, b + 2, 1.0, 0.0);
                (x[b + 2] - e.value, -1.0)
            }
            Kind::Prior(k) => {
                term(&mut vars, &mut grad, &mut grad_b, b + k, 1.0, 0.0);
                (x[b + k] - e.value, -1.0)
            }
        };
        push_row(
            out,
            &vars[..n],
            &grad[..n],
            &grad_b[..n],
            residual,
            perturbation,
            &hess[..nh],
        );
    }
}

/// Pushes a row over `vars` with its residual, perturbation coefficient,
/// their gradients and the residual's Hessian entries.
fn push_row(
    out: &mut RowWriter<'_>,
    vars: &[usize],
    grad: &[f64],
    grad_b: &[f64],
    residual: f64,
    perturbation: f64,
    hess: &[(usize, usize, f64)],
) {
    fn push<const N: usize>(
        out: &mut RowWriter<'_>,
        vars: &[usize],
        grad: &[f64],
        grad_b: &[f64],
        residual: f64,
        perturbation: f64,
        hess: &[(usize, usize, f64)],
    ) {
        let mut row = Row::new([0; N]);
        row.vars.copy_from_slice(vars);
        row.residual = residual;
        row.perturbation = perturbation;
        if out.order() >= Order::Gradient {
            row.grad_residual.copy_from_slice(grad);
            row.grad_perturbation.copy_from_slice(grad_b);
        }
        let hess = if out.order() >= Order::Hessian { hess } else { &[] };
        out.push(&row, hess, &[]);
    }
    match vars.len() {
        1 => push::<1>(out, vars, grad, grad_b, residual, perturbation, hess),
        2 => push::<2>(out, vars, grad, grad_b, residual, perturbation, hess),
        3 => push::<3>(out, vars, grad, grad_b, residual, perturbation, hess),
        4 => push::<4>(out, vars, grad, grad_b, residual, perturbation, hess),
        _ => push::<5>(out, vars, grad, grad_b, residual, perturbation, hess),
    }
}

/// What the LS start found: receiver-relative positions and range biases.
pub(crate) struct LinearStart {
    pub positions: Vec<Vector3<f64>>,
    pub range_bias: Vec<Option<f64>>,
    /// The CTLS step's report, when it ran.
    pub ctls: Option<ctls_core::Report>,
}

/// Passes of the linearised solve.
const PASSES: usize = 3;
/// Passes of the start under a robust loss.
const ROBUST_PASSES: usize = 4;

/// IRLS weights of `loss` at `x` on the exact model's whitened residuals,
/// scaled by their MAD (never below the noise): from a start the outliers
/// dragged, the good rows' residuals are large too, and only the worst
/// rows should lose weight at first.
pub(crate) fn robust_weights(model: &Exact<'_>, x: &[f64], loss: Loss) -> Vec<f64> {
    let e = model.whitened(x);
    let mut abs: Vec<f64> = e.iter().map(|v| v.abs()).collect();
    let scale = (1.4826 * median(&mut abs).unwrap_or(0.0)).max(1.0);
    e.iter().map(|&e| loss.weight(e / scale)).collect()
}

/// Solves the pseudo-linear system in [`PASSES`] passes from `first`
/// (relative positions, range biases 0). `None` when the system is too
/// small or singular for the rows present (the caller falls back to the
/// block-coordinate start).
/// The system of the first pass, linearised at `first` with `δ⁰ = 0`;
/// `None` when it has fewer rows than unknowns.
pub(crate) fn system<'a>(model: &'a Exact<'a>, first: &[Vector3<f64>]) -> Option<System<'a>> {
    let case = model.case();
    let u = &model.unknowns;
    let np = u.targets();
    let nm = case.transmitter_count();
    let mut equations = Vec::new();
    let mut sizes = Vec::with_capacity(np);
    let (mut z_held, mut z_plane) = (Vec::with_capacity(np), Vec::with_capacity(np));
    let rx = *case.receiver();
    let reference: Vec<Option<Vector3<f64>>> = case
        .targets()
        .iter()
        .map(|t| t.reference.map(|r| r.position - rx))
        .collect();
    for p in 0..np {
        if reference[p].is_some() {
            z_held.push(None);
            z_plane.push(None);
            sizes.push(0);
            continue;
        }
        let measured = model
            .target_rows(p)
            .iter()
            .any(|s| matches!(s.kind, Kind::Elevation | Kind::Altitude) && !u.own_angle_bias(p, s.kind));
        let plane = u.z_fixed[p].or_else(|| u.surface_at(p, first[p].x, first[p].y).map(|s| s.z));
        let held = plane.or((!measured).then(|| first[p].z));
        z_plane.push(plane);
        z_held.push(held);
        sizes.push(if held.is_some() { 3 } else { 4 });
        for (j, s) in model.target_rows(p).iter().enumerate() {
            if u.own_angle_bias(p, s.kind) {
                continue;
            }
            equations.push(Equation {
                row: model.row_start(p) + j,
                target: p,
                kind: s.kind,
                value: if s.kind == Kind::Altitude {
                    model.altitude_as_z(s.value)
                } else {
                    s.value
                },
                std: s.variance.sqrt(),
            });
        }
    }
    let mut block_start = Vec::with_capacity(np);
    let mut next = 0;
    for &s in &sizes {
        block_start.push(next);
        next += s;
    }
    let shared_start = next;
    let per_transmitter = case.biases().range == RangeBias::PerTransmitter;
    let delta: Vec<Option<usize>> = (0..nm)
        .map(|m| {
            (per_transmitter && case.transmitter_seen(m)).then(|| {
                next += 1;
                next - 1
            })
        })
        .collect();
    if equations.len() < next {
        return None;
    }
    let layout = ParameterLayout::from_block_sizes(&sizes, next - shared_start);
    Some(System {
        model,
        layout,
        block_start,
        z_held,
        z_plane,
        delta,
        equations,
        delta0: vec![0.0; nm],
        range0: first.iter().map(|r| r.norm()).collect(),
        horizontal0: first.iter().map(|r| r.x.hypot(r.y)).collect(),
        held: vec![0.0; u.len()],
        reference,
        weights: vec![1.0; ctls_core::SeparableProblem::equations(model)],
    })
}

pub(crate) fn linear_start(
    model: &Exact<'_>,
    first: &[Vector3<f64>],
    ctls: bool,
    loss: Loss,
    ws: &mut Workspace,
) -> Option<LinearStart> {
    let u = &model.unknowns;
    let np = u.targets();
    let mut system = system(model, first)?;
    let next = system.layout.len();
    let mut options = SolverOptions::default();
    options.weighting = Weighting::MaximumLikelihood;
    options.perturbation = false;
    options.covariance = false;
    let solver = ctls_core::CtlsSolver::new(options).ok()?;
    let mut positions = first.to_vec();
    let x0 = vec![0.0; next];
    let mut last = Vec::new();
    // Under a robust loss, more passes, each reweighting the rows by the
    // exact model's whitened residuals there (the ghosts a plain start
    // would follow are weighted down before the ML solve sees them).
    let passes = if loss.is_linear() { PASSES } else { ROBUST_PASSES };
    for pass in 0..passes {
        let solution = solver.solve_separable_in(&system, &x0, ws).ok()?;
        last.clone_from(&solution.x);
        let x = &solution.x;
        // A singular system (too few rows for some target) stops the
        // linear solve short of its one exact step.
        if !x.iter().all(|v| v.is_finite()) || solution.report.termination != Termination::LinearSolve {
            return None;
        }
        for (p, r) in positions.iter_mut().enumerate() {
            *r = system.position(p, x);
            if u.on_surface(p) {
                *r = u.complete(p, *r);
                system.z_plane[p] = Some(r.z);
            }
            if system.z_held[p].is_some() && u.z_fixed[p].is_none() {
                system.z_held[p] = Some(r.z);
            }
            system.range0[p] = r.norm();
            system.horizontal0[p] = r.x.hypot(r.y);
        }
        for (m, d) in system.delta.iter().enumerate() {
            system.delta0[m] = d.map_or(0.0, |i| x[i]);
        }
        // The shared angle biases: the median misfit of their rows at these
        // positions (references included).
        let mut misfits: Vec<Vec<f64>> = vec![Vec::new(); u.len()];
        for (p, r) in positions.iter().enumerate() {
            for s in model.target_rows(p) {
                if matches!(s.kind, Kind::Azimuth | Kind::Elevation)
                    && !u.own_angle_bias(p, s.kind)
                    && let Some(i) = model.bias_of(p, s.kind)
                {
                    misfits[i].push(model.terms(s, r, 0.0).residual);
                }
            }
        }
        for (i, v) in misfits.iter_mut().enumerate() {
            if let Some(m) = median(v) {
                system.held[i] = m;
            }
        }
        if !loss.is_linear() && pass + 1 < passes {
            let mut xm = system.held.clone();
            for (p, r) in positions.iter().enumerate() {
                for (k, i) in u.position_indices(p).enumerate() {
                    xm[i] = r[k];
                }
            }
            for (m, d) in system.delta.iter().enumerate() {
                if let (Some(i), Some(_)) = (u.range_bias(m), d) {
                    xm[i] = system.delta0[m];
                }
            }
            let next = robust_weights(model, &xm, loss);
            let change = next
                .iter()
                .zip(&system.weights)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            system.weights = next;
            // Settled weights: the passes of the plain loss are enough.
            if change < 1e-2 && pass + 1 >= PASSES {
                break;
            }
        }
    }
    if ctls {
        // The paper's step 2: Newton on the CTLS cost of the same
        // equations, from the LS solution (its R and δ as they came out).
        let mut o = SolverOptions::default();
        o.perturbation = false;
        o.covariance = false;
        let problem = Ctls(system);
        let solution = ctls_core::CtlsSolver::new(o)
            .ok()?
            .solve_separable_in(&problem, &last, ws)
            .ok()?;
        let (x, system) = (&solution.x, &problem.0);
        return Some(LinearStart {
            positions: (0..np).map(|p| u.complete(p, system.position(p, x))).collect(),
            range_bias: system.delta.iter().map(|d| d.map(|i| x[i])).collect(),
            ctls: Some(solution.report.clone()),
        });
    }
    Some(LinearStart {
        ctls: None,
        positions,
        range_bias: system
            .delta
            .iter()
            .enumerate()
            .map(|(m, d)| d.map(|_| system.delta0[m]))
            .collect(),
    })
}
