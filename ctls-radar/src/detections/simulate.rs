//! Seeded [`Detections`] cases: 2D or 3D, with or without azimuths,
//! elevations and altitudes, a per-illuminator noise level and a pattern
//! of missed detections.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::estimate::{DetectionCovariance, detections_crlb};
use super::{
    Altitude, AngleBias, DetectionBiases, DetectionState, Detections, Dimension, Measured, Point3, Reference,
    TargetDetections,
};
use crate::error::Result;
use crate::geometry::{RangeBias, wrap_angle};
use crate::simulate::{Scenario, standard_normal};

/// How a simulated target's height is given.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AltitudeMode {
    /// Not given (3D: `z` is an unknown measured only through the others).
    Absent,
    /// Known exactly.
    Exact,
    /// Measured with this standard deviation (m).
    Measured(f64),
}

/// How a simulated reference target's position is given.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ReferenceMode {
    /// Known exactly.
    Exact,
    /// Reported with this σ per axis (m), the report drawn with the noise.
    Prior(f64),
}

/// A truth, a measurement pattern and noise levels to draw
/// [`Detections`] cases from.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectionScenario {
    /// 2D or 3D.
    pub dimension: Dimension,
    /// The receiver.
    pub receiver: Point3,
    /// The transmitters.
    pub transmitters: Vec<Point3>,
    /// True positions and biases (the biases of `biases`; others 0).
    pub truth: DetectionState,
    /// Which biases the measurements carry.
    pub biases: DetectionBiases,
    /// Azimuth noise σ (rad); `None`: no azimuths.
    pub azimuth_std: Option<f64>,
    /// Elevation noise σ (rad, 3D); `None`: no elevations.
    pub elevation_std: Option<f64>,
    /// How heights are given (3D).
    pub altitude: AltitudeMode,
    /// Range-sum noise σ per transmitter (m).
    pub range_std: Vec<f64>,
    /// `missing[p][m]`: target `p` not detected on illuminator `m`.
    pub missing: Vec<Vec<bool>>,
    /// Per target: its track, if any.
    pub tracks: Vec<Option<String>>,
    /// Per target: when it was seen (s), if given.
    pub times: Vec<Option<f64>>,
    /// Per target: whether it is a reference, and how its position is known.
    pub references: Vec<Option<ReferenceMode>>,
    /// Probability that a range sum present is a multipath ghost.
    pub ghost_rate: f64,
    /// A ghost's extra path (m): uniform in this interval.
    pub ghost_extra: (f64, f64),
}

/// Heights of the paper's targets in the 3D scenario: 1.5–11 km, the
/// span of the air traffic a passive radar sees.
const TARGET_HEIGHTS: [f64; 8] = [3000.0, 8000.0, 5000.0, 11000.0, 1500.0, 9000.0, 6000.0, 2500.0];
/// Heights of the illuminators' masts and hills (m).
const TRANSMITTER_HEIGHTS: [f64; 10] = [120.0, 310.0, 45.0, 260.0, 80.0, 540.0, 15.0, 200.0, 390.0, 150.0];

impl DetectionScenario {
    /// The paper's scenario as detections: 2D, every measurement present.
    pub fn from_scenario(sc: &Scenario) -> Self {
        let lift = |p: &crate::Point| Point3::new(p.x, p.y, 0.0);
        let np = sc.truth.positions.len();
        let nm = sc.geometry.transmitter_count();
        Self {
            dimension: Dimension::Two,
            receiver: lift(&sc.geometry.receiver),
            transmitters: sc.geometry.transmitters.iter().map(lift).collect(),
            truth: DetectionState {
                positions: sc.truth.positions.iter().map(lift).collect(),
                azimuth_bias: (0..np).map(|p| sc.truth.azimuth_bias_of(p)).collect(),
                elevation_bias: vec![0.0; np],
                range_bias: (0..nm).map(|m| Some(sc.truth.range_bias_of(m))).collect(),
            },
            biases: sc.bias_model.into(),
            azimuth_std: Some(sc.noise.azimuth_std),
            elevation_std: None,
            altitude: AltitudeMode::Absent,
            range_std: vec![sc.noise.bistatic_range_std; nm],
            missing: vec![vec![false; nm]; np],
            tracks: vec![None; np],
            times: vec![None; np],
            references: vec![None; np],
            ghost_rate: 0.0,
            ghost_extra: (300.0, 3000.0),
        }
    }

