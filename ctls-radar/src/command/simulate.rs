//! `ctls-radar simulate`: one seeded noisy case of a scenario, as the
//! JSON text `locate` reads.

use serde::{Deserialize, Serialize};

use super::CommandError;
use super::words::{self, Word};
use crate::geodesy::{Enu, Geodetic};
use crate::io::{self, AngleUnit, AzimuthZero, CaseJson, Presentation};
use crate::{AltitudeMode, RandomScenario, ReferenceMode, Scenario};

/// Which scenario `simulate` draws from (`--scenario`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ScenarioKind {
    /// The paper's §4 scenario (`ctls-radar/data/paper.json`).
    #[default]
    Paper,
    /// A random scenario with the paper's settings and the given sizes.
    Random,
}

/// The heights of a 3D case (`--altitude`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SimulateAltitude {
    /// Not given.
    #[default]
    None,
    /// Known exactly.
    Exact,
    /// Measured with [`SimulateSettings::altitude_std`].
    Measured,
}

impl Word for ScenarioKind {
    const WORDS: &'static [(&'static str, Self)] = &[("paper", Self::Paper), ("random", Self::Random)];
}

impl Word for SimulateAltitude {
    const WORDS: &'static [(&'static str, Self)] = &[
        ("none", Self::None),
        ("exact", Self::Exact),
        ("measured", Self::Measured),
    ];
}

