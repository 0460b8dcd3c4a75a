//! The pseudo-linear equations of a [`Detections`](super::Detections)
//! case — the seed paper's eqs. 5–7 in 2D or 3D, on the rows present —
//! solved as a weighted linear LS: the start of the detections estimator.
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

use super::model::{DetectionModel, Kind};
use crate::geometry::{AzimuthBias, RangeBias};

/// One row of the system: target, kind, measured value, its noise σ.
#[derive(Debug, Clone, Copy)]
struct Equation {
    target: usize,
    kind: Kind,
    value: f64,
    std: f64,
}

/// The linearised system of one pass.
struct System<'a> {
    model: &'a DetectionModel<'a>,
    layout: ParameterLayout,
    /// Per target: the first index of `[x, y, (z), R]`.
    block_start: Vec<usize>,
    /// Per target: its height where the system holds it — known exactly,
    /// or free but measured by no row of its own (no elevation, no
    /// altitude): then the range sums alone would fix it, which they do
    /// badly (not at all when the sensors are coplanar), so it is held and
    /// set from `R` between passes.
    z_held: Vec<Option<f64>>,
    /// Per transmitter: the index of `δ_m`, if it is an unknown.
    delta: Vec<Option<usize>>,
    equations: Vec<Equation>,
    /// The linearisation point: `δ⁰_m` and, per target, `R⁰` and `R⁰_h`.
    delta0: Vec<f64>,
    range0: Vec<f64>,
    horizontal0: Vec<f64>,
    /// Common angle biases held in this pass.
    azimuth_bias: f64,
    elevation_bias: f64,
}

impl System<'_> {
    fn free_z(&self, p: usize) -> bool {
        self.z_held[p].is_none()
    }

    fn range_index(&self, p: usize) -> usize {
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
                (self.range0[p] * (e.value - self.elevation_bias).cos())
                    .abs()
                    .max(floor)
                    * e.std
            }
            Kind::Altitude => e.std,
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
        let s = self.row_std(&self.equations[row]);
        s * s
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
                let (s, c) = (e.value - self.azimuth_bias).sin_cos();
                term(&mut vars, &mut grad, b, s);
                term(&mut vars, &mut grad, b + 1, -c);
                s * x[b] - c * x[b + 1]
            }
            Kind::Elevation => {
                let s = (e.value - self.elevation_bias).sin();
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
        };
        push_linear(out, &vars[..n], &grad[..n], residual);
    }
}

/// What the LS start found: receiver-relative positions and range biases.
pub(crate) struct LinearStart {
    pub positions: Vec<Vector3<f64>>,
    pub range_bias: Vec<Option<f64>>,
}

/// Passes of the linearised solve.
const PASSES: usize = 3;

/// Solves the pseudo-linear system in [`PASSES`] passes from `first`
/// (relative positions, range biases 0). `None` when the system is too
/// small or singular for the rows present (the caller falls back to the
/// block-coordinate start).
pub(crate) fn linear_start(
    model: &DetectionModel<'_>,
    first: &[Vector3<f64>],
    ws: &mut Workspace,
) -> Option<LinearStart> {
    let case = model.case();
    let u = &model.unknowns;
    let np = u.targets();
    let nm = case.transmitter_count();
    let mut equations = Vec::new();
    let mut sizes = Vec::with_capacity(np);
    let mut z_held = Vec::with_capacity(np);
    for p in 0..np {
        let measured = model
            .target_rows(p)
            .iter()
            .any(|s| matches!(s.kind, Kind::Elevation | Kind::Altitude) && !u.own_angle_bias(p, s.kind));
        let held = u.z_fixed[p].or((!measured).then(|| first[p].z));
        z_held.push(held);
        sizes.push(if held.is_some() { 3 } else { 4 });
        for s in model.target_rows(p) {
            if u.own_angle_bias(p, s.kind) {
                continue;
            }
            equations.push(Equation {
                target: p,
                kind: s.kind,
                value: s.value,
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
    let mut system = System {
        model,
        layout,
        block_start,
        z_held,
        delta,
        equations,
        delta0: vec![0.0; nm],
        range0: first.iter().map(|r| r.norm()).collect(),
        horizontal0: first.iter().map(|r| r.x.hypot(r.y)).collect(),
        azimuth_bias: 0.0,
        elevation_bias: 0.0,
    };
    let mut options = SolverOptions::default();
    options.weighting = Weighting::MaximumLikelihood;
    options.perturbation = false;
    options.covariance = false;
    let solver = ctls_core::CtlsSolver::new(options).ok()?;
    let mut positions = first.to_vec();
    let x0 = vec![0.0; next];
    for _ in 0..PASSES {
        let solution = solver.solve_separable_in(&system, &x0, ws).ok()?;
        let x = &solution.x;
        // A singular system (too few rows for some target) stops the
        // linear solve short of its one exact step.
        if !x.iter().all(|v| v.is_finite()) || solution.report.termination != Termination::LinearSolve {
            return None;
        }
        for (p, r) in positions.iter_mut().enumerate() {
            let b = system.block_start[p];
            let z = match (u.z_fixed[p], system.z_held[p]) {
                (Some(z), _) => z,
                // Held: the height the range `R` implies, on the side it
                // started (a floor keeps it off the plane, where it would
                // carry no gradient).
                (None, Some(z0)) => {
                    let range = x[system.range_index(p)].abs();
                    let h2 = x[b] * x[b] + x[b + 1] * x[b + 1];
                    let z = (range * range - h2).max((0.05 * range).powi(2)).sqrt();
                    let z = if z0 < 0.0 { -z } else { z };
                    system.z_held[p] = Some(z);
                    z
                }
                (None, None) => x[b + 2],
            };
            *r = Vector3::new(x[b], x[b + 1], z);
            system.range0[p] = r.norm();
            system.horizontal0[p] = r.x.hypot(r.y);
        }
        for (m, d) in system.delta.iter().enumerate() {
            system.delta0[m] = d.map_or(0.0, |i| x[i]);
        }
        // The common angle biases: the median misfit at these positions.
        let misfit = |kind: Kind| {
            let mut v: Vec<f64> = (0..np)
                .flat_map(|p| {
                    model
                        .target_rows(p)
                        .iter()
                        .filter(move |s| s.kind == kind && !u.own_angle_bias(p, kind))
                        .map(move |s| (p, *s))
                })
                .map(|(p, s)| model.terms(&s, &positions[p], 0.0).residual)
                .collect();
            super::estimate::median(&mut v).unwrap_or(0.0)
        };
        if case.biases().azimuth == AzimuthBias::Common {
            system.azimuth_bias = misfit(Kind::Azimuth);
        }
        if case.biases().elevation == AzimuthBias::Common {
            system.elevation_bias = misfit(Kind::Elevation);
        }
    }
    Some(LinearStart {
        positions,
        range_bias: system
            .delta
            .iter()
            .enumerate()
            .map(|(m, d)| d.map(|_| system.delta0[m]))
            .collect(),
    })
}
