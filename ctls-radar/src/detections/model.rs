//! The exact measurement model of a [`Detections`] case, in 2D or 3D, on
//! the rows that are present, each with its own variance.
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
//! through `ζ` (docs/radar.md §10). Each residual is
//! `measured − model` (angles wrapped) with perturbation coefficient −1, so
//! the CTLS cost is the negative log-likelihood `Σ (z − h)²/σ²`.

use ctls_core::{BlockProblem, Order, ParameterLayout, Row, RowWriter, SeparableProblem};
use nalgebra::{Matrix3, Matrix4, Vector3, Vector4};

use super::robust::Loss;
use super::{Altitude, AngleBias, DetectionState, Detections, Dimension, Point3, TargetDetections};
use crate::geodesy::{Enu, WGS84_A};
use crate::geometry::{RangeBias, wrap_angle};

/// What a row measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Kind {
    Azimuth,
    Elevation,
    Altitude,
    Range(usize),
    /// A reference target's prior on coordinate `k`.
    Prior(usize),
}

/// One present measurement: its kind, value (receiver-relative for the
/// altitude, wrapped for the azimuth) and noise variance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct RowSpec {
    pub kind: Kind,
    pub value: f64,
    pub variance: f64,
}

/// Where every unknown of a case lives in the parameter vector: one block
/// per target — position (`x, y`, and `z` unless 2D or known; nothing for
/// an exact reference), then its own azimuth and elevation biases — then
/// the shared angle biases (one per track, or one common) and the range
/// biases of the transmitters that have range sums.
///
/// An angle with a bias of its own — per target, or the only angle of its
/// track — is *spent*: at the minimum the bias zeroes its residual, and
/// the rest of the problem is the one without that row and that bias (the
/// Schur complement of the bias block is the other rows' information:
/// docs/radar.md §6). The estimator's model leaves both out and recovers
/// the bias and its variance from the position afterwards (`keep_spent`
/// off); the full model keeps them.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct DetectionUnknowns {
    pub dimension: Dimension,
    block_start: Vec<usize>,
    /// Per target: the relative `z` when known (exact altitude or exact
    /// reference, or 0 in 2D).
    pub z_fixed: Vec<Option<f64>>,
    /// Per target: the ellipsoid height of an exact altitude under a
    /// geodetic frame, which holds it on that surface.
    on_surface: Vec<Option<f64>>,
    /// The geodetic case's frame, the receiver in it and the receiver's
    /// ellipsoid height.
    frame: Option<(Enu, Vector3<f64>, f64)>,
    /// Per target: the relative position of an exact reference.
    known: Vec<Option<Vector3<f64>>>,
    az_own: Vec<Option<usize>>,
    el_own: Vec<Option<usize>>,
    /// Per target: whether its azimuth / elevation is spent on a bias of
    /// its own (whether or not the model keeps the row).
    spent: Vec<[bool; 2]>,
    /// Per target: the shared azimuth / elevation bias that applies to it.
    az_shared: Vec<Option<usize>>,
    el_shared: Vec<Option<usize>>,
    range_bias: Vec<Option<usize>>,
    /// Whether each transmitter has a range sum in the case.
    seen: Vec<bool>,
    layout: ParameterLayout,
}

/// Per target, the group whose bias applies to it under `model` (`None`:
/// no bias, or one of its own), and how many of the group's targets carry
/// the angle.
fn angle_groups(
    case: &Detections,
    model: AngleBias,
    has: impl Fn(&TargetDetections) -> bool,
) -> (Vec<Option<usize>>, Vec<usize>) {
    let np = case.target_count();
    match model {
        AngleBias::None => (vec![None; np], Vec::new()),
        AngleBias::PerTarget => (
            (0..np).map(Some).collect(),
            case.targets().iter().map(|t| usize::from(has(t))).collect(),
        ),
        AngleBias::Common => (
            vec![Some(0); np],
            vec![case.targets().iter().filter(|t| has(t)).count()],
        ),
        AngleBias::PerTrack => {
            let mut names: Vec<&str> = Vec::new();
            let mut counts = Vec::new();
            let group = case
                .targets()
                .iter()
                .map(|t| {
                    let name = t.track.as_deref().unwrap_or("");
                    let g = names.iter().position(|n| *n == name).unwrap_or_else(|| {
                        names.push(name);
                        counts.push(0);
                        names.len() - 1
                    });
                    counts[g] += usize::from(has(t));
                    Some(g)
                })
                .collect();
            (group, counts)
        }
    }
}