/// Everything `simulate` can be told, declared once: the command line's
/// options, the JSON settings and the Python keywords are these fields.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::Args))]
#[serde(default, deny_unknown_fields)]
#[non_exhaustive]
pub struct SimulateSettings {
    /// Which scenario: `paper` (the paper's §4 scenario,
    /// `ctls-radar/data/paper.json`) or `random` (the paper's settings
    /// with the given sizes).
    #[serde(with = "words")]
    #[cfg_attr(feature = "cli", arg(long, value_parser = words::parser::<ScenarioKind>(),
        default_value = SimulateSettings::DEFAULT.scenario.word()))]
    pub scenario: ScenarioKind,
    /// Seed of the noise (and, for `random`, of the geometry).
    #[cfg_attr(feature = "cli", arg(long, default_value_t = SimulateSettings::DEFAULT.seed))]
    pub seed: u64,
    /// Azimuth noise standard deviation (rad; the scenario's by default).
    #[cfg_attr(feature = "cli", arg(long, allow_negative_numbers = true))]
    pub azimuth_std: Option<f64>,
    /// Delay noise standard deviation (s; the scenario's by default).
    #[cfg_attr(feature = "cli", arg(long, allow_negative_numbers = true))]
    pub tdoa_std: Option<f64>,
    /// Transmitters of a random scenario.
    #[cfg_attr(feature = "cli", arg(long, default_value_t = SimulateSettings::DEFAULT.transmitters))]
    pub transmitters: usize,
    /// Targets of a random scenario.
    #[cfg_attr(feature = "cli", arg(long, default_value_t = SimulateSettings::DEFAULT.targets))]
    pub targets: usize,
    /// Write range sums (`bistatic_range`) instead of delays (`tdoa`).
    #[cfg_attr(feature = "cli", arg(long))]
    pub ranges: bool,
    /// Also write the truth (an extra `truth` field `locate` ignores).
    #[cfg_attr(feature = "cli", arg(long))]
    pub truth: bool,
    /// Dimension of the case: 3 puts the illuminators on masts (15–540 m)
    /// and the targets at 1.5–11 km, with elevations.
    #[cfg_attr(feature = "cli", arg(long, default_value_t = SimulateSettings::DEFAULT.dim))]
    pub dim: u8,
    /// Elevation noise σ in 3D (rad; default the azimuth's).
    #[cfg_attr(feature = "cli", arg(long, allow_negative_numbers = true))]
    pub elevation_std: Option<f64>,
    /// No elevations in 3D.
    #[cfg_attr(feature = "cli", arg(long))]
    pub no_elevation: bool,
    /// No azimuths.
    #[cfg_attr(feature = "cli", arg(long))]
    pub no_azimuth: bool,
    /// Heights in 3D: `none` (not given), `exact` (known exactly) or
    /// `measured` (with `altitude_std`).
    #[serde(with = "words")]
    #[cfg_attr(feature = "cli", arg(long, value_parser = words::parser::<SimulateAltitude>(),
        default_value = SimulateSettings::DEFAULT.altitude.word()))]
    pub altitude: SimulateAltitude,
    /// σ of a measured altitude (m).
    #[cfg_attr(feature = "cli", arg(long, allow_negative_numbers = true,
        default_value_t = SimulateSettings::DEFAULT.altitude_std))]
    pub altitude_std: f64,
    /// Probability that a range sum is missing (pattern drawn from the
    /// seed).
    #[cfg_attr(feature = "cli", arg(long, allow_negative_numbers = true,
        default_value_t = SimulateSettings::DEFAULT.missing_rate))]
    pub missing_rate: f64,
    /// Range-sum σ differs by illuminator, from σ/K to σ·K.
    #[cfg_attr(feature = "cli", arg(long, allow_negative_numbers = true))]
    pub noise_spread: Option<f64>,
    /// In 3D, every sensor on the ground plane z = 0.
    #[cfg_attr(feature = "cli", arg(long))]
    pub coplanar: bool,
    /// Scans of the targets as tracks flying level at constant velocity
    /// (angle biases then per track).
    #[cfg_attr(feature = "cli", arg(long, default_value_t = SimulateSettings::DEFAULT.scans))]
    pub scans: usize,
    /// Time between scans (s).
    #[cfg_attr(feature = "cli", arg(long, allow_negative_numbers = true,
        default_value_t = SimulateSettings::DEFAULT.interval))]
    pub interval: f64,
    /// The first K targets (tracks) are references of known position.
    #[cfg_attr(feature = "cli", arg(long, default_value_t = SimulateSettings::DEFAULT.references))]
    pub references: usize,
    /// σ of a reference's reported position (m; default exact).
    #[cfg_attr(feature = "cli", arg(long, allow_negative_numbers = true))]
    pub reference_std: Option<f64>,
    /// Probability that a range sum is a multipath ghost (300–3000 m of
    /// extra path).
    #[cfg_attr(feature = "cli", arg(long, allow_negative_numbers = true,
        default_value_t = SimulateSettings::DEFAULT.ghost_rate))]
    pub ghost_rate: f64,
    /// Write positions as [lat, lon, h] on WGS84, the receiver at
    /// `LAT,LON,H` (3D only).
    #[cfg_attr(feature = "cli", arg(long, value_delimiter = ',', allow_hyphen_values = true))]
    pub geodetic: Option<Vec<f64>>,
    /// Write angles in degrees.
    #[cfg_attr(feature = "cli", arg(long))]
    pub degrees: bool,
    /// Write azimuths clockwise from north.
    #[cfg_attr(feature = "cli", arg(long))]
    pub compass: bool,
}

impl SimulateSettings {
    /// The defaults, which every surface shares.
    pub const DEFAULT: Self = Self {
        scenario: ScenarioKind::Paper,
        seed: 1,
        azimuth_std: None,
        tdoa_std: None,
        transmitters: 10,
        targets: 8,
        ranges: false,
        truth: false,
        dim: 2,
        elevation_std: None,
        no_elevation: false,
        no_azimuth: false,
        altitude: SimulateAltitude::None,
        altitude_std: 30.0,
        missing_rate: 0.0,
        noise_spread: None,
        coplanar: false,
        scans: 1,
        interval: 10.0,
        references: 0,
        reference_std: None,
        ghost_rate: 0.0,
        geodetic: None,
        degrees: false,
        compass: false,
    };
}