    /// A window of `scans` scans, `interval` s apart, of the scenario's
    /// targets as tracks flying level at constant velocity (150–250 m/s,
    /// headings drawn from `seed`), centred on their positions: target
    /// `p`'s track is `track{p}`, its azimuth (and elevation) bias is its
    /// track's, and the bias model becomes `per_track` for the angles that
    /// had one per target. Scan-major order (every track of scan 0, then
    /// scan 1, …).
    pub fn tracks(&self, scans: usize, interval: f64, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let np = self.truth.positions.len();
        let velocity: Vec<Point3> = (0..np)
            .map(|_| {
                let speed = 150.0 + 100.0 * rng.random::<f64>();
                let heading = std::f64::consts::TAU * rng.random::<f64>();
                Point3::new(speed * heading.cos(), speed * heading.sin(), 0.0)
            })
            .collect();
        let mut out = self.clone();
        let centre = 0.5 * (scans.max(1) - 1) as f64;
        let each = |v: &[f64]| -> Vec<f64> { (0..scans).flat_map(|_| v.iter().copied()).collect() };
        out.truth.positions = (0..scans)
            .flat_map(|s| {
                let t = (s as f64 - centre) * interval;
                self.truth
                    .positions
                    .iter()
                    .zip(&velocity)
                    .map(move |(r, v)| r + v * t)
            })
            .collect();
        out.truth.azimuth_bias = each(&self.truth.azimuth_bias);
        out.truth.elevation_bias = each(&self.truth.elevation_bias);
        out.missing = (0..scans).flat_map(|_| self.missing.iter().cloned()).collect();
        out.tracks = (0..scans)
            .flat_map(|_| (0..np).map(|p| Some(format!("track{p}"))))
            .collect();
        out.times = (0..scans)
            .flat_map(|s| std::iter::repeat_n(Some(s as f64 * interval), np))
            .collect();
        out.references = (0..scans).flat_map(|_| self.references.iter().copied()).collect();
        let track = |b: AngleBias| {
            if b == AngleBias::PerTarget {
                AngleBias::PerTrack
            } else {
                b
            }
        };
        out.biases.azimuth = track(self.biases.azimuth);
        out.biases.elevation = track(self.biases.elevation);
        out
    }

    /// With the first `count` targets (of each scan) as references known
    /// as `mode` says.
    pub fn with_references(mut self, count: usize, mode: ReferenceMode) -> Self {
        for (p, r) in self.references.iter_mut().enumerate() {
            let index = match &self.tracks[p] {
                Some(name) => name.trim_start_matches("track").parse().unwrap_or(usize::MAX),
                None => p,
            };
            *r = (index < count).then_some(mode);
        }
        self
    }

    /// With each range sum present a ghost (true + an extra path drawn from
    /// [`ghost_extra`](Self::ghost_extra)) with probability `rate`.
    pub fn with_ghosts(mut self, rate: f64) -> Self {
        self.ghost_rate = rate;
        self
    }

    /// The paper's geometry in 3D: illuminators on masts and hills 15–540 m
    /// up, targets at 1.5–11 km, elevations measured with σ = 0.02 rad
    /// (as the azimuths), no altitude, no elevation bias.
    pub fn paper_3d() -> Self {
        Self::from_scenario(&Scenario::paper()).lifted_to_3d()
    }

    /// The same scenario in 3D: illuminators 15–540 m up, targets at
    /// 1.5–11 km (fixed patterns, cycled), elevations measured with the
    /// azimuths' σ.
    pub fn lifted_to_3d(self) -> Self {
        let mut s = self;
        s.dimension = Dimension::Three;
        for (q, h) in s.transmitters.iter_mut().zip(TRANSMITTER_HEIGHTS.iter().cycle()) {
            q.z = *h;
        }
        for (r, h) in s.truth.positions.iter_mut().zip(TARGET_HEIGHTS.iter().cycle()) {
            r.z = *h;
        }
        s.elevation_std = s.azimuth_std;
        s
    }

    /// The same scenario with every sensor on the ground plane `z = 0`
    /// (as ground sites nearly are).
    pub fn with_coplanar_sensors(mut self) -> Self {
        self.receiver.z = 0.0;
        for q in &mut self.transmitters {
            q.z = 0.0;
        }
        self
    }

    /// With each range sum missing with probability `rate`, on a pattern
    /// drawn once with a fixed seed (the same for every draw of noise).
    pub fn with_missing_rate(self, rate: f64) -> Self {
        self.with_missing_pattern(rate, 0x6d15_5106)
    }

    /// With a missing pattern drawn from `seed`.
    pub fn with_missing_pattern(mut self, rate: f64, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for row in &mut self.missing {
            for v in row.iter_mut() {
                *v = rng.random::<f64>() < rate;
            }
        }
        self
    }

    /// With these elevation and altitude measurements.
    pub fn with_heights(mut self, elevation_std: Option<f64>, altitude: AltitudeMode) -> Self {
        self.elevation_std = elevation_std;
        self.altitude = altitude;
        self
    }

    /// With illuminator `m`'s range-sum σ scaled by `spread^(2m/(M−1) − 1)`:
    /// a geometric ramp from σ/spread to σ·spread (power and bandwidth
    /// differ by illuminator).
    pub fn with_noise_spread(mut self, spread: f64) -> Self {
        let n = self.range_std.len();
        for (m, s) in self.range_std.iter_mut().enumerate() {
            let t = if n > 1 {
                2.0 * m as f64 / (n - 1) as f64 - 1.0
            } else {
                0.0
            };
            *s *= spread.powf(t);
        }
        self
    }

