//! Seeded simulation: the seed paper's scenario and random scenarios.

use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::Deserialize;

use crate::covariance::RadarCovariance;
use crate::crlb::{cramer_rao_bound, noise_free_observations};
use crate::error::Result;
use crate::geometry::{BiasModel, Geometry, NoiseLevels, Observations, Point, TargetObservation};
use crate::state::RadarState;

/// The paper's scenario as shipped with the crate (`data/paper.json`): the
/// project's canonical stand-in for the paper's lost Fig. 1 geometry.
pub const PAPER_SCENARIO_JSON: &str = include_str!("../data/paper.json");

/// A geometry, a truth and a noise level to draw measurements from.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// A short name.
    pub name: String,
    /// Receiver and transmitters.
    pub geometry: Geometry,
    /// True positions and the biases of `bias_model`.
    pub truth: RadarState,
    /// Noise levels (`bistatic_range_std = c·σ_τ`).
    pub noise: NoiseLevels,
    /// Which biases the measurements carry (and an estimator estimates).
    pub bias_model: BiasModel,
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
    /// Noise levels.
    pub noise: NoiseLevels,
    /// Bias model.
    pub bias_model: BiasModel,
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
            noise: NoiseLevels {
                azimuth_std: 0.02,
                bistatic_range_std: 0.03,
            },
            bias_model: BiasModel::PAPER,
        }
    }
}

/// A standard normal draw.
pub fn standard_normal<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    StandardNormal.sample(rng)
}

impl Scenario {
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
    pub fn from_json(text: &str) -> std::result::Result<Self, serde_json::Error> {
        let f: ScenarioFile = serde_json::from_str(text)?;
        let pt = |a: &[f64; 2]| Point::new(a[0], a[1]);
        Ok(Self {
            name: f.name,
            geometry: Geometry {
                receiver: pt(&f.receiver),
                transmitters: f.transmitters.iter().map(pt).collect(),
            },
            truth: RadarState {
                positions: f.targets.iter().map(pt).collect(),
                azimuth_bias: f.azimuth_bias,
                range_bias: f.range_bias,
            },
            noise: NoiseLevels {
                azimuth_std: f.noise.azimuth_std,
                bistatic_range_std: f.speed_of_light * f.noise.tdoa_std,
            },
            bias_model: BiasModel::PAPER,
            speed_of_light: f.speed_of_light,
            monte_carlo_runs: f.monte_carlo_runs,
        })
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
                Point::new(round(c * d - s * side), round(s * d + c * side))
            })
            .collect();
        Self {
            name: format!("near_line({offset} m)"),
            geometry: Geometry {
                receiver: Point::zeros(),
                transmitters,
            },
            truth: RadarState {
                positions: vec![
                    Point::new(-4_000.0, 15_000.0),
                    Point::new(12_000.0, -9_000.0),
                    Point::new(-20_000.0, -3_000.0),
                    Point::new(21_000.0, 20_000.0),
                ],
                azimuth_bias: vec![0.04, 0.02, 0.03, 0.01],
                range_bias: vec![3000.0, 1000.0, 5000.0, 3000.0, 4000.0, 2000.0],
            },
            noise: NoiseLevels {
                azimuth_std: 0.02,
                bistatic_range_std: 0.03,
            },
            bias_model: BiasModel::PAPER,
            speed_of_light: 3e8,
            monte_carlo_runs: 200,
        }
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
        let draw =
            |rng: &mut ChaCha8Rng| Point::new(rng.random_range(-half..half), rng.random_range(-half..half));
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
        let azimuth_bias = (0..config.bias_model.azimuth_bias_count(np))
            .map(|_| rng.random_range(-config.azimuth_bias_max..=config.azimuth_bias_max))
            .collect();
        let range_bias = (0..config.bias_model.range_bias_count(config.transmitters))
            .map(|_| rng.random_range(0.0..=config.range_bias_max))
            .collect();
        Ok(Self {
            name: format!("random-{seed}"),
            geometry: Geometry {
                receiver: Point::zeros(),
                transmitters,
            },
            truth: RadarState {
                positions,
                azimuth_bias,
                range_bias,
            },
            noise: config.noise,
            bias_model: config.bias_model,
            speed_of_light: 299_792_458.0,
            monte_carlo_runs: 200,
        })
    }

    /// The same scenario under another bias model (the truth keeps the
    /// biases that model has; a common azimuth bias is the mean of
    /// per-target ones).
    pub fn with_bias_model(&self, bias_model: BiasModel) -> Self {
        Self {
            truth: self.truth.restricted_to(bias_model),
            bias_model,
            ..self.clone()
        }
    }

    /// The same scenario with other noise levels.
    pub fn with_noise(&self, noise: NoiseLevels) -> Self {
        Self {
            noise,
            ..self.clone()
        }
    }

    /// The measurements without noise.
    pub fn noise_free(&self) -> Result<Observations> {
        noise_free_observations(&self.geometry, &self.truth, self.noise, self.bias_model)
    }

    /// One noisy draw, reproducible from `seed` (ChaCha8).
    pub fn observe(&self, seed: u64) -> Result<Observations> {
        self.observe_with(&mut ChaCha8Rng::seed_from_u64(seed))
    }

    /// One noisy draw from `rng`: `θ = atan2 + Δθ + σ_θ n`,
    /// `u = ‖r − q‖ + ‖r − rx‖ + δ + σ_u n`.
    pub fn observe_with<R: Rng + ?Sized>(&self, rng: &mut R) -> Result<Observations> {
        let g = &self.geometry;
        self.truth
            .check("truth", self.truth.positions.len(), g.transmitter_count())?;
        let targets = self
            .truth
            .positions
            .iter()
            .enumerate()
            .map(|(p, r)| {
                let azimuth = g.azimuth(r)
                    + self.truth.azimuth_bias_of(p)
                    + self.noise.azimuth_std * standard_normal(rng);
                let bistatic_range = (0..g.transmitter_count())
                    .map(|m| {
                        g.bistatic_range(r, m)
                            + self.truth.range_bias_of(m)
                            + self.noise.bistatic_range_std * standard_normal(rng)
                    })
                    .collect();
                TargetObservation {
                    azimuth,
                    bistatic_range,
                }
            })
            .collect();
        Observations::new(g.clone(), targets, self.noise, self.bias_model)
    }

    /// The Cramér–Rao bound of the scenario under its bias model.
    pub fn crlb(&self) -> Result<RadarCovariance> {
        cramer_rao_bound(&self.geometry, &self.truth, self.noise, self.bias_model)
    }
}
