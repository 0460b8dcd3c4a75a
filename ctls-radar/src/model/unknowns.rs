//! Where every unknown of a case lives in the parameter vector, and what
//! each row measures.

use ctls_core::ParameterLayout;
use nalgebra::Vector3;

use crate::case::{Altitude, AngleBias, Case, Dimension, Point, RangeBias, State, Target};
use crate::geodesy::{Enu, WGS84_A};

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
pub(crate) struct Unknowns {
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
    case: &Case,
    model: AngleBias,
    has: impl Fn(&Target) -> bool,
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

impl Unknowns {
    pub fn new(case: &Case, keep_spent: bool) -> Self {
        let b = case.biases();
        let rx = *case.receiver();
        let np = case.target_count();
        let (az_group, az_count) = angle_groups(case, b.azimuth, |t| t.sighting().azimuth.is_some());
        let (el_group, el_count) = angle_groups(case, b.elevation, |t| t.sighting().elevation.is_some());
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
            let az = own(b.azimuth, az_group[p], &az_count, t.sighting().azimuth.is_some());
            let el = own(
                b.elevation,
                el_group[p],
                &el_count,
                t.sighting().elevation.is_some(),
            );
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
    /// The index of target `p`'s first unknown.
    #[inline]
    pub fn block_start(&self, p: usize) -> usize {
        self.block_start[p]
    }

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

    pub fn pack(&self, state: &State, receiver: &Point) -> Vec<f64> {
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

    pub fn unpack(&self, x: &[f64], receiver: &Point) -> State {
        let np = self.targets();
        let mut positions: Vec<Point> = (0..np).map(|p| self.position(p, x) + receiver).collect();
        if self.dimension == Dimension::Two {
            for r in &mut positions {
                r.z = 0.0;
            }
        }
        let bias = |i: Option<usize>| i.map_or(0.0, |i| x[i]);
        State {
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

/// The surface `z = ζ(x, y)` of constant ellipsoid height at a point:
/// `ζ`, `(ζ_x, ζ_y)` and `(ζ_xx, ζ_yy, ζ_xy)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SurfacePoint {
    pub z: f64,
    pub grad: [f64; 2],
    pub hess: [f64; 3],
}
