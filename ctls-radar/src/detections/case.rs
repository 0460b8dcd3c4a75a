//! The types of a [`Detections`] case: its geometry, the measurements
//! (each optional, each with its standard deviation), the bias model, and
//! a state of positions and biases.

use nalgebra::Vector3;

use crate::error::{Result, invalid};
use crate::geodesy::Enu;
use crate::geometry::{AzimuthBias, BiasModel, Observations, RangeBias, wrap_angle};

/// How the azimuth (or elevation) biases of a [`Detections`] case are
/// shared.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub enum AngleBias {
    /// One bias per target (the paper's): the angle is spent on it.
    #[default]
    PerTarget,
    /// One bias per track: targets with the same
    /// [`track`](TargetDetections::track) share it (one aircraft seen over
    /// many scans).
    PerTrack,
    /// One bias for every target.
    Common,
    /// No bias.
    None,
}

impl From<AzimuthBias> for AngleBias {
    fn from(b: AzimuthBias) -> Self {
        match b {
            AzimuthBias::PerTarget => Self::PerTarget,
            AzimuthBias::Common => Self::Common,
            AzimuthBias::None => Self::None,
        }
    }
}

impl AngleBias {
    /// The 2D pipeline's word, if it has one (`per_track` has not).
    pub fn planar(self) -> Option<AzimuthBias> {
        match self {
            Self::PerTarget => Some(AzimuthBias::PerTarget),
            Self::PerTrack => None,
            Self::Common => Some(AzimuthBias::Common),
            Self::None => Some(AzimuthBias::None),
        }
    }
}

/// A target of known position (an aircraft reporting ADS-B, a
/// calibration beacon): its measurements inform the biases.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    /// Its position in the case's frame (`z = 0` in 2D).
    pub position: Point3,
    /// One σ for every axis (m): `None` is exact (the position is not an
    /// unknown), else a prior on it.
    pub std: Option<f64>,
}

/// A position in 2D or 3D, metres (`z = 0` in a 2D case).
pub type Point3 = Vector3<f64>;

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

/// A target's known or measured height (its `z`, m, in the case's frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Altitude {
    /// Known exactly: the target has two position unknowns.
    Exact(f64),
    /// Measured with a standard deviation: one more measurement.
    Measured(Measured),
}

/// One target's measurements; `None` is a measurement not made.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetDetections {
    /// Azimuth in the receiver's horizontal plane (rad, counter-clockwise
    /// from +x, any 2π branch).
    pub azimuth: Option<Measured>,
    /// Elevation above the receiver's horizontal plane (rad, 3D only).
    pub elevation: Option<Measured>,
    /// Height (3D only).
    pub altitude: Option<Altitude>,
    /// The `M` range sums `‖r − q_m‖ + ‖r − receiver‖` (m), `None` where
    /// the target was not detected on that illuminator.
    pub bistatic_range: Vec<Option<Measured>>,
    /// The track it belongs to (targets of one track share its angle
    /// biases under [`AngleBias::PerTrack`]).
    pub track: Option<String>,
    /// When it was seen (s): informational.
    pub time: Option<f64>,
    /// A known position, making it a reference target.
    pub reference: Option<Reference>,
}

impl TargetDetections {
    /// A target with these measurements, no track, time or reference.
    pub fn new(
        azimuth: Option<Measured>,
        elevation: Option<Measured>,
        altitude: Option<Altitude>,
        bistatic_range: Vec<Option<Measured>>,
    ) -> Self {
        Self {
            azimuth,
            elevation,
            altitude,
            bistatic_range,
            track: None,
            time: None,
            reference: None,
        }
    }
}

/// The unknown biases of a [`Detections`] case.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct DetectionBiases {
    /// Azimuth biases (default per target, the paper's).
    pub azimuth: AngleBias,
    /// Elevation biases (default none).
    pub elevation: AngleBias,
    /// Range-sum biases (default per transmitter).
    pub range: RangeBias,
}

impl DetectionBiases {
    /// The paper's azimuth and range biases, no elevation bias.
    pub const PAPER: Self = Self {
        azimuth: AngleBias::PerTarget,
        elevation: AngleBias::None,
        range: RangeBias::PerTransmitter,
    };

