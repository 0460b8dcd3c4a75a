//! Seeded simulation: the seed paper's scenario, random and near-line
//! scenarios, and every kind of version-2 case built on them (3D,
//! elevations, altitudes, missing detections, noise per illuminator,
//! tracks, references, ghosts).

use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::Deserialize;

use crate::case::{
    Altitude, AngleBias, BiasModel, Case, Dimension, Measured, Point, RangeBias, Reference, Sighting, State,
    Target,
};
use crate::crlb::cramer_rao_bound;
use crate::error::Result;
use crate::estimate::Covariance;

/// The paper's scenario as shipped with the crate (`data/paper.json`): the
/// project's canonical stand-in for the paper's lost Fig. 1 geometry.
pub const PAPER_SCENARIO_JSON: &str = include_str!("../data/paper.json");

/// A standard normal draw.
pub fn standard_normal<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    StandardNormal.sample(rng)
}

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
/// [`Case`] cases from.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// A short name.
    pub name: String,
    /// 2D or 3D.
    pub dimension: Dimension,
    /// The receiver.
    pub receiver: Point,
    /// The transmitters.
    pub transmitters: Vec<Point>,
    /// True positions and biases (the biases of `biases`; others 0).
    pub truth: State,
    /// Which biases the measurements carry.
    pub biases: BiasModel,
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
    /// The speed of light used to convert delays (m/s).
    pub speed_of_light: f64,
    /// The Monte Carlo runs the scenario is meant for.
    pub monte_carlo_runs: usize,
}

#[derive(Deserialize)]
struct ScenarioFile {
    name: String,
    receiver: [f64; 2],
    transmitters: Vec<[f64; 2]>,
    targets: Vec<[f64; 2]>,
    range_bias: Vec<f64>,
    azimuth_bias: Vec<f64>,
    noise: FileNoise,
    speed_of_light: f64,
    monte_carlo_runs: usize,
}

#[derive(Deserialize)]
struct FileNoise {
    azimuth_std: f64,
    tdoa_std: f64,
}

/// Parameters of [`Scenario::random`].
#[derive(Debug, Clone, PartialEq)]
pub struct RandomScenario {
    /// Number of transmitters `M`.
    pub transmitters: usize,
    /// Number of targets `P`.
    pub targets: usize,
    /// Side of the square, centred on the receiver, in which transmitters
    /// and targets are drawn (m).
    pub area: f64,
    /// Range biases are drawn uniformly in `[0, max]` (m).
    pub range_bias_max: f64,
    /// Azimuth biases are drawn uniformly in `[−max, max]` (rad).
    pub azimuth_bias_max: f64,
    /// Azimuth noise σ (rad).
    pub azimuth_std: f64,
    /// Range-sum noise σ (m).
    pub range_std: f64,
    /// Bias model.
    pub biases: BiasModel,
}

impl Default for RandomScenario {
    /// The paper's settings: 10 transmitters, 8 targets, 60 km × 60 km,
    /// biases up to 5 km and 0.04 rad, σ_θ = 0.02 rad, σ_u = 0.03 m.
    fn default() -> Self {
        Self {
            transmitters: 10,
            targets: 8,
            area: 60_000.0,
            range_bias_max: 5_000.0,
            azimuth_bias_max: 0.04,
            azimuth_std: 0.02,
            range_std: 0.03,
            biases: BiasModel::PAPER,
        }
    }
}

/// Heights of the paper's targets in the 3D scenario: 1.5–11 km, the
/// span of the air traffic a passive radar sees.
const TARGET_HEIGHTS: [f64; 8] = [3000.0, 8000.0, 5000.0, 11000.0, 1500.0, 9000.0, 6000.0, 2500.0];
/// Heights of the illuminators' masts and hills (m).
const TRANSMITTER_HEIGHTS: [f64; 10] = [120.0, 310.0, 45.0, 260.0, 80.0, 540.0, 15.0, 200.0, 390.0, 150.0];

