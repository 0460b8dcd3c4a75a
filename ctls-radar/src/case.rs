//! A case: the receiver, the illuminators, each target's measurements
//! (each optional, each with its standard deviation) indexed by receiver
//! and transmitter, and the bias model; and a state of positions and
//! biases.
//!
//! The seed paper's case is the special one: a plane, one receiver, every
//! target seen by every illuminator with an azimuth, one noise level per
//! kind ([`Case::is_regular`]).

use nalgebra::Vector3;

use crate::error::{Result, invalid};
use crate::geodesy::Enu;

/// A position, metres (`z = 0` in a 2D case).
pub type Point = Vector3<f64>;

/// Wraps an angle to `(−π, π]`.
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let w = a.rem_euclid(TAU);
    if w > PI { w - TAU } else { w }
}

/// `√(x² + y²)`. `hypot` guards against overflow and underflow of the
/// squares at several times the cost; ranges in metres are nowhere near
/// either limit, and outside them `hypot` takes over.
#[inline]
pub(crate) fn norm2(x: f64, y: f64) -> f64 {
    let r2 = x * x + y * y;
    if r2 > 1e-290 && r2 < 1e290 {
        r2.sqrt()
    } else {
        x.hypot(y)
    }
}

/// The dimension of a case: every position in it has this many
/// coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Dimension {
    /// `[x, y]`.
    Two,
    /// `[x, y, z]`.
    Three,
}

impl Dimension {
    /// 2 or 3.
    pub fn count(self) -> usize {
        match self {
            Self::Two => 2,
            Self::Three => 3,
        }
    }
}

/// One measured value and its noise standard deviation (same unit).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measured {
    /// The value, biases and noise included.
    pub value: f64,
    /// Its noise standard deviation (> 0).
    pub std: f64,
}

impl Measured {
    /// A value with its standard deviation.
    pub fn new(value: f64, std: f64) -> Self {
        Self { value, std }
    }
}

/// A target's known or measured height (its `z`, m, in the case's frame;
/// under a geodetic frame its height above the ellipsoid).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Altitude {
    /// Known exactly: the target has two position unknowns.
    Exact(f64),
    /// Measured with a standard deviation: one more measurement.
    Measured(Measured),
}

/// A target of known position (an aircraft reporting ADS-B, a
/// calibration beacon): its measurements inform the biases.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    /// Its position in the case's frame (`z = 0` in 2D).
    pub position: Point,
    /// One σ for every axis (m): `None` is exact (the position is not an
    /// unknown), else a prior on it.
    pub std: Option<f64>,
}

/// How the azimuth (or elevation) biases are shared.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub enum AngleBias {
    /// One bias per target (the seed paper's): the angle is spent on it,
    /// and cannot improve the position.
    #[default]
    PerTarget,
    /// One bias per track: targets with the same
    /// [`track`](Target::track) share it (one aircraft seen over many
    /// scans).
    PerTrack,
    /// One bias for every target (a misaligned antenna).
    Common,
    /// No bias.
    None,
}

/// Which range-sum biases are unknown.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub enum RangeBias {
    /// One bias per illuminator (clock offset, reference-path error), as
    /// in the seed paper.
    #[default]
    PerTransmitter,
    /// No range bias.
    None,
}

/// The unknown biases of a case.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct BiasModel {
    /// Azimuth biases (default per target, the paper's).
    pub azimuth: AngleBias,
    /// Elevation biases (default none).
    pub elevation: AngleBias,
    /// Range-sum biases (default per transmitter).
    pub range: RangeBias,
}

impl BiasModel {
    /// The seed paper's model: per-target azimuth biases, per-transmitter
    /// range biases, no elevation bias.
    pub const PAPER: Self = Self {
        azimuth: AngleBias::PerTarget,
        elevation: AngleBias::None,
        range: RangeBias::PerTransmitter,
    };

    /// Azimuth and range biases as given, no elevation bias.
    pub fn new(azimuth: AngleBias, range: RangeBias) -> Self {
        Self {
            azimuth,
            elevation: AngleBias::None,
            range,
        }
    }
}

/// What one receiver measured of one target; `None` is a measurement not
/// made.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Sighting {
    /// Azimuth in the receiver's horizontal plane (rad, counter-clockwise
    /// from +x, any 2π branch).
    pub azimuth: Option<Measured>,
    /// Elevation above the receiver's horizontal plane (rad, 3D only).
    pub elevation: Option<Measured>,
    /// The `M` range sums `‖r − q_m‖ + ‖r − receiver‖` (m), `None` where
    /// the target was not detected on that illuminator.
    pub bistatic_range: Vec<Option<Measured>>,
}