impl DetectionUnknowns {
    pub fn new(case: &Detections, keep_spent: bool) -> Self {
        let b = case.biases();
        let rx = *case.receiver();
        let np = case.target_count();
        let (az_group, az_count) = angle_groups(case, b.azimuth, |t| t.azimuth.is_some());
        let (el_group, el_count) = angle_groups(case, b.elevation, |t| t.elevation.is_some());
        // A group whose angle only one target carries is that target's own
        // (spent) bias, unless the bias is common.
        let own = |model: AngleBias, g: Option<usize>, count: &[usize], has: bool| {
            has && model != AngleBias::Common && g.is_some_and(|g| count[g] == 1)
        };
        let mut sizes = Vec::with_capacity(np);
        let (mut z_fixed, mut on_surface, mut known, mut blocks, mut spent) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for (p, t) in case.targets().iter().enumerate() {
            let exact = t.reference.filter(|r| r.std.is_none()).map(|r| r.position - rx);
            let (z, height) = match (case.dimension(), t.altitude, exact) {
                (Dimension::Two, ..) => (Some(0.0), None),
                (_, _, Some(r)) => (Some(r.z), None),
                (Dimension::Three, Some(Altitude::Exact(a)), None) if case.surface().is_some() => {
                    (None, Some(a))
                }
                (Dimension::Three, Some(Altitude::Exact(z)), None) => (Some(z - rx.z), None),
                _ => (None, None),
            };
            let npos = match (exact, z.or(height)) {
                (Some(_), _) => 0,
                (None, Some(_)) => 2,
                (None, None) => 3,
            };
            let az = own(b.azimuth, az_group[p], &az_count, t.azimuth.is_some());
            let el = own(b.elevation, el_group[p], &el_count, t.elevation.is_some());
            spent.push([az, el]);
            let (az, el) = (az && keep_spent, el && keep_spent);
            z_fixed.push(z);
            on_surface.push(height);
            known.push(exact);
            blocks.push((npos, az, el));
            sizes.push(npos + usize::from(az) + usize::from(el));
        }
        let mut block_start = Vec::with_capacity(sizes.len() + 1);
        let mut next = 0;
        let (mut az_own, mut el_own) = (Vec::new(), Vec::new());
        for &(npos, az, el) in &blocks {
            block_start.push(next);
            az_own.push(az.then_some(next + npos));
            el_own.push(el.then_some(next + npos + usize::from(az)));
            next += npos + usize::from(az) + usize::from(el);
        }
        block_start.push(next);
        let shared_start = next;
        // One shared unknown per group that two or more targets' angles
        // enter (any number under `common`).
        let mut shared = |group: &[Option<usize>], count: &[usize], model: AngleBias| -> Vec<Option<usize>> {
            let index: Vec<Option<usize>> = count
                .iter()
                .map(|&c| {
                    let shared =
                        model == AngleBias::PerTrack && c >= 2 || model == AngleBias::Common && c >= 1;
                    shared.then(|| {
                        next += 1;
                        next - 1
                    })
                })
                .collect();
            group.iter().map(|g| g.and_then(|g| index[g])).collect()
        };
        let az_shared = shared(&az_group, &az_count, b.azimuth);
        let el_shared = shared(&el_group, &el_count, b.elevation);
        let seen: Vec<bool> = (0..case.transmitter_count())
            .map(|m| case.transmitter_seen(m))
            .collect();
        let range_bias = (0..case.transmitter_count())
            .map(|m| {
                (b.range == RangeBias::PerTransmitter && seen[m]).then(|| {
                    next += 1;
                    next - 1
                })
            })
            .collect();
        let layout = ParameterLayout::from_block_sizes(&sizes, next - shared_start);
        Self {
            dimension: case.dimension(),
            block_start,
            z_fixed,
            on_surface,
            frame: case.surface().map(|enu| (*enu, rx, enu.to_geodetic(&rx).height)),
            known,
            az_own,
            el_own,
            spent,
            az_shared,
            el_shared,
            range_bias,
            seen,
            layout,
        }
    }

    pub fn layout(&self) -> &ParameterLayout {
        &self.layout
    }

    pub fn len(&self) -> usize {
        self.layout.len()
    }

    pub fn targets(&self) -> usize {
        self.z_fixed.len()
    }

    /// Number of position unknowns of target `p`.
    pub fn position_count(&self, p: usize) -> usize {
        match (self.known[p], self.z_fixed[p].or(self.on_surface[p])) {
            (Some(_), _) => 0,
            (None, Some(_)) => 2,
            (None, None) => 3,
        }
    }

    /// Whether target `p`'s exact altitude holds it on a surface of
    /// constant ellipsoid height.
    pub fn on_surface(&self, p: usize) -> bool {
        self.on_surface[p].is_some()
    }