impl Default for SimulateSettings {
    fn default() -> Self {
        Self::DEFAULT
    }
}

#[derive(Serialize)]
struct SimulatedCase<T> {
    #[serde(flatten)]
    case: CaseJson,
    #[serde(skip_serializing_if = "Option::is_none")]
    truth: Option<T>,
}

#[derive(Serialize)]
struct TruthJson {
    positions: Vec<Vec<f64>>,
    azimuth_bias: Vec<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    elevation_bias: Option<Vec<f64>>,
    range_bias: Vec<Option<f64>>,
}

fn written<T: Serialize>(case: &SimulatedCase<T>) -> Result<String, CommandError> {
    serde_json::to_string(case).map_err(|e| CommandError::invalid(format!("cannot write the case: {e}")))
}

/// One noisy case, as the JSON text `ctls-radar simulate` writes (one
/// line, no newline); with [`SimulateSettings::truth`] an extra `truth`
/// field that `locate` ignores and [`crlb`](super::crlb) reads.
pub fn simulate(settings: &SimulateSettings) -> Result<String, CommandError> {
    let args = settings;
    let positive = |name: &str, v: Option<f64>| -> Result<Option<f64>, CommandError> {
        match v {
            Some(x) if !(x.is_finite() && x > 0.0) => Err(CommandError::invalid(format!(
                "--{name} must be a positive finite number"
            ))),
            other => Ok(other),
        }
    };
    let azimuth_std = positive("azimuth-std", args.azimuth_std)?;
    let tdoa_std = positive("tdoa-std", args.tdoa_std)?;
    let mut scenario = match args.scenario {
        ScenarioKind::Paper => Scenario::paper(),
        ScenarioKind::Random => {
            if args.transmitters == 0 || args.targets == 0 {
                return Err(CommandError::invalid(
                    "--transmitters and --targets must be at least 1",
                ));
            }
            let mut s = Scenario::random(
                &RandomScenario {
                    transmitters: args.transmitters,
                    targets: args.targets,
                    ..Default::default()
                },
                args.seed,
            )?;
            s.speed_of_light = 3e8;
            s
        }
    };
    let c = scenario.speed_of_light;
    let (a0, r0) = (
        scenario.azimuth_std.unwrap_or(0.02),
        scenario.range_std.first().copied().unwrap_or(0.03),
    );
    scenario = scenario.with_noise(azimuth_std.unwrap_or(a0), tdoa_std.map_or(r0, |t| c * t));
    simulate_scenario(args, &scenario)
}