    /// With these biases (the truth keeps its values; biases the model does
    /// not have are zero in the measurements).
    pub fn with_biases(mut self, biases: DetectionBiases) -> Self {
        self.biases = biases;
        self
    }

    /// The truth as the bias model sees it: absent biases zero, a common
    /// bias the first target's.
    pub fn effective_truth(&self) -> DetectionState {
        let mut t = self.truth.clone();
        let angle = |v: &mut Vec<f64>, model: AngleBias| match model {
            AngleBias::PerTarget | AngleBias::PerTrack => {}
            AngleBias::Common => {
                let c = v.first().copied().unwrap_or(0.0);
                v.iter_mut().for_each(|b| *b = c);
            }
            AngleBias::None => v.iter_mut().for_each(|b| *b = 0.0),
        };
        angle(&mut t.azimuth_bias, self.biases.azimuth);
        angle(&mut t.elevation_bias, self.biases.elevation);
        if self.azimuth_std.is_none() {
            t.azimuth_bias.iter_mut().for_each(|b| *b = 0.0);
        }
        if self.elevation_std.is_none() || self.dimension == Dimension::Two {
            t.elevation_bias.iter_mut().for_each(|b| *b = 0.0);
        }
        let nm = self.transmitters.len();
        for m in 0..nm {
            let seen = self.missing.iter().any(|row| !row[m]);
            t.range_bias[m] = match (seen, self.biases.range) {
                (false, _) => None,
                (true, RangeBias::None) => Some(0.0),
                (true, RangeBias::PerTransmitter) => t.range_bias[m].or(Some(0.0)),
            };
        }
        t
    }

    /// One noisy case, seeded.
    pub fn observe(&self, seed: u64) -> Result<Detections> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let noise_free = self.noise_free()?;
        let targets = noise_free
            .targets()
            .iter()
            .map(|t| {
                let mut t = t.clone();
                let mut jitter = |m: &mut Measured| m.value += m.std * standard_normal(&mut rng);
                if let Some(a) = &mut t.azimuth {
                    jitter(a);
                    a.value = wrap_angle(a.value);
                }
                if let Some(e) = &mut t.elevation {
                    jitter(e);
                    e.value = e
                        .value
                        .clamp(-std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2);
                }
                if let Some(Altitude::Measured(a)) = &mut t.altitude {
                    jitter(a);
                }
                for u in t.bistatic_range.iter_mut().flatten() {
                    jitter(u);
                }
                if let Some(Reference {
                    position,
                    std: Some(s),
                }) = &mut t.reference
                {
                    for k in 0..self.dimension.count() {
                        position[k] += *s * standard_normal(&mut rng);
                    }
                }
                if self.ghost_rate > 0.0 {
                    let (lo, hi) = self.ghost_extra;
                    for u in t.bistatic_range.iter_mut().flatten() {
                        if rng.random::<f64>() < self.ghost_rate {
                            u.value += lo + (hi - lo) * rng.random::<f64>();
                        }
                    }
                }
                t
            })
            .collect();
        Detections::new(
            self.dimension,
            self.receiver,
            self.transmitters.clone(),
            targets,
            self.biases,
        )
    }

    /// The noise-free case (biases included).
    pub fn noise_free(&self) -> Result<Detections> {
        let truth = self.effective_truth();
        let is3 = self.dimension == Dimension::Three;
        let targets = (0..truth.positions.len())
            .map(|p| TargetDetections {
                azimuth: self.azimuth_std.map(|s| Measured::new(0.0, s)),
                elevation: self.elevation_std.filter(|_| is3).map(|s| Measured::new(0.0, s)),
                altitude: match self.altitude {
                    _ if !is3 => None,
                    AltitudeMode::Absent => None,
                    AltitudeMode::Exact => Some(Altitude::Exact(0.0)),
                    AltitudeMode::Measured(s) => Some(Altitude::Measured(Measured::new(0.0, s))),
                },
                bistatic_range: self
                    .range_std
                    .iter()
                    .enumerate()
                    .map(|(m, &s)| (!self.missing[p][m]).then(|| Measured::new(0.0, s)))
                    .collect(),
                track: self.tracks[p].clone(),
                time: self.times[p],
                reference: self.references[p].map(|mode| Reference {
                    position: truth.positions[p],
                    std: match mode {
                        ReferenceMode::Exact => None,
                        ReferenceMode::Prior(s) => Some(s),
                    },
                }),
            })
            .collect();
        let pattern = Detections::new(
            self.dimension,
            self.receiver,
            self.transmitters.clone(),
            targets,
            self.biases,
        )?;
        pattern.noise_free(&truth)
    }

    /// The Cramér–Rao bound of the scenario's pattern at its truth.
    pub fn crlb(&self) -> Result<DetectionCovariance> {
        detections_crlb(&self.noise_free()?, &self.effective_truth())
    }
}