    /// The 2D bias model of the same azimuth and range words (`None` for
    /// `per_track`, which the 2D pipeline has not).
    pub fn planar(self) -> Option<BiasModel> {
        Some(BiasModel {
            azimuth: self.azimuth.planar()?,
            range: self.range,
        })
    }
}

impl From<BiasModel> for DetectionBiases {
    fn from(b: BiasModel) -> Self {
        Self {
            azimuth: b.azimuth.into(),
            elevation: AngleBias::None,
            range: b.range,
        }
    }
}

/// A validated case of detections.
#[derive(Debug, Clone, PartialEq)]
pub struct Detections {
    /// Under a geodetic frame: the ENU frame of the case's coordinates, in
    /// which a measured altitude is a height above the WGS84 ellipsoid.
    surface: Option<Enu>,
    dimension: Dimension,
    receiver: Point3,
    transmitters: Vec<Point3>,
    targets: Vec<TargetDetections>,
    biases: DetectionBiases,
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

impl Detections {
    /// Checks and stores a case. `receiver` and `transmitters` are in the
    /// case's frame (`z = 0` in 2D). Errors name the offending field as the
    /// JSON contract does (`targets[1].bistatic_range[3]`).
    pub fn new(
        dimension: Dimension,
        receiver: Point3,
        transmitters: Vec<Point3>,
        targets: Vec<TargetDetections>,
        biases: DetectionBiases,
    ) -> Result<Self> {
        let d = dimension.count();
        for k in 0..d {
            finite(|| format!("receiver[{k}]"), receiver[k])?;
        }
        if transmitters.is_empty() {
            return Err(invalid("transmitters", "at least one transmitter is required"));
        }
        for (m, q) in transmitters.iter().enumerate() {
            for k in 0..d {
                finite(|| format!("transmitters[{m}][{k}]"), q[k])?;
            }
        }
        let flat = |v: &Point3| dimension == Dimension::Three || v.z == 0.0;
        if !flat(&receiver) || !transmitters.iter().all(flat) {
            return Err(invalid("receiver", "a 2D case has z = 0 everywhere"));
        }
        if targets.is_empty() {
            return Err(invalid("targets", "at least one target is required"));
        }
        let nm = transmitters.len();
        for (p, t) in targets.iter().enumerate() {
            let field = |name: &str| format!("targets[{p}].{name}");
            if let Some(a) = t.azimuth {
                finite(|| field("azimuth"), a.value)?;
                positive_std(|| field("azimuth_std"), a.std)?;
            }
            if let Some(e) = t.elevation {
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
            if t.bistatic_range.len() != nm {
                return Err(invalid(
                    field("bistatic_range"),
                    format!(
                        "expected {nm} values (one per transmitter, null where missing), got {}",
                        t.bistatic_range.len()
                    ),
                ));
            }
            for (m, u) in t.bistatic_range.iter().enumerate() {
                if let Some(u) = u {
                    finite(|| format!("targets[{p}].bistatic_range[{m}]"), u.value)?;
                    positive_std(|| format!("targets[{p}].bistatic_range_std[{m}]"), u.std)?;
                }
            }
            let per_track = [biases.azimuth, biases.elevation].contains(&AngleBias::PerTrack);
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
        Ok(Self {
            surface: None,
            dimension,
            receiver,
            transmitters,
            targets,
            biases,
        })
    }

    /// The seed paper's case as detections: every measurement present,
    /// one noise level, `z = 0`.
    pub fn from_observations(obs: &Observations) -> Self {
        let g = obs.geometry();
        let lift = |p: &crate::Point| Point3::new(p.x, p.y, 0.0);
        let noise = obs.noise();
        let targets = obs
            .targets()
            .iter()
            .map(|t| {
                TargetDetections::new(
                    Some(Measured::new(t.azimuth, noise.azimuth_std)),
                    None,
                    None,
                    t.bistatic_range
                        .iter()
                        .map(|&u| Some(Measured::new(u, noise.bistatic_range_std)))
                        .collect(),
                )
            })
            .collect();
        Self {
            surface: None,
            dimension: Dimension::Two,
            receiver: lift(&g.receiver),
            transmitters: g.transmitters.iter().map(lift).collect(),
            targets,
            biases: obs.bias_model().into(),
        }
    }

    /// The case's dimension.
    pub fn dimension(&self) -> Dimension {
        self.dimension
    }

    /// The receiver.
    pub fn receiver(&self) -> &Point3 {
        &self.receiver
    }

    /// The transmitters `q₁ … q_M`.
    pub fn transmitters(&self) -> &[Point3] {
        &self.transmitters
    }

    /// The targets' measurements.
    pub fn targets(&self) -> &[TargetDetections] {
        &self.targets
    }

    /// The bias model.
    pub fn biases(&self) -> DetectionBiases {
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
    pub fn with_biases(&self, biases: DetectionBiases) -> Self {
        Self {
            biases,
            ..self.clone()
        }
    }

    /// Whether transmitter `m` has a range sum from some target (only then
    /// has it a range-bias unknown).
    pub fn transmitter_seen(&self, m: usize) -> bool {
        self.targets.iter().any(|t| t.bistatic_range[m].is_some())
    }

    /// The measurements a noise-free target at `truth` would give, on the
    /// pattern (and with the standard deviations) of `self`: what the
    /// Cramér–Rao bound is evaluated on.
    pub fn noise_free(&self, truth: &DetectionState) -> Result<Self> {
        truth.check(self)?;
        let mut out = self.clone();
        for (p, t) in out.targets.iter_mut().enumerate() {
            let r = truth.positions[p];
            let (az, el) = self.angles_of(&r);
            if let Some(a) = &mut t.azimuth {
                a.value = wrap_angle(az + truth.azimuth_bias[p]);
            }
            if let Some(e) = &mut t.elevation {
                e.value = el + truth.elevation_bias[p];
            }
            if let Some(known) = &mut t.reference {
                known.position = r;
            }
            match &mut t.altitude {
                Some(Altitude::Exact(z)) => *z = self.height_of(&r),
                Some(Altitude::Measured(a)) => a.value = self.height_of(&r),
                None => {}
            }
            for (m, u) in t.bistatic_range.iter_mut().enumerate() {
                if let Some(u) = u {
                    u.value = self.bistatic_range(&r, m) + truth.range_bias[m].unwrap_or(0.0);
                }
            }
        }
        Ok(out)
    }

    /// `‖r − q_m‖ + ‖r − receiver‖`.
    pub fn bistatic_range(&self, r: &Point3, m: usize) -> f64 {
        (r - self.transmitters[m]).norm() + (r - self.receiver).norm()
    }

    /// The same case with its coordinates taken as ENU metres in `frame`
    /// and its measured altitudes as heights above the WGS84 ellipsoid (a
    /// surface, not a plane of the frame: they differ by 500 m at 80 km).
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
    pub fn height_of(&self, r: &Point3) -> f64 {
        match &self.surface {
            Some(enu) => enu.to_geodetic(r).height,
            None => r.z,
        }
    }

    /// Azimuth and elevation of `r` seen from the receiver.
    pub fn angles_of(&self, r: &Point3) -> (f64, f64) {
        let d = r - self.receiver;
        (d.y.atan2(d.x), d.z.atan2(d.x.hypot(d.y)))
    }
}

/// Positions and biases of a [`Detections`] case: an estimate or a truth.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectionState {
    /// Target positions in the case's frame (`z = 0` in 2D).
    pub positions: Vec<Point3>,
    /// The azimuth bias that applies to each target (0 under `none`, the
    /// common one repeated under `common`, 0 for a target without azimuth).
    pub azimuth_bias: Vec<f64>,
    /// The elevation bias that applies to each target, likewise.
    pub elevation_bias: Vec<f64>,
    /// Range biases, one per transmitter: 0 under `none`, `None` for a
    /// transmitter with no range sum in the case (no unknown).
    pub range_bias: Vec<Option<f64>>,
}

impl DetectionState {
    /// Checks that the state fits `case`.
    pub fn check(&self, case: &Detections) -> Result<()> {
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
        let finite = self.positions.iter().all(|r| r.iter().all(|v| v.is_finite()))
            && self
                .azimuth_bias
                .iter()
                .chain(&self.elevation_bias)
                .all(|v| v.is_finite())
            && self.range_bias.iter().flatten().all(|v| v.is_finite());
        if !finite {
            return Err(invalid("state", "every position and bias must be finite"));
        }
        Ok(())
    }
}