    /// The surface `z = ζ(x, y)` that holds target `p` at the horizontal
    /// position `(x, y)`, with its derivatives; `None` unless
    /// [`on_surface`](Self::on_surface).
    ///
    /// `ζ` solves `h(x, y, ζ) = a` by Newton's method in `z` (`∂h/∂z` is
    /// the cosine of the normal's tilt, near 1). Differentiating the
    /// identity, `ζ_a = −h_a/h_z` and, with the tangents
    /// `v_a = e_a + ζ_a e_z`, `ζ_ab = −v_aᵀ ∇²h v_b / h_z`.
    pub fn surface_at(&self, p: usize, x: f64, y: f64) -> Option<SurfacePoint> {
        let a = self.on_surface[p]?;
        let (enu, rx, h_rx) = self.frame.as_ref()?;
        // Below the receiver's tangent plane by about s²/2R: the first step
        // lands within centimetres, the second within nanometres.
        let mut z = a - h_rx - 0.5 * (x * x + y * y) / WGS84_A;
        for _ in 0..8 {
            let (h, g, _) = enu.height(&(rx + Vector3::new(x, y, z)));
            let step = (h - a) / g.z;
            z -= step;
            if !(step.abs() > 1e-9 * (1.0 + a.abs())) {
                break;
            }
        }
        let (_, g, hh) = enu.height(&(rx + Vector3::new(x, y, z)));
        let grad = [-g.x / g.z, -g.y / g.z];
        let v = [Vector3::new(1.0, 0.0, grad[0]), Vector3::new(0.0, 1.0, grad[1])];
        let curv = |i: usize, j: usize| -v[i].dot(&(hh * v[j])) / g.z;
        Some(SurfacePoint {
            z,
            grad,
            hess: [curv(0, 0), curv(1, 1), curv(0, 1)],
        })
    }

    /// The surface that holds target `p` under its horizontal position in
    /// `x`; `None` unless [`on_surface`](Self::on_surface).
    pub fn surface_in(&self, p: usize, x: &[f64]) -> Option<SurfacePoint> {
        self.on_surface[p]?;
        let i = self.block_start[p];
        self.surface_at(p, x[i], x[i + 1])
    }

    /// `r` with the coordinate a target's altitude holds set: its plane's
    /// `z`, or its surface's at `(r.x, r.y)`.
    pub fn complete(&self, p: usize, r: Vector3<f64>) -> Vector3<f64> {
        self.complete_at(p, r).0
    }

    /// [`complete`](Self::complete), and the surface point it lies on.
    pub fn complete_at(&self, p: usize, mut r: Vector3<f64>) -> (Vector3<f64>, Option<SurfacePoint>) {
        if let Some(z) = self.z_fixed[p] {
            r.z = z;
            return (r, None);
        }
        let s = self.surface_at(p, r.x, r.y);
        if let Some(s) = &s {
            r.z = s.z;
        }
        (r, s)
    }

    /// Whether target `p` is an exact reference (no position unknown).
    pub fn is_known(&self, p: usize) -> bool {
        self.known[p].is_some()
    }

    /// The indices of target `p`'s position unknowns (x, y[, z]).
    pub fn position_indices(&self, p: usize) -> std::ops::Range<usize> {
        self.block_start[p]..self.block_start[p] + self.position_count(p)
    }

    /// The azimuth bias that applies to target `p`, if it is an unknown.
    pub fn azimuth_bias(&self, p: usize) -> Option<usize> {
        self.az_own[p].or(self.az_shared[p])
    }

    /// The elevation bias that applies to target `p`, if it is an unknown.
    pub fn elevation_bias(&self, p: usize) -> Option<usize> {
        self.el_own[p].or(self.el_shared[p])
    }

    /// Whether target `p`'s angle of this kind is spent on a bias of its
    /// own (whether or not the model keeps it).
    pub fn spent(&self, p: usize, kind: Kind) -> bool {
        match kind {
            Kind::Azimuth => self.spent[p][0],
            Kind::Elevation => self.spent[p][1],
            _ => false,
        }
    }

    /// Whether the model has target `p`'s row of this kind with a bias of
    /// its own (the row then says nothing about the position).
    pub fn own_angle_bias(&self, p: usize, kind: Kind) -> bool {
        match kind {
            Kind::Azimuth => self.az_own[p].is_some(),
            Kind::Elevation => self.el_own[p].is_some(),
            _ => false,
        }
    }

    pub fn range_bias(&self, m: usize) -> Option<usize> {
        self.range_bias[m]
    }

    /// Target `p`'s relative position in `x`.
    #[inline]
    pub fn position(&self, p: usize, x: &[f64]) -> Vector3<f64> {
        if let Some(r) = self.known[p] {
            return r;
        }
        let i = self.block_start[p];
        if self.on_surface[p].is_some() {
            return self.complete(p, Vector3::new(x[i], x[i + 1], 0.0));
        }
        Vector3::new(x[i], x[i + 1], self.z_fixed[p].unwrap_or_else(|| x[i + 2]))
    }