fn simulate_scenario(args: &SimulateSettings, scenario: &Scenario) -> Result<String, CommandError> {
    let invalid = CommandError::invalid;
    let mut s = scenario.clone();
    match args.dim {
        2 => {
            if args.altitude != SimulateAltitude::None
                || args.elevation_std.is_some()
                || args.no_elevation
                || args.coplanar
            {
                return Err(invalid(
                    "--altitude, --elevation-std, --no-elevation and --coplanar need --dim 3",
                ));
            }
        }
        3 => {
            s = s.lifted_to_3d();
            if args.coplanar {
                s = s.with_coplanar_sensors();
            }
        }
        d => return Err(CommandError::invalid(format!("--dim must be 2 or 3, got {d}"))),
    }
    if !(0.0..1.0).contains(&args.missing_rate) {
        return Err(invalid("--missing-rate must lie in [0, 1)"));
    }
    if let Some(e) = args.elevation_std {
        if !(e.is_finite() && e > 0.0) {
            return Err(invalid("--elevation-std must be a positive finite number"));
        }
        s.elevation_std = Some(e);
    }
    if args.no_elevation {
        s.elevation_std = None;
    }
    if args.no_azimuth {
        s.azimuth_std = None;
    }
    if !(args.altitude_std.is_finite() && args.altitude_std > 0.0) {
        return Err(invalid("--altitude-std must be a positive finite number"));
    }
    s.altitude = match args.altitude {
        SimulateAltitude::None => AltitudeMode::Absent,
        SimulateAltitude::Exact => AltitudeMode::Exact,
        SimulateAltitude::Measured => AltitudeMode::Measured(args.altitude_std),
    };
    if let Some(k) = args.noise_spread {
        if !(k.is_finite() && k >= 1.0) {
            return Err(invalid("--noise-spread must be a finite number >= 1"));
        }
        s = s.with_noise_spread(k);
    }
    s = s.with_missing_pattern(args.missing_rate, args.seed);
    if args.scans == 0 || !(args.interval.is_finite() && args.interval > 0.0) {
        return Err(invalid(
            "--scans must be at least 1 and --interval a positive number of seconds",
        ));
    }
    if args.scans > 1 {
        s = s.tracks(args.scans, args.interval, args.seed);
    }
    if args.references > 0 {
        let mode = match args.reference_std {
            None => ReferenceMode::Exact,
            Some(v) if v.is_finite() && v > 0.0 => ReferenceMode::Prior(v),
            Some(_) => return Err(invalid("--reference-std must be a positive finite number")),
        };
        s = s.with_references(args.references, mode);
    }
    if !(0.0..1.0).contains(&args.ghost_rate) {
        return Err(invalid("--ghost-rate must lie in [0, 1)"));
    }
    s = s.with_ghosts(args.ghost_rate);
    let mut presentation = Presentation::default();
    if args.degrees {
        presentation.angles.unit = AngleUnit::Deg;
    }
    if args.compass {
        presentation.angles.azimuth = AzimuthZero::CwFromNorth;
    }
    if let Some(g) = &args.geodetic {
        if args.dim != 3 {
            return Err(invalid("--geodetic needs --dim 3"));
        }
        if !(g.len() == 3 && g.iter().all(|v| v.is_finite()) && (-90.0..=90.0).contains(&g[0])) {
            return Err(invalid("--geodetic: LAT,LON,H with the latitude in [−90, 90]"));
        }
        let origin = Geodetic::new(g[0], g[1], g[2]);
        // The scenario's frame becomes ENU at the receiver.
        let shift = s.receiver;
        s.receiver -= shift;
        s.transmitters.iter_mut().for_each(|q| *q -= shift);
        s.truth.positions.iter_mut().for_each(|r| *r -= shift);
        let enu = Enu::at(&origin);
        presentation.geodetic = Some(io::GeodeticFrame {
            solve: enu,
            output: enu,
        });
    }
    let case = s.observe(args.seed)?;
    let ids: Vec<Option<String>> = (0..case.target_count())
        .map(|p| Some(format!("t{}", p + 1)))
        .collect();
    let form = if args.ranges {
        io::RangeForm::RangeSums
    } else {
        io::RangeForm::Delays {
            speed_of_light: scenario.speed_of_light,
        }
    };
    let dim = case.dimension().count();
    let truth = s.effective_truth();
    let a = presentation.angles;
    let out = SimulatedCase {
        case: io::present_case(io::case_json(&case, &ids, form), &presentation)?,
        truth: args.truth.then(|| TruthJson {
            positions: truth
                .positions
                .iter()
                .map(|r| match presentation.geodetic {
                    Some(g) => {
                        let p = g.solve.to_geodetic(r);
                        vec![p.latitude, p.longitude, p.height]
                    }
                    None => r.iter().take(dim).copied().collect(),
                })
                .collect(),
            azimuth_bias: truth
                .azimuth_bias
                .iter()
                .map(|&b| a.azimuth_bias_out(b))
                .collect(),
            elevation_bias: (dim == 3)
                .then(|| truth.elevation_bias.iter().map(|&b| a.magnitude_out(b)).collect()),
            range_bias: truth.range_bias.clone(),
        }),
    };
    written(&out)
}