/// One target: what each receiver measured of it, and what is known of it
/// whoever measured it.
#[derive(Debug, Clone, PartialEq)]
pub struct Target {
    /// One sighting per receiver, in the case's receiver order.
    pub sightings: Vec<Sighting>,
    /// Height (3D only).
    pub altitude: Option<Altitude>,
    /// The track it belongs to (targets of one track share its angle
    /// biases under [`AngleBias::PerTrack`]).
    pub track: Option<String>,
    /// When it was seen (s): informational.
    pub time: Option<f64>,
    /// A known position, making it a reference target.
    pub reference: Option<Reference>,
}

impl Target {
    /// A target seen by a single receiver, with no altitude, track, time
    /// or reference.
    pub fn seen(sighting: Sighting) -> Self {
        Self {
            sightings: vec![sighting],
            altitude: None,
            track: None,
            time: None,
            reference: None,
        }
    }

    /// What the first (in a single-receiver case, the only) receiver
    /// measured.
    ///
    /// # Panics
    /// On a target without sightings, which [`Case::new`] rejects.
    pub fn sighting(&self) -> &Sighting {
        &self.sightings[0]
    }
}

/// A validated case.
#[derive(Debug, Clone, PartialEq)]
pub struct Case {
    /// Under a geodetic frame: the ENU frame of the case's coordinates, in
    /// which a measured altitude is a height above the WGS84 ellipsoid.
    surface: Option<Enu>,
    dimension: Dimension,
    receivers: Vec<Point>,
    transmitters: Vec<Point>,
    targets: Vec<Target>,
    biases: BiasModel,
}

fn finite(field: impl FnOnce() -> String, v: f64) -> Result<f64> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(invalid(field(), format!("must be a finite number, got {v}")))
    }
}

fn positive_std(field: impl FnOnce() -> String, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(
            field(),
            format!("must be a positive finite number, got {v}"),
        ))
    }
}

impl Case {
    /// The same case with target `p` held at `at`: an exact reference
    /// there, its measurements kept (the fit of every other unknown with
    /// that target at one of its images).
    pub(crate) fn with_target_held(&self, p: usize, at: Point) -> Self {
        let mut held = self.clone();
        held.targets[p].reference = Some(Reference {
            position: at,
            std: None,
        });
        held
    }