impl Scenario {
    /// A 2D scenario of the seed paper's kind: every target seen by every
    /// illuminator with an azimuth, one noise level per kind. `truth`
    /// holds one azimuth bias per target (a common bias repeated) and one
    /// range bias per transmitter.
    pub fn planar(
        name: String,
        receiver: Point,
        transmitters: Vec<Point>,
        truth: State,
        (azimuth_std, range_std): (f64, f64),
        biases: BiasModel,
    ) -> Self {
        let (np, nm) = (truth.positions.len(), transmitters.len());
        Self {
            name,
            dimension: Dimension::Two,
            receiver,
            transmitters,
            truth,
            biases,
            azimuth_std: Some(azimuth_std),
            elevation_std: None,
            altitude: AltitudeMode::Absent,
            range_std: vec![range_std; nm],
            missing: vec![vec![false; nm]; np],
            tracks: vec![None; np],
            times: vec![None; np],
            references: vec![None; np],
            ghost_rate: 0.0,
            ghost_extra: (300.0, 3000.0),
            speed_of_light: 299_792_458.0,
            monte_carlo_runs: 200,
        }
    }

    /// The seed paper's simulation (§4) on the project's canonical
    /// geometry: 10 transmitters, 8 targets, the paper's biases, σ_θ =
    /// 0.02 rad, σ_τ = 0.1 ns, c = 3·10⁸ m/s, 200 runs.
    ///
    /// # Panics
    /// Never in practice: the data are embedded at compile time and parsed
    /// by every test that uses them.
    pub fn paper() -> Self {
        Self::from_json(PAPER_SCENARIO_JSON).expect("the embedded paper scenario is valid")
    }

    /// A scenario from a JSON file in the format of `data/paper.json`.
    ///
    /// # Errors
    /// Text that is not such a file.
    pub fn from_json(text: &str) -> std::result::Result<Self, serde_json::Error> {
        let f: ScenarioFile = serde_json::from_str(text)?;
        let pt = |a: &[f64; 2]| Point::new(a[0], a[1], 0.0);
        let np = f.targets.len();
        let truth = State {
            positions: f.targets.iter().map(pt).collect(),
            azimuth_bias: f.azimuth_bias,
            elevation_bias: vec![0.0; np],
            range_bias: f.range_bias.into_iter().map(Some).collect(),
        };
        let mut s = Self::planar(
            f.name,
            pt(&f.receiver),
            f.transmitters.iter().map(pt).collect(),
            truth,
            (f.noise.azimuth_std, f.speed_of_light * f.noise.tdoa_std),
            BiasModel::PAPER,
        );
        s.speed_of_light = f.speed_of_light;
        s.monte_carlo_runs = f.monte_carlo_runs;
        Ok(s)
    }

    /// The near-ambiguity scenario: six illuminators along the line through
    /// the receiver at 30° (from 26 km on one side to 28 km on the other),
    /// alternately `offset` metres to either side of it, each coordinate
    /// rounded to 0.1 m as a survey file would write it; four targets off
    /// the line, the paper's biases and noise (σ_θ = 0.02 rad, σ_u =
    /// 0.03 m). At `offset = 0` the line is straight to a few centimetres
    /// and every target's mirror image fits its range sums (docs/radar.md
    /// §8).
    pub fn near_line(offset: f64) -> Self {
        let (s, c) = 30f64.to_radians().sin_cos();
        let round = |v: f64| (v * 10.0).round() / 10.0;
        let transmitters = [-26_000.0, -17_000.0, -6_000.0, 9_000.0, 19_000.0, 28_000.0]
            .iter()
            .enumerate()
            .map(|(m, &d)| {
                let side = if m % 2 == 0 { offset } else { -offset };
                Point::new(round(c * d - s * side), round(s * d + c * side), 0.0)
            })
            .collect();
        let truth = State {
            positions: vec![
                Point::new(-4_000.0, 15_000.0, 0.0),
                Point::new(12_000.0, -9_000.0, 0.0),
                Point::new(-20_000.0, -3_000.0, 0.0),
                Point::new(21_000.0, 20_000.0, 0.0),
            ],
            azimuth_bias: vec![0.04, 0.02, 0.03, 0.01],
            elevation_bias: vec![0.0; 4],
            range_bias: [3000.0, 1000.0, 5000.0, 3000.0, 4000.0, 2000.0]
                .into_iter()
                .map(Some)
                .collect(),
        };
        let mut sc = Self::planar(
            format!("near_line({offset} m)"),
            Point::zeros(),
            transmitters,
            truth,
            (0.02, 0.03),
            BiasModel::PAPER,
        );
        sc.speed_of_light = 3e8;
        sc
    }