    pub fn pack(&self, state: &DetectionState, receiver: &Point3) -> Vec<f64> {
        let mut x = vec![0.0; self.len()];
        for p in 0..self.targets() {
            let r = state.positions[p] - receiver;
            for (k, i) in self.position_indices(p).enumerate() {
                x[i] = r[k];
            }
            if let Some(i) = self.azimuth_bias(p) {
                x[i] = state.azimuth_bias[p];
            }
            if let Some(i) = self.elevation_bias(p) {
                x[i] = state.elevation_bias[p];
            }
        }
        for (m, i) in self.range_bias.iter().enumerate() {
            if let Some(i) = *i {
                x[i] = state.range_bias[m].unwrap_or(0.0);
            }
        }
        x
    }

    pub fn unpack(&self, x: &[f64], receiver: &Point3) -> DetectionState {
        let np = self.targets();
        let mut positions: Vec<Point3> = (0..np).map(|p| self.position(p, x) + receiver).collect();
        if self.dimension == Dimension::Two {
            for r in &mut positions {
                r.z = 0.0;
            }
        }
        let bias = |i: Option<usize>| i.map_or(0.0, |i| x[i]);
        DetectionState {
            positions,
            azimuth_bias: (0..np).map(|p| bias(self.azimuth_bias(p))).collect(),
            elevation_bias: (0..np).map(|p| bias(self.elevation_bias(p))).collect(),
            // 0 under `none`; no value for a transmitter never seen.
            range_bias: self
                .range_bias
                .iter()
                .zip(&self.seen)
                .map(|(i, &seen)| match i {
                    Some(i) => Some(x[*i]),
                    None => seen.then_some(0.0),
                })
                .collect(),
        }
    }
}

/// A row's residual, its gradient in `(x, y, z)` and the residual
/// Hessian's `(xx, yy, zz, xy, xz, yz)`; the bias, if any, enters with
/// coefficient −1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Terms {
    pub residual: f64,
    pub grad: [f64; 3],
    pub hess: [f64; 6],
}

/// The surface `z = ζ(x, y)` of constant ellipsoid height at a point:
/// `ζ`, `(ζ_x, ζ_y)` and `(ζ_xx, ζ_yy, ζ_xy)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SurfacePoint {
    pub z: f64,
    pub grad: [f64; 2],
    pub hess: [f64; 3],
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
struct TargetAt {
    r: Vector3<f64>,
    big_r: f64,
    inv_r: f64,
    inv_r3: f64,
    surface: Option<SurfacePoint>,
}

impl TargetAt {
    #[inline]
    fn new(r: &Vector3<f64>) -> Self {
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
    fn of(u: &DetectionUnknowns, p: usize, x: &[f64]) -> Self {
        match u.surface_in(p, x) {
            Some(s) => {
                let i = u.position_indices(p).start;
                Self::at_surface(&Vector3::new(x[i], x[i + 1], s.z), s)
            }
            None => Self::new(&u.position(p, x)),
        }
    }

    /// At `r` on the surface point `s`.
    fn at_surface(r: &Vector3<f64>, s: SurfacePoint) -> Self {
        Self {
            surface: Some(s),
            ..Self::new(r)
        }
    }
}

/// How the noise of one of a target's linear equations scales.
#[derive(Debug, Clone, Copy)]
enum EquationNoise {
    /// A range sum, with `u − δ`: σ_u times `2(u − δ − R)`.
    Range(f64),
    /// An angle: σ times `R`.
    Angle,
    /// An altitude or a prior: σ itself.
    Fixed,
}

/// One of a target's pseudo-linear equations with the biases held:
/// `aᵀ(x, y, z, R) = rhs`, from a row of variance `variance`.
#[derive(Debug, Clone, Copy)]
struct TargetEquation {
    a: Vector4<f64>,
    rhs: f64,
    variance: f64,
    noise: EquationNoise,
}

impl TargetEquation {
    /// The equation's noise σ at the range `big_r`.
    fn std_at(&self, big_r: f64) -> f64 {
        let sd = self.variance.sqrt();
        match self.noise {
            EquationNoise::Range(v) => (2.0 * (v - big_r)).abs().max(1e-3 * big_r) * sd,
            EquationNoise::Angle => big_r * sd,
            EquationNoise::Fixed => sd,
        }
    }
}

/// The variance (m²) of the row `z = z₀` that states a known height
/// among a target's linear equations: a millimetre, tight against range
/// rows whose noise is metres at these ranges, loose enough to keep the
/// normal equations well conditioned.
const KNOWN_HEIGHT_VARIANCE: f64 = 1e-6;

/// The exact model of a case.
#[derive(Debug, Clone)]
pub(crate) struct DetectionModel<'a> {
    case: &'a Detections,
    pub unknowns: DetectionUnknowns,
    /// Transmitters relative to the receiver.
    q: Vec<Vector3<f64>>,
    rows: Vec<RowSpec>,
    /// Target `p`'s rows are `block_rows[p]..block_rows[p + 1]`.
    block_rows: Vec<usize>,
}