    /// Checks and stores a case. Positions are in the case's frame (`z =
    /// 0` in 2D). Errors name the offending field as the JSON contract
    /// does (`targets[1].bistatic_range[3]`).
    pub fn new(
        dimension: Dimension,
        receivers: Vec<Point>,
        transmitters: Vec<Point>,
        targets: Vec<Target>,
        biases: BiasModel,
    ) -> Result<Self> {
        let d = dimension.count();
        match receivers.len() {
            0 => return Err(invalid("receiver", "a case needs a receiver")),
            1 => {}
            n => {
                return Err(invalid(
                    "receivers",
                    format!(
                        "{n} receivers: networks of receivers (contract version 3) are not implemented yet"
                    ),
                ));
            }
        }
        for (n, s) in receivers.iter().enumerate() {
            for k in 0..d {
                finite(|| receiver_field(n, k), s[k])?;
            }
        }
        if transmitters.is_empty() {
            return Err(invalid("transmitters", "at least one transmitter is required"));
        }
        for (m, q) in transmitters.iter().enumerate() {
            for k in 0..d {
                finite(|| format!("transmitters[{m}][{k}]"), q[k])?;
            }
        }
        let flat = |v: &Point| dimension == Dimension::Three || v.z == 0.0;
        if !receivers.iter().all(flat) || !transmitters.iter().all(flat) {
            return Err(invalid("receiver", "a 2D case has z = 0 everywhere"));
        }
        if targets.is_empty() {
            return Err(invalid("targets", "at least one target is required"));
        }
        let nm = transmitters.len();
        let per_track = [biases.azimuth, biases.elevation].contains(&AngleBias::PerTrack);
        for (p, t) in targets.iter().enumerate() {
            let field = |name: &str| format!("targets[{p}].{name}");
            if t.sightings.len() != receivers.len() {
                return Err(invalid(
                    field("sightings"),
                    format!(
                        "expected {} (one per receiver), got {}",
                        receivers.len(),
                        t.sightings.len()
                    ),
                ));
            }
            for s in &t.sightings {
                if let Some(a) = s.azimuth {
                    finite(|| field("azimuth"), a.value)?;
                    positive_std(|| field("azimuth_std"), a.std)?;
                }
                if let Some(e) = s.elevation {
                    if dimension == Dimension::Two {
                        return Err(invalid(field("elevation"), "an elevation needs a 3D case"));
                    }
                    finite(|| field("elevation"), e.value)?;
                    if e.value.abs() > std::f64::consts::FRAC_PI_2 {
                        return Err(invalid(
                            field("elevation"),
                            format!("must lie in [−π/2, π/2], got {}", e.value),
                        ));
                    }
                    positive_std(|| field("elevation_std"), e.std)?;
                }
                if s.bistatic_range.len() != nm {
                    return Err(invalid(
                        field("bistatic_range"),
                        format!(
                            "expected {nm} values (one per transmitter, null where missing), got {}",
                            s.bistatic_range.len()
                        ),
                    ));
                }
                for (m, u) in s.bistatic_range.iter().enumerate() {
                    if let Some(u) = u {
                        finite(|| format!("targets[{p}].bistatic_range[{m}]"), u.value)?;
                        positive_std(|| format!("targets[{p}].bistatic_range_std[{m}]"), u.std)?;
                    }
                }
            }
            match t.altitude {
                Some(_) if dimension == Dimension::Two => {
                    return Err(invalid(field("altitude"), "an altitude needs a 3D case"));
                }
                Some(Altitude::Exact(z)) => {
                    finite(|| field("altitude"), z)?;
                }
                Some(Altitude::Measured(a)) => {
                    finite(|| field("altitude"), a.value)?;
                    positive_std(|| field("altitude_std"), a.std)?;
                }
                None => {}
            }
            if per_track && t.track.is_none() {
                return Err(invalid(
                    field("track"),
                    "is required: the bias model is per_track",
                ));
            }
            if let Some(t) = t.time {
                finite(|| field("time"), t)?;
            }
            if let Some(r) = &t.reference {
                for k in 0..d {
                    finite(|| format!("targets[{p}].known_position[{k}]"), r.position[k])?;
                }
                if !flat(&r.position) {
                    return Err(invalid(field("known_position"), "a 2D case has z = 0 everywhere"));
                }
                if let Some(s) = r.std {
                    positive_std(|| field("known_position_std"), s)?;
                }
            }
        }
        if dimension == Dimension::Two && biases.elevation != AngleBias::None {
            return Err(invalid(
                "bias_model.elevation",
                "a 2D case has no elevations (give [x, y, z] positions)",
            ));
        }
        Ok(Self {
            surface: None,
            dimension,
            receivers,
            transmitters,
            targets,
            biases,
        })
    }

    /// The seed paper's kind of case: one receiver in the plane, every
    /// target with an azimuth and a range sum on every transmitter, one
    /// noise level for every azimuth and one for every range sum.
    /// `azimuths[p]`, `ranges[p][m]`.
    pub fn planar(
        receiver: [f64; 2],
        transmitters: &[[f64; 2]],
        azimuths: &[f64],
        ranges: &[Vec<f64>],
        (azimuth_std, range_std): (f64, f64),
        biases: BiasModel,
    ) -> Result<Self> {
        if azimuths.len() != ranges.len() {
            return Err(invalid(
                "targets",
                "one azimuth and one list of range sums per target",
            ));
        }
        let lift = |p: &[f64; 2]| Point::new(p[0], p[1], 0.0);
        let targets = azimuths
            .iter()
            .zip(ranges)
            .map(|(&a, u)| {
                Target::seen(Sighting {
                    azimuth: Some(Measured::new(a, azimuth_std)),
                    elevation: None,
                    bistatic_range: u.iter().map(|&u| Some(Measured::new(u, range_std))).collect(),
                })
            })
            .collect();
        Self::new(
            Dimension::Two,
            vec![lift(&receiver)],
            transmitters.iter().map(lift).collect(),
            targets,
            biases,
        )
    }

    /// The case's dimension.
    pub fn dimension(&self) -> Dimension {
        self.dimension
    }

    /// The receiver (the first, in a single-receiver case the only one).
    pub fn receiver(&self) -> &Point {
        &self.receivers[0]
    }