    /// A random scenario, reproducible from `seed`. Targets are kept at
    /// least 2 % of the area's side from the receiver and every transmitter;
    /// an error if the configuration is invalid (a non-positive area, a
    /// negative bias bound) or leaves no room for the targets (after
    /// `1000·(P + 10)` rejected draws).
    pub fn random(config: &RandomScenario, seed: u64) -> Result<Self> {
        if !(config.area.is_finite() && config.area > 0.0) {
            return Err(crate::error::invalid(
                "area",
                format!("must be a positive finite length, got {}", config.area),
            ));
        }
        for (field, v) in [
            ("range_bias_max", config.range_bias_max),
            ("azimuth_bias_max", config.azimuth_bias_max),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(crate::error::invalid(
                    field,
                    format!("must be finite and non-negative, got {v}"),
                ));
            }
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let half = 0.5 * config.area;
        let draw = |rng: &mut ChaCha8Rng| {
            Point::new(rng.random_range(-half..half), rng.random_range(-half..half), 0.0)
        };
        let transmitters: Vec<Point> = (0..config.transmitters).map(|_| draw(&mut rng)).collect();
        let min_gap = 0.02 * config.area;
        let mut positions = Vec::with_capacity(config.targets);
        let mut draws_left = 1000 * (config.targets + 10);
        while positions.len() < config.targets {
            if draws_left == 0 {
                return Err(crate::error::invalid(
                    "transmitters",
                    format!(
                        "no room for {} targets at least 2 % of the area from the receiver and {} \
                         transmitters",
                        config.targets, config.transmitters
                    ),
                ));
            }
            draws_left -= 1;
            let t = draw(&mut rng);
            if t.norm() > min_gap && transmitters.iter().all(|q| (t - q).norm() > min_gap) {
                positions.push(t);
            }
        }
        let np = config.targets;
        let b = config.biases;
        let azimuth_bias: Vec<f64> = (0..crate::model::frame::azimuth_bias_count(b.azimuth, np))
            .map(|_| rng.random_range(-config.azimuth_bias_max..=config.azimuth_bias_max))
            .collect();
        let range_bias: Vec<f64> = (0..crate::model::frame::range_bias_count(b.range, config.transmitters))
            .map(|_| rng.random_range(0.0..=config.range_bias_max))
            .collect();
        let truth = State {
            positions,
            azimuth_bias: (0..np)
                .map(|p| match azimuth_bias.len() {
                    1 => azimuth_bias[0],
                    _ => azimuth_bias.get(p).copied().unwrap_or(0.0),
                })
                .collect(),
            elevation_bias: vec![0.0; np],
            range_bias: (0..config.transmitters)
                .map(|m| Some(range_bias.get(m).copied().unwrap_or(0.0)))
                .collect(),
        };
        Ok(Self::planar(
            format!("random-{seed}"),
            Point::zeros(),
            transmitters,
            truth,
            (config.azimuth_std, config.range_std),
            b,
        ))
    }

    /// The mirror image of `r` across the line (2D) or plane (3D) that
    /// best fits the receiver and the transmitters: the image the
    /// near-ambiguity rule tests.
    pub fn mirror_image(&self, r: &Point) -> Point {
        let (c, n) =
            crate::model::sensors::sensors_plane_of(self.dimension, &self.receiver, &self.transmitters);
        r - n * (2.0 * (r - c).dot(&n))
    }