impl<'a> DetectionModel<'a> {
    /// The estimator's model: spent angles left out.
    pub fn new(case: &'a Detections) -> Self {
        Self::build(case, false)
    }

    /// The full model: every row present, every bias an unknown.
    #[cfg(test)]
    pub fn with_spent_rows(case: &'a Detections) -> Self {
        Self::build(case, true)
    }

    fn build(case: &'a Detections, keep_spent: bool) -> Self {
        let unknowns = DetectionUnknowns::new(case, keep_spent);
        let rx = *case.receiver();
        let mut rows = Vec::new();
        let mut block_rows = Vec::with_capacity(case.target_count() + 1);
        for (p, t) in case.targets().iter().enumerate() {
            block_rows.push(rows.len());
            let kept = |kind| keep_spent || !unknowns.spent(p, kind);
            if let Some(a) = t.azimuth.filter(|_| kept(Kind::Azimuth)) {
                rows.push(RowSpec {
                    kind: Kind::Azimuth,
                    value: wrap_angle(a.value),
                    variance: a.std * a.std,
                });
            }
            if let Some(e) = t.elevation.filter(|_| kept(Kind::Elevation)) {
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
            for (m, u) in t.bistatic_range.iter().enumerate() {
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
        Self {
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

    pub fn case(&self) -> &Detections {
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

    /// The row's terms at the relative position `r` with bias `bias`.
    #[inline]
    pub fn terms(&self, spec: &RowSpec, r: &Vector3<f64>, bias: f64) -> Terms {
        self.terms_at(spec, &TargetAt::new(r), bias)
    }

    /// [`terms`](Self::terms) with the target's `‖r‖` and its powers
    /// computed once for all its rows; on a surface that holds the target,
    /// in `(x, y)` through it.
    #[inline]
    fn terms_at(&self, spec: &RowSpec, at: &TargetAt, bias: f64) -> Terms {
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

    /// Target `p`'s robust cost `Σ ρ(res/σ)` at `r` with the biases of
    /// `x` (rows as in [`target_cost`](Self::target_cost)).
    pub fn target_robust_cost(&self, p: usize, r: &Vector3<f64>, x: &[f64], loss: Loss) -> f64 {
        self.target_rows(p)
            .iter()
            .filter(|s| !self.unknowns.own_angle_bias(p, s.kind))
            .map(|s| {
                let b = self.bias_of(p, s.kind).map_or(0.0, |i| x[i]);
                loss.rho(self.terms(s, r, b).residual / s.variance.sqrt())
            })
            .sum()
    }

    /// Target `p`'s position fitted alone under a robust loss, the biases
    /// of `x` held: IRLS rounds of [`fit_target`](Self::fit_target).
    /// Returns the position and its robust cost.
    pub fn fit_target_robust(
        &self,
        p: usize,
        start: Vector3<f64>,
        x: &[f64],
        loss: Loss,
    ) -> (Vector3<f64>, f64) {
        let mut r = start;
        let mut weights = vec![1.0; self.target_rows(p).len()];
        for _ in 0..6 {
            for (w, s) in weights.iter_mut().zip(self.target_rows(p)) {
                let b = self.bias_of(p, s.kind).map_or(0.0, |i| x[i]);
                *w = loss.weight(self.terms(s, &r, b).residual / s.variance.sqrt());
            }
            r = self.fit_target_weighted(p, r, x, 30, Some(&weights)).0;
        }
        (r, self.target_robust_cost(p, &r, x, loss))
    }

    /// Target `p`'s pseudo-linear equations with the biases of `x` held,
    /// which are then exactly linear in `(x, y, z, R)` (docs/radar.md §9):
    /// `2qᵀr − 2(u − δ)R = d² − (u − δ)²`, `z − R sin φ′ = 0`,
    /// `sin θ′ x − cos θ′ y = 0`, `z = a`, a prior's `r_k = k`; a height
    /// that is known (a 2D case, an exact altitude) is a row `z = z₀` of
    /// variance [`KNOWN_HEIGHT_VARIANCE`]. `None` for an exact reference.
    fn target_equations(&self, p: usize, x: &[f64]) -> Option<Vec<TargetEquation>> {
        let known_height = match self.unknowns.position_count(p) {
            3 => None,
            // On a surface, its height under the horizontal position of `x`.
            2 => Some(self.unknowns.position(p, x).z),
            _ => return None,
        };
        let mut out = Vec::new();
        if let Some(z) = known_height {
            out.push(TargetEquation {
                a: Vector4::new(0.0, 0.0, 1.0, 0.0),
                rhs: z,
                variance: KNOWN_HEIGHT_VARIANCE,
                noise: EquationNoise::Fixed,
            });
        }
        for s in self.target_rows(p) {
            if self.unknowns.own_angle_bias(p, s.kind) {
                continue;
            }
            let b = self.bias_of(p, s.kind).map_or(0.0, |i| x[i]);
            let (a, rhs, noise) = match s.kind {
                Kind::Range(m) => {
                    let (q, v) = (self.q[m], s.value - b);
                    (
                        Vector4::new(2.0 * q.x, 2.0 * q.y, 2.0 * q.z, -2.0 * v),
                        q.norm_squared() - v * v,
                        EquationNoise::Range(v),
                    )
                }
                Kind::Elevation => (
                    Vector4::new(0.0, 0.0, 1.0, -(s.value - b).sin()),
                    0.0,
                    EquationNoise::Angle,
                ),
                Kind::Azimuth => {
                    let (sn, cs) = (s.value - b).sin_cos();
                    (Vector4::new(sn, -cs, 0.0, 0.0), 0.0, EquationNoise::Angle)
                }
                Kind::Altitude => (
                    Vector4::new(0.0, 0.0, 1.0, 0.0),
                    self.altitude_as_z(s.value),
                    EquationNoise::Fixed,
                ),
                Kind::Prior(k) => {
                    let mut a = Vector4::zeros();
                    a[k] = 1.0;
                    (a, s.value, EquationNoise::Fixed)
                }
            };
            out.push(TargetEquation {
                a,
                rhs,
                variance: s.variance,
                noise,
            });
        }
        Some(out)
    }

    /// A robust start for target `p` alone, the biases of `x` held: IRLS
    /// under `loss` on its exactly linear equations
    /// ([`target_equations`](Self::target_equations); weights on their
    /// first-order whitened residuals) needs no start. `None` for an exact
    /// reference or with too few rows.
    pub fn linear_target_start(&self, p: usize, x: &[f64], loss: Loss) -> Option<Vector3<f64>> {
        let rows = self.target_equations(p, x)?;
        if rows.len() < 5 {
            return None;
        }
        let mut sol = Vector4::<f64>::zeros();
        let mut weights = vec![1.0; rows.len()];
        for round in 0..20 {
            // The first round unweighted; then each equation's σ at the
            // current range.
            let big_r = sol[3].abs().max(1.0);
            let (mut ata, mut atb) = (Matrix4::<f64>::zeros(), Vector4::<f64>::zeros());
            for (row, w) in rows.iter().zip(&weights) {
                let s = if round == 0 { 1.0 } else { row.std_at(big_r) };
                let wt = w / (s * s);
                ata += row.a * row.a.transpose() * wt;
                atb += row.a * (row.rhs * wt);
            }
            let next = ata.cholesky()?.solve(&atb);
            if !next.iter().all(|v| v.is_finite()) {
                return None;
            }
            sol = next;
            let big_r = sol[3].abs().max(1.0);
            let e: Vec<f64> = rows
                .iter()
                .map(|row| (row.a.dot(&sol) - row.rhs) / row.std_at(big_r))
                .collect();
            let mut abs: Vec<f64> = e.iter().map(|v| v.abs()).collect();
            let mad = (1.4826 * median(&mut abs).unwrap_or(0.0)).max(1.0);
            for (w, e) in weights.iter_mut().zip(&e) {
                *w = loss.weight(e / mad);
            }
        }
        Some(Vector3::new(sol[0], sol[1], sol[2]))
    }

    /// A start for target `p` alone, the biases of `x` held, that survives
    /// any number of bad range sums short of all but three: every minimal
    /// set of range sums (with the angle, altitude and prior rows) solves
    /// its exactly linear equations
    /// ([`target_equations`](Self::target_equations)); the position with
    /// the least robust cost over every row wins (RANSAC without the
    /// randomness: a target has at most a few hundred such sets). `None`
    /// for an exact reference or with too few rows.
    pub fn minimal_sets_start(&self, p: usize, x: &[f64], loss: Loss) -> Option<(Vector3<f64>, f64)> {
        let rows = self.target_equations(p, x)?;
        // Each equation weighted by its inverse variance: a range sum's
        // noise is 2(u − δ − R)σ_u ≈ (u − δ)σ_u, an angle's Rσ with R about
        // half the range sum.
        let scale = rows
            .iter()
            .filter_map(|r| match r.noise {
                EquationNoise::Range(v) => Some(0.5 * v),
                _ => None,
            })
            .fold(0.0, f64::max);
        let weight = |r: &TargetEquation| {
            let sd = r.variance.sqrt();
            match r.noise {
                EquationNoise::Range(v) => 1.0 / (v * sd).powi(2),
                EquationNoise::Angle => 1.0 / (scale * sd).powi(2),
                EquationNoise::Fixed => 1.0 / r.variance,
            }
        };
        let (ranges, others): (Vec<_>, Vec<_>) = rows
            .iter()
            .map(|r| (r.a, r.rhs, weight(r), matches!(r.noise, EquationNoise::Range(_))))
            .partition(|r| r.3);
        // Four range sums fix (x, y, z, R) alone, three with a known
        // height; fewer with the other rows where there are not more.
        let alone = if self.unknowns.position_count(p) == 2 {
            3
        } else {
            4
        };
        let k = if ranges.len() > alone {
            alone
        } else {
            alone.saturating_sub(others.len()).max(1)
        };
        if ranges.len() < k + 1 {
            return None;
        }
        let mut best: Option<(Vector3<f64>, f64)> = None;
        let mut pick: Vec<usize> = (0..k).collect();
        loop {
            let (mut ata, mut atb) = (Matrix4::<f64>::zeros(), Vector4::<f64>::zeros());
            for (a, rhs, w, _) in pick.iter().map(|&i| &ranges[i]).chain(&others) {
                ata += a * a.transpose() * *w;
                atb += a * (rhs * w);
            }
            if let Some(sol) = ata.cholesky().map(|c| c.solve(&atb)) {
                let r = Vector3::new(sol[0], sol[1], sol[2]);
                if r.iter().all(|v| v.is_finite()) {
                    let cost = self.target_robust_cost(p, &r, x, loss);
                    if cost.is_finite() && best.is_none_or(|b| cost < b.1) {
                        best = Some((r, cost));
                    }
                }
            }
            // The next k-subset in lexicographic order.
            let n = ranges.len();
            let Some(i) = (0..k).rev().find(|&i| pick[i] < n - k + i) else {
                break;
            };
            pick[i] += 1;
            for j in i + 1..k {
                pick[j] = pick[j - 1] + 1;
            }
        }
        best
    }

    /// Target `p`'s position fitted alone, the biases of `x` held, by a
    /// forward search over its rows: fit, set aside the worst row while
    /// one is beyond `gate` σ (keeping one more row than unknowns), fit
    /// again. Returns the position and its robust cost over every row.
    pub fn fit_target_search(
        &self,
        p: usize,
        start: Vector3<f64>,
        x: &[f64],
        gate: f64,
        loss: Loss,
    ) -> (Vector3<f64>, f64) {
        let rows = self.target_rows(p);
        let mut weights = vec![1.0; rows.len()];
        let mut active = rows
            .iter()
            .filter(|s| !self.unknowns.own_angle_bias(p, s.kind))
            .count();
        let mut r = start;
        loop {
            r = self.fit_target_weighted(p, r, x, 30, Some(&weights)).0;
            if active <= self.unknowns.position_count(p) + 1 {
                break;
            }
            let worst = rows
                .iter()
                .enumerate()
                .filter(|(j, s)| weights[*j] > 0.0 && !self.unknowns.own_angle_bias(p, s.kind))
                .map(|(j, s)| {
                    let b = self.bias_of(p, s.kind).map_or(0.0, |i| x[i]);
                    (j, (self.terms(s, &r, b).residual / s.variance.sqrt()).abs())
                })
                .max_by(|a, b| a.1.total_cmp(&b.1));
            match worst {
                Some((j, e)) if e > gate => {
                    weights[j] = 0.0;
                    active -= 1;
                }
                _ => break,
            }
        }
        (r, self.target_robust_cost(p, &r, x, loss))
    }

    /// Target `p`'s cost `Σ res²/σ²` at relative position `r` with the
    /// biases of `x`, over the rows that bear on its position (not those
    /// spent on its own angle biases).
    pub fn target_cost(&self, p: usize, r: &Vector3<f64>, x: &[f64]) -> f64 {
        self.target_rows(p)
            .iter()
            .filter(|s| !self.unknowns.own_angle_bias(p, s.kind))
            .map(|s| {
                let b = self.bias_of(p, s.kind).map_or(0.0, |i| x[i]);
                let res = self.terms(s, r, b).residual;
                res * res / s.variance
            })
            .sum()
    }

    /// Levenberg–Marquardt on target `p`'s position alone, every bias
    /// held at `x`: the rows spent on its own angle biases are left out.
    /// Returns the relative position and its cost.
    pub fn fit_target(
        &self,
        p: usize,
        start: Vector3<f64>,
        x: &[f64],
        iterations: usize,
    ) -> (Vector3<f64>, f64) {
        self.fit_target_weighted(p, start, x, iterations, None)
    }

    /// Target `p`'s cost with its rows weighted by `weights` (one per row
    /// of the target; `None`: 1).
    fn weighted_target_cost(&self, p: usize, r: &Vector3<f64>, x: &[f64], weights: Option<&[f64]>) -> f64 {
        self.target_rows(p)
            .iter()
            .enumerate()
            .filter(|(_, s)| !self.unknowns.own_angle_bias(p, s.kind))
            .map(|(j, s)| {
                let b = self.bias_of(p, s.kind).map_or(0.0, |i| x[i]);
                let res = self.terms(s, r, b).residual;
                weights.map_or(1.0, |w| w[j]) * res * res / s.variance
            })
            .sum()
    }

    /// [`fit_target`](Self::fit_target) with target `p`'s rows weighted.
    fn fit_target_weighted(
        &self,
        p: usize,
        start: Vector3<f64>,
        x: &[f64],
        iterations: usize,
        weights: Option<&[f64]>,
    ) -> (Vector3<f64>, f64) {
        let n = self.unknowns.position_count(p);
        if n == 0 {
            let r = self.unknowns.position(p, x);
            return (r, self.weighted_target_cost(p, &r, x, weights));
        }
        let (mut r, mut held) = self.unknowns.complete_at(p, start);
        let surface = self.unknowns.on_surface(p);
        let mut cost = self.weighted_target_cost(p, &r, x, weights);
        if !cost.is_finite() {
            return (r, f64::INFINITY);
        }
        let mut mu = 1e-3;
        for _ in 0..iterations {
            let (mut jtj, mut jtr) = (Matrix3::<f64>::zeros(), Vector3::<f64>::zeros());
            let at = match held {
                Some(sp) => TargetAt::at_surface(&r, sp),
                None => TargetAt::new(&r),
            };
            for (j, s) in self.target_rows(p).iter().enumerate() {
                if self.unknowns.own_angle_bias(p, s.kind) {
                    continue;
                }
                let b = self.bias_of(p, s.kind).map_or(0.0, |i| x[i]);
                let t = self.terms_at(s, &at, b);
                let g = Vector3::from(t.grad);
                let w = weights.map_or(1.0, |w| w[j]) / s.variance;
                jtj += g * g.transpose() * w;
                jtr += g * (t.residual * w);
            }
            if n == 2 {
                jtj[(2, 2)] = 1.0;
                jtj[(0, 2)] = 0.0;
                jtj[(2, 0)] = 0.0;
                jtj[(1, 2)] = 0.0;
                jtj[(2, 1)] = 0.0;
                jtr.z = 0.0;
            }
            let mut improved = false;
            while mu < 1e12 {
                let mut a = jtj;
                for k in 0..3 {
                    a[(k, k)] += mu * jtj[(k, k)].max(1e-300);
                }
                let Some(step) = a.cholesky().map(|c| c.solve(&(-jtr))) else {
                    mu *= 10.0;
                    continue;
                };
                let (trial, trial_held) = if surface {
                    self.unknowns.complete_at(p, r + step)
                } else {
                    (r + step, None)
                };
                let c = self.weighted_target_cost(p, &trial, x, weights);
                if c.is_finite() && c < cost {
                    let done = cost - c <= 1e-12 * (1.0 + cost) || step.norm() <= 1e-9 * (1.0 + r.norm());
                    (r, held) = (trial, trial_held);
                    cost = c;
                    mu = (mu * 0.3).max(1e-12);
                    improved = !done;
                    break;
                }
                mu *= 10.0;
            }
            if !improved {
                break;
            }
        }
        (r, cost)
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

impl SeparableProblem for DetectionModel<'_> {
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
        let at = TargetAt::of(&self.unknowns, p, x);
        self.push(p, &self.rows[row], &at, x, out);
    }

    fn blocks(&self) -> Option<&dyn BlockProblem> {
        Some(self)
    }
}

impl BlockProblem for DetectionModel<'_> {
    fn block_rows(&self, p: usize) -> std::ops::Range<usize> {
        self.block_rows[p]..self.block_rows[p + 1]
    }

    fn evaluate_block(&self, p: usize, x: &[f64], out: &mut RowWriter<'_>) {
        let at = TargetAt::of(&self.unknowns, p, x);
        for spec in self.target_rows(p) {
            self.push(p, spec, &at, x, out);
        }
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