    /// The receivers.
    pub fn receivers(&self) -> &[Point] {
        &self.receivers
    }

    /// The transmitters `q₁ … q_M`.
    pub fn transmitters(&self) -> &[Point] {
        &self.transmitters
    }

    /// The targets' measurements.
    pub fn targets(&self) -> &[Target] {
        &self.targets
    }

    /// The bias model.
    pub fn biases(&self) -> BiasModel {
        self.biases
    }

    /// Number of targets `P`.
    pub fn target_count(&self) -> usize {
        self.targets.len()
    }

    /// Number of transmitters `M`.
    pub fn transmitter_count(&self) -> usize {
        self.transmitters.len()
    }

    /// The same measurements under another bias model.
    ///
    /// # Errors
    /// A model the case cannot carry (elevation biases in 2D, per-track
    /// biases without tracks).
    pub fn with_biases(&self, biases: BiasModel) -> Result<Self> {
        let mut c = Self::new(
            self.dimension,
            self.receivers.clone(),
            self.transmitters.clone(),
            self.targets.clone(),
            biases,
        )?;
        c.surface = self.surface;
        Ok(c)
    }

    /// The same case without its angles (and hence without angle biases):
    /// what the range sums alone determine.
    pub fn without_angles(&self) -> Self {
        let mut c = self.clone();
        for t in &mut c.targets {
            for s in &mut t.sightings {
                s.azimuth = None;
                s.elevation = None;
            }
        }
        c.biases.azimuth = AngleBias::None;
        c.biases.elevation = AngleBias::None;
        c
    }

    /// Whether the case is of the seed paper's kind (see [`Case::planar`]):
    /// what the paper's pipeline can run on.
    pub fn is_regular(&self) -> bool {
        let first = &self.targets[0].sighting();
        let (Some(a0), Some(Some(u0))) = (first.azimuth, first.bistatic_range.first()) else {
            return false;
        };
        self.dimension == Dimension::Two
            && self.receivers.len() == 1
            && self.surface.is_none()
            && self.biases.azimuth != AngleBias::PerTrack
            && self.targets.iter().all(|t| {
                let s = t.sighting();
                t.altitude.is_none()
                    && t.reference.is_none()
                    && s.elevation.is_none()
                    && s.azimuth.is_some_and(|a| a.std.to_bits() == a0.std.to_bits())
                    && s.bistatic_range
                        .iter()
                        .all(|u| u.is_some_and(|u| u.std.to_bits() == u0.std.to_bits()))
            })
    }

    /// Whether transmitter `m` has a range sum from some target (only then
    /// has it a range-bias unknown).
    pub fn transmitter_seen(&self, m: usize) -> bool {
        self.targets
            .iter()
            .any(|t| t.sightings.iter().any(|s| s.bistatic_range[m].is_some()))
    }

    /// The measurements a noise-free target at `truth` would give, on the
    /// pattern (and with the standard deviations) of `self`: what the
    /// Cramér–Rao bound is evaluated on. Angles are `atan2` of the truth
    /// plus the bias, unwrapped (any 2π branch is valid).
    pub fn noise_free(&self, truth: &State) -> Result<Self> {
        truth.check(self)?;
        let mut out = self.clone();
        for (p, t) in out.targets.iter_mut().enumerate() {
            let r = truth.positions[p];
            let (az, el) = self.angles_of(&r);
            for s in &mut t.sightings {
                if let Some(a) = &mut s.azimuth {
                    a.value = az + truth.azimuth_bias[p];
                }
                if let Some(e) = &mut s.elevation {
                    e.value = el + truth.elevation_bias[p];
                }
                for (m, u) in s.bistatic_range.iter_mut().enumerate() {
                    if let Some(u) = u {
                        u.value = self.bistatic_range(&r, m) + truth.range_bias[m].unwrap_or(0.0);
                    }
                }
            }
            if let Some(known) = &mut t.reference {
                known.position = r;
            }
            match &mut t.altitude {
                Some(Altitude::Exact(z)) => *z = self.height_of(&r),
                Some(Altitude::Measured(a)) => a.value = self.height_of(&r),
                None => {}
            }
        }
        Ok(out)
    }

    /// `‖r − q_m‖ + ‖r − receiver‖`.
    pub fn bistatic_range(&self, r: &Point, m: usize) -> f64 {
        (r - self.transmitters[m]).norm() + (r - self.receiver()).norm()
    }