    /// The same scenario with every azimuth's σ and every range sum's σ
    /// set to these (rad, m).
    pub fn with_noise(&self, azimuth_std: f64, range_std: f64) -> Self {
        let mut s = self.clone();
        s.azimuth_std = s.azimuth_std.map(|_| azimuth_std);
        s.range_std.iter_mut().for_each(|v| *v = range_std);
        s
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
        let velocity: Vec<Point> = (0..np)
            .map(|_| {
                let speed = 150.0 + 100.0 * rng.random::<f64>();
                let heading = std::f64::consts::TAU * rng.random::<f64>();
                Point::new(speed * heading.cos(), speed * heading.sin(), 0.0)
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
        Self::paper().lifted_to_3d()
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
    pub fn with_biases(mut self, biases: BiasModel) -> Self {
        self.biases = biases;
        self
    }

    /// The same scenario under another bias model with its truth made
    /// that model's: a common azimuth bias is the mean of the per-target
    /// ones, absent biases are zero (the seed paper's study of bias
    /// models).
    pub fn with_bias_model(&self, biases: BiasModel) -> Self {
        let mut s = self.clone().with_biases(biases);
        let angle = |v: &mut Vec<f64>, model: AngleBias| match model {
            AngleBias::PerTarget | AngleBias::PerTrack => {}
            AngleBias::Common => {
                let mean = v.iter().sum::<f64>() / v.len().max(1) as f64;
                v.iter_mut().for_each(|b| *b = mean);
            }
            AngleBias::None => v.iter_mut().for_each(|b| *b = 0.0),
        };
        angle(&mut s.truth.azimuth_bias, biases.azimuth);
        angle(&mut s.truth.elevation_bias, biases.elevation);
        if biases.range == RangeBias::None {
            s.truth.range_bias.iter_mut().for_each(|b| *b = Some(0.0));
        }
        s
    }

    /// The truth as the bias model sees it: absent biases zero, a common
    /// bias the first target's.
    pub fn effective_truth(&self) -> State {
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
    pub fn observe(&self, seed: u64) -> Result<Case> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let noise_free = self.noise_free()?;
        let targets = noise_free
            .targets()
            .iter()
            .map(|t| {
                let mut t = t.clone();
                let mut jitter = |m: &mut Measured| m.value += m.std * standard_normal(&mut rng);
                // Each measurement's draw in a fixed order: angles,
                // altitude, range sums, a reference's report, ghosts.
                if let Some(a) = &mut t.sightings[0].azimuth {
                    jitter(a);
                }
                if let Some(e) = &mut t.sightings[0].elevation {
                    jitter(e);
                    e.value = e
                        .value
                        .clamp(-std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2);
                }
                if let Some(Altitude::Measured(a)) = &mut t.altitude {
                    jitter(a);
                }
                for u in t.sightings[0].bistatic_range.iter_mut().flatten() {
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
                    for u in t.sightings[0].bistatic_range.iter_mut().flatten() {
                        if rng.random::<f64>() < self.ghost_rate {
                            u.value += lo + (hi - lo) * rng.random::<f64>();
                        }
                    }
                }
                t
            })
            .collect();
        Case::new(
            self.dimension,
            vec![self.receiver],
            self.transmitters.clone(),
            targets,
            self.biases,
        )
    }

    /// The noise-free case (biases included).
    pub fn noise_free(&self) -> Result<Case> {
        let truth = self.effective_truth();
        let is3 = self.dimension == Dimension::Three;
        let targets = (0..truth.positions.len())
            .map(|p| Target {
                sightings: vec![Sighting {
                    azimuth: self.azimuth_std.map(|s| Measured::new(0.0, s)),
                    elevation: self.elevation_std.filter(|_| is3).map(|s| Measured::new(0.0, s)),
                    bistatic_range: self
                        .range_std
                        .iter()
                        .enumerate()
                        .map(|(m, &s)| (!self.missing[p][m]).then(|| Measured::new(0.0, s)))
                        .collect(),
                }],
                altitude: match self.altitude {
                    _ if !is3 => None,
                    AltitudeMode::Absent => None,
                    AltitudeMode::Exact => Some(Altitude::Exact(0.0)),
                    AltitudeMode::Measured(s) => Some(Altitude::Measured(Measured::new(0.0, s))),
                },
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
        let pattern = Case::new(
            self.dimension,
            vec![self.receiver],
            self.transmitters.clone(),
            targets,
            self.biases,
        )?;
        pattern.noise_free(&truth)
    }

    /// The Cramér–Rao bound of the scenario's pattern at its truth.
    pub fn crlb(&self) -> Result<Covariance> {
        cramer_rao_bound(&self.noise_free()?, &self.effective_truth())
    }

    /// The bound from the range sums alone (no azimuths, hence no azimuth
    /// biases): under per-target azimuth biases the full bound's position
    /// blocks equal these, each azimuth being spent on its own bias.
    pub fn tdoa_only_crlb(&self) -> Result<Covariance> {
        let case = self.noise_free()?.without_angles();
        let mut truth = self.effective_truth();
        truth.azimuth_bias.iter_mut().for_each(|b| *b = 0.0);
        truth.elevation_bias.iter_mut().for_each(|b| *b = 0.0);
        cramer_rao_bound(&case, &truth)
    }
}