    /// The same case with its coordinates taken as ENU metres in `frame`
    /// and its altitudes as heights above the WGS84 ellipsoid (a surface,
    /// not a plane of the frame: they differ by 500 m at 80 km).
    ///
    /// An exact altitude then holds its target on the surface of that
    /// height, `z = ζ(x, y)`, and the target keeps two position unknowns.
    ///
    /// # Errors
    /// A 2D case.
    pub fn with_ellipsoid_heights(mut self, frame: Enu) -> Result<Self> {
        if self.dimension != Dimension::Three {
            return Err(invalid("frame", "a geodetic frame needs a 3D case"));
        }
        self.surface = Some(frame);
        Ok(self)
    }

    /// The ENU frame of a geodetic case's coordinates.
    pub fn surface(&self) -> Option<&Enu> {
        self.surface.as_ref()
    }

    /// The height of `r` as an altitude measures it: its `z`, or under a
    /// geodetic frame its height above the ellipsoid.
    pub fn height_of(&self, r: &Point) -> f64 {
        match &self.surface {
            Some(enu) => enu.to_geodetic(r).height,
            None => r.z,
        }
    }

    /// Azimuth and elevation of `r` seen from the receiver.
    pub fn angles_of(&self, r: &Point) -> (f64, f64) {
        let d = r - self.receiver();
        (d.y.atan2(d.x), d.z.atan2(d.x.hypot(d.y)))
    }
}

fn receiver_field(n: usize, k: usize) -> String {
    if n == 0 {
        format!("receiver[{k}]")
    } else {
        format!("receivers[{n}][{k}]")
    }
}

/// Positions and biases of a case: an estimate or a truth.
#[derive(Debug, Clone, PartialEq)]
pub struct State {
    /// Target positions in the case's frame (`z = 0` in 2D).
    pub positions: Vec<Point>,
    /// The azimuth bias that applies to each target (0 under `none`, the
    /// common one repeated under `common`, 0 for a target without
    /// azimuth).
    pub azimuth_bias: Vec<f64>,
    /// The elevation bias that applies to each target, likewise.
    pub elevation_bias: Vec<f64>,
    /// Range biases, one per transmitter: 0 under `none`, `None` for a
    /// transmitter with no range sum in the case (no unknown).
    pub range_bias: Vec<Option<f64>>,
}

impl State {
    /// Checks that the state fits `case`.
    pub fn check(&self, case: &Case) -> Result<()> {
        let (np, nm) = (case.target_count(), case.transmitter_count());
        if self.positions.len() != np || self.azimuth_bias.len() != np || self.elevation_bias.len() != np {
            return Err(invalid(
                "state",
                format!("expected {np} positions and per-target biases"),
            ));
        }
        if self.range_bias.len() != nm {
            return Err(invalid("state.range_bias", format!("expected {nm} values")));
        }
        if !self.is_finite() {
            return Err(invalid("state", "every position and bias must be finite"));
        }
        Ok(())
    }

    /// Whether every number is finite.
    pub fn is_finite(&self) -> bool {
        self.positions.iter().all(|r| r.iter().all(|v| v.is_finite()))
            && self
                .azimuth_bias
                .iter()
                .chain(&self.elevation_bias)
                .all(|v| v.is_finite())
            && self.range_bias.iter().flatten().all(|v| v.is_finite())
    }

    /// The range bias of transmitter `m` (0 when it has none).
    pub fn range_bias_of(&self, m: usize) -> f64 {
        self.range_bias.get(m).copied().flatten().unwrap_or(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_angle_lands_in_half_open_interval() {
        use std::f64::consts::PI;
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.5 - 4.0 * PI) - 0.5).abs() < 1e-12);
        // The sign is kept: −0.25 stays −0.25 (to the rounding of ±2π).
        assert!((wrap_angle(-0.25) + 0.25).abs() < 1e-15);
        assert!((wrap_angle(0.25) - 0.25).abs() < 1e-15);
        // Everywhere: in (−π, π] and a whole number of turns from the input.
        for k in -2000..=2000 {
            let a = k as f64 * 0.0137 * PI;
            let w = wrap_angle(a);
            assert!(w > -PI && w <= PI, "{a} → {w}");
            let turns = (a - w) / (2.0 * PI);
            assert!((turns - turns.round()).abs() < 1e-12, "{a} → {w}");
        }
    }
}
