//! The JSON contract of the `ctls-radar` command line (`docs/cli.md`):
//! one case in, one result out.
//!
//! ```
//! use ctls_radar::json;
//! let case = r#"{
//!   "transmitters": [[12000, -3500], [-20000, 8000], [5000, 15000], [-8000, -12000]],
//!   "targets": [{"id": "t1", "azimuth": 0.7854,
//!                "bistatic_range": [53108.7, 70045.5, 44095.7, 70804.9]}],
//!   "noise": {"azimuth_std": 0.02, "bistatic_range_std": 5.0},
//!   "bias_model": {"azimuth": "none", "range": "none"}
//! }"#;
//! let (obs, ids) = json::parse_case(case)?;
//! let estimate = ctls_radar::locate(&obs, &Default::default())?;
//! let out = json::result_json(&obs, &ids, &estimate, "default");
//! assert!(out.diagnostics.converged);
//! let [x, y] = out.targets[0].position;
//! assert!((x - 20_000.0).abs() < 50.0 && (y - 20_000.0).abs() < 50.0);
//! # Ok::<(), ctls_radar::RadarError>(())
//! ```

use serde::{Deserialize, Serialize};

use crate::detections::{
    Altitude, AngleBias, DetectionBiases, DetectionEstimate, Detections, Dimension, Measured, Point3,
    Reference, TargetDetections,
};
use crate::error::{Result, invalid};
use crate::estimate::Estimate;
use crate::geodesy::{Enu, Geodetic};
use crate::geometry::{
    AzimuthBias, BiasModel, Geometry, NoiseLevels, Observations, Point, RangeBias, TargetObservation,
};
use crate::identifiability::exact_model_counts;
use crate::state::RadarState;

/// The default speed of light (m/s).
pub const SPEED_OF_LIGHT: f64 = 299_792_458.0;

/// One case, as read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseJson {
    /// Receiver position (m), `[x, y]` or `[x, y, z]`; default the origin.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub receiver: Option<Vec<f64>>,
    /// Transmitter positions (m), each `[x, y]` or `[x, y, z]`.
    pub transmitters: Vec<Vec<f64>>,
    /// The targets' measurements.
    pub targets: Vec<TargetJson>,
    /// Noise levels.
    pub noise: NoiseJson,
    /// Bias model, default `per_target` / `per_transmitter` / no elevation
    /// bias.
    #[serde(default)]
    pub bias_model: BiasModelJson,
    /// Speed of light for `tdoa` (m/s), default 299 792 458.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_of_light: Option<f64>,
    /// The frame of every position, default local Cartesian metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame: Option<FrameJson>,
    /// The unit and zero of every angle, default rad counter-clockwise
    /// from +x.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub angles: Option<AnglesJson>,
}

/// The frame of a case's positions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum FrameJson {
    /// Cartesian metres (version 1).
    Local,
    /// `[latitude_deg, longitude_deg, height_m]` on WGS84, solved in
    /// East-North-Up metres.
    Geodetic {
        /// `[lat, lon, h]` of the ENU origin of the output covariances;
        /// default the receiver.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        origin: Option<Vec<f64>>,
    },
}

/// How a case writes its angles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnglesJson {
    /// `rad` (default) or `deg`.
    #[serde(default)]
    pub unit: AngleUnit,
    /// `ccw_from_x` (default) or `cw_from_north`.
    #[serde(default)]
    pub azimuth: AzimuthZero,
}

/// The unit of every angle of a case.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AngleUnit {
    /// Radians.
    #[default]
    Rad,
    /// Degrees.
    Deg,
}

/// Where azimuths start and which way they turn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AzimuthZero {
    /// 0 along +x (east), counter-clockwise (the mathematical convention).
    #[default]
    CcwFromX,
    /// 0 at north (+y), clockwise (the compass).
    CwFromNorth,
}

impl AnglesJson {
    fn scale(self) -> f64 {
        match self.unit {
            AngleUnit::Rad => 1.0,
            AngleUnit::Deg => std::f64::consts::PI / 180.0,
        }
    }

    /// An azimuth as written, in rad counter-clockwise from +x.
    pub fn azimuth_in(self, v: f64) -> f64 {
        let v = v * self.scale();
        match self.azimuth {
            AzimuthZero::CcwFromX => v,
            AzimuthZero::CwFromNorth => std::f64::consts::FRAC_PI_2 - v,
        }
    }

    /// An azimuth in rad counter-clockwise from +x, as written.
    pub fn azimuth_out(self, v: f64) -> f64 {
        let v = match self.azimuth {
            AzimuthZero::CcwFromX => v,
            AzimuthZero::CwFromNorth => std::f64::consts::FRAC_PI_2 - v,
        };
        v / self.scale()
    }

    /// An azimuth bias (measured − true) in rad counter-clockwise, as
    /// written: the compass turns the other way, so its sign flips.
    pub fn azimuth_bias_out(self, b: f64) -> f64 {
        match self.azimuth {
            AzimuthZero::CcwFromX => b / self.scale(),
            AzimuthZero::CwFromNorth => -b / self.scale(),
        }
    }

    /// An azimuth bias as written, in rad counter-clockwise (the inverse
    /// of [`azimuth_bias_out`](Self::azimuth_bias_out)).
    pub fn azimuth_bias_in(self, b: f64) -> f64 {
        match self.azimuth {
            AzimuthZero::CcwFromX => b * self.scale(),
            AzimuthZero::CwFromNorth => -b * self.scale(),
        }
    }

    /// An elevation, a standard deviation or an elevation bias as written,
    /// in rad.
    pub fn magnitude_in(self, v: f64) -> f64 {
        v * self.scale()
    }

    /// The same in rad, as written.
    pub fn magnitude_out(self, v: f64) -> f64 {
        v / self.scale()
    }
}

/// One target's measurements, as read; `null` marks one not made.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TargetJson {
    /// Echoed back.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub id: Option<String>,
    /// Azimuth (rad, any branch); absent or `null`: not measured.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub azimuth: Option<f64>,
    /// Elevation (rad, 3D only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub elevation: Option<f64>,
    /// Height `z` (m, 3D only): exact unless `altitude_std` is given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub altitude: Option<f64>,
    /// Standard deviation of a measured `altitude` (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub altitude_std: Option<f64>,
    /// This target's azimuth noise (rad), overriding `noise.azimuth_std`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub azimuth_std: Option<f64>,
    /// This target's elevation noise (rad), overriding `noise.elevation_std`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub elevation_std: Option<f64>,
    /// `M` range sums (m), `null` where missing …
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "optional_values"
    )]
    pub bistatic_range: Option<Vec<Option<f64>>>,
    /// … or `M` delays after the direct signal (s).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "optional_values"
    )]
    pub tdoa: Option<Vec<Option<f64>>>,
    /// Per-measurement range-sum noise (m), `null` meaning `noise.*`.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "optional_values"
    )]
    pub bistatic_range_std: Option<Vec<Option<f64>>>,
    /// Per-measurement delay noise (s), `null` meaning `noise.*`.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "optional_values"
    )]
    pub tdoa_std: Option<Vec<Option<f64>>>,
    /// The track it belongs to (required under `per_track`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub track: Option<String>,
    /// When it was seen (s), echoed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time: Option<f64>,
    /// A reference target's position (case frame).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub known_position: Option<Vec<f64>>,
    /// Its σ per axis (m); absent: exact.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub known_position_std: Option<f64>,
}

impl TargetJson {
    /// Whether the target uses only what version 1 of the contract has.
    fn is_version_1(&self) -> bool {
        self.azimuth.is_some()
            && self.elevation.is_none()
            && self.altitude.is_none()
            && self.altitude_std.is_none()
            && self.azimuth_std.is_none()
            && self.elevation_std.is_none()
            && self.bistatic_range_std.is_none()
            && self.tdoa_std.is_none()
            && self.track.is_none()
            && self.time.is_none()
            && self.known_position.is_none()
            && self.known_position_std.is_none()
            && self
                .bistatic_range
                .iter()
                .chain(&self.tdoa)
                .all(|v| v.iter().all(Option::is_some))
    }
}

/// A JSON array read into a `Vec` reserved for `CAP` elements up front:
/// serde's own `Vec` starts empty (JSON gives no length), and a line of
/// range sums would grow it three times.
struct Seq<T, const CAP: usize>(Vec<T>);

impl<'de, T: Deserialize<'de>, const CAP: usize> Deserialize<'de> for Seq<T, CAP> {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct Visit<T, const CAP: usize>(std::marker::PhantomData<T>);
        impl<'de, T: Deserialize<'de>, const CAP: usize> serde::de::Visitor<'de> for Visit<T, CAP> {
            type Value = Seq<T, CAP>;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a sequence")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> std::result::Result<Self::Value, A::Error> {
                let mut v = Vec::with_capacity(seq.size_hint().unwrap_or(CAP).min(4096));
                while let Some(x) = seq.next_element()? {
                    v.push(x);
                }
                Ok(Seq(v))
            }
        }
        d.deserialize_seq(Visit::<T, CAP>(std::marker::PhantomData))
    }
}

/// Up to this many transmitters take one allocation per list.
const TYPICAL_TRANSMITTERS: usize = 16;

fn optional_values<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> std::result::Result<Option<Vec<Option<f64>>>, D::Error> {
    Ok(Option::<Seq<Option<f64>, TYPICAL_TRANSMITTERS>>::deserialize(d)?.map(|s| s.0))
}

/// Noise levels, as read: each required only where some measurement has
/// no standard deviation of its own.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct NoiseJson {
    /// Azimuth noise (rad).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub azimuth_std: Option<f64>,
    /// Elevation noise (rad).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub elevation_std: Option<f64>,
    /// Range-sum noise (m) …
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bistatic_range_std: Option<f64>,
    /// … or delay noise (s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tdoa_std: Option<f64>,
}

/// The bias model's words.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct BiasModelJson {
    /// `per_target`, `per_track`, `common` or `none`.
    #[serde(default)]
    pub azimuth: AzimuthWord,
    /// `per_transmitter` or `none`.
    #[serde(default)]
    pub range: RangeWord,
    /// `per_target`, `per_track`, `common` or `none` (the default) for
    /// elevations.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub elevation: Option<AzimuthWord>,
}

/// Azimuth bias words.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AzimuthWord {
    /// One per target.
    #[default]
    PerTarget,
    /// One per track (`targets[].track`).
    PerTrack,
    /// One for the antenna.
    Common,
    /// None.
    None,
}

/// Range bias words.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RangeWord {
    /// One per transmitter.
    #[default]
    PerTransmitter,
    /// None.
    None,
}

impl From<AzimuthWord> for AngleBias {
    fn from(w: AzimuthWord) -> Self {
        match w {
            AzimuthWord::PerTarget => Self::PerTarget,
            AzimuthWord::PerTrack => Self::PerTrack,
            AzimuthWord::Common => Self::Common,
            AzimuthWord::None => Self::None,
        }
    }
}

impl From<AngleBias> for AzimuthWord {
    fn from(b: AngleBias) -> Self {
        match b {
            AngleBias::PerTarget => Self::PerTarget,
            AngleBias::PerTrack => Self::PerTrack,
            AngleBias::Common => Self::Common,
            AngleBias::None => Self::None,
        }
    }
}

impl From<AzimuthBias> for AzimuthWord {
    fn from(b: AzimuthBias) -> Self {
        AngleBias::from(b).into()
    }
}

impl From<BiasModelJson> for DetectionBiases {
    fn from(b: BiasModelJson) -> Self {
        Self {
            azimuth: b.azimuth.into(),
            elevation: b.elevation.unwrap_or(AzimuthWord::None).into(),
            range: range_bias(b.range),
        }
    }
}

impl From<DetectionBiases> for BiasModelJson {
    fn from(b: DetectionBiases) -> Self {
        Self {
            azimuth: b.azimuth.into(),
            elevation: (b.elevation != AngleBias::None).then(|| b.elevation.into()),
            range: match b.range {
                RangeBias::PerTransmitter => RangeWord::PerTransmitter,
                RangeBias::None => RangeWord::None,
            },
        }
    }
}

fn range_bias(w: RangeWord) -> RangeBias {
    match w {
        RangeWord::PerTransmitter => RangeBias::PerTransmitter,
        RangeWord::None => RangeBias::None,
    }
}

impl From<BiasModelJson> for BiasModel {
    /// The 2D pipeline's bias model; `per_track` (which only a detections
    /// case can have: such a case is never version 1) reads as
    /// `per_target`.
    fn from(b: BiasModelJson) -> Self {
        Self {
            azimuth: AngleBias::from(b.azimuth)
                .planar()
                .unwrap_or(AzimuthBias::PerTarget),
            range: match b.range {
                RangeWord::PerTransmitter => RangeBias::PerTransmitter,
                RangeWord::None => RangeBias::None,
            },
        }
    }
}

impl From<BiasModel> for BiasModelJson {
    fn from(b: BiasModel) -> Self {
        Self {
            azimuth: b.azimuth.into(),
            range: match b.range {
                RangeBias::PerTransmitter => RangeWord::PerTransmitter,
                RangeBias::None => RangeWord::None,
            },
            elevation: None,
        }
    }
}

/// A value that must be written as a JSON object: serde's derived structs
/// also accept arrays (`"noise": [0.02]`), which only confuses.
struct ObjectOnly<T>(T);

impl<'de, T: Deserialize<'de>> Deserialize<'de> for ObjectOnly<T> {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct Visit<T>(std::marker::PhantomData<T>);
        impl<'de, T: Deserialize<'de>> serde::de::Visitor<'de> for Visit<T> {
            type Value = T;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a JSON object")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, map: A) -> std::result::Result<T, A::Error> {
                T::deserialize(serde::de::value::MapAccessDeserializer::new(map))
            }
        }
        d.deserialize_map(Visit(std::marker::PhantomData)).map(ObjectOnly)
    }
}

/// The case as parsed, before the checks that need more than its syntax.
#[derive(Deserialize)]
struct RawCase {
    #[serde(default)]
    receiver: Option<Seq<f64, 2>>,
    transmitters: Seq<Seq<f64, 2>, TYPICAL_TRANSMITTERS>,
    targets: Seq<ObjectOnly<TargetJson>, 16>,
    noise: ObjectOnly<NoiseJson>,
    #[serde(default)]
    bias_model: Option<ObjectOnly<BiasModelJson>>,
    #[serde(default)]
    speed_of_light: Option<f64>,
    #[serde(default)]
    frame: Option<FrameJson>,
    #[serde(default)]
    angles: Option<ObjectOnly<AnglesJson>>,
}

/// A validated case of either kind.
#[derive(Debug, Clone, PartialEq)]
pub enum ParsedCase {
    /// The seed paper's kind — 2D, every azimuth and range sum present,
    /// one noise level per kind — solved by the paper's pipeline and the
    /// ML refinement ([`locate`](crate::locate)).
    Planar(Observations),
    /// Anything else version 2 allows (3D, elevations, altitudes, missing
    /// or individually weighted measurements), solved by
    /// [`locate_detections`](crate::locate_detections).
    Detections(Detections),
}

/// Parses and validates one case of either kind; returns it and the
/// targets' ids. Errors name the field (`targets[1].azimuth: …`).
pub fn parse(text: &str) -> Result<(ParsedCase, Vec<Option<String>>)> {
    parse_presented(text).map(|(case, ids, _)| (case, ids))
}

/// How a case writes its angles and positions, for writing its result
/// the same way.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Presentation {
    /// Unit and zero of the angles.
    pub angles: AnglesJson,
    /// Under a geodetic frame: the receiver's ENU frame the case is solved
    /// in, and the frame the covariances are written in.
    pub geodetic: Option<GeodeticFrame>,
}

/// The two ENU frames of a geodetic case.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeodeticFrame {
    /// ENU at the receiver: the solve's frame (angles are measured in it).
    pub solve: Enu,
    /// ENU at `frame.origin` (default the receiver): covariances and
    /// `position_enu` are written in it.
    pub output: Enu,
}

/// [`parse`], and how the case writes its angles and positions.
pub fn parse_presented(text: &str) -> Result<(ParsedCase, Vec<Option<String>>, Presentation)> {
    // Valid input takes the fast parser; only a failure is parsed again,
    // by serde_json with path tracking, to name the field. Both round
    // every number correctly, so they read the same case.
    let raw = match sonic_rs::from_str::<ObjectOnly<RawCase>>(text) {
        Ok(raw) => raw,
        Err(_) => parse_with_path(text)?,
    };
    case_from_raw(raw.0).and_then(classify)
}

/// Parses and validates one case of the paper's kind (version 1 of the
/// contract); a case that needs the detections estimator is an error
/// saying so (use [`parse`]).
pub fn parse_case(text: &str) -> Result<(Observations, Vec<Option<String>>)> {
    match parse(text)? {
        (ParsedCase::Planar(obs), ids) => Ok((obs, ids)),
        (ParsedCase::Detections(_), _) => Err(invalid(
            "input",
            "the case uses version-2 fields (3D, elevation, altitude, missing or per-measurement noise): \
             parse it with json::parse and solve it with locate_detections",
        )),
    }
}

fn parse_with_path(text: &str) -> Result<ObjectOnly<RawCase>> {
    let mut de = serde_json::Deserializer::from_str(text);
    let raw: ObjectOnly<RawCase> = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        let field = if path == "." || path.is_empty() {
            "input".to_string()
        } else {
            path
        };
        let reason = if inner.is_eof() {
            format!("the JSON ends too early ({inner})")
        } else {
            inner.to_string()
        };
        invalid(field, reason)
    })?;
    de.end()
        .map_err(|e| invalid("input", format!("trailing characters after the case ({e})")))?;
    Ok(raw)
}

fn case_from_raw(raw: RawCase) -> Result<CaseJson> {
    Ok(CaseJson {
        receiver: raw.receiver.map(|r| r.0),
        transmitters: raw.transmitters.0.into_iter().map(|q| q.0).collect(),
        targets: raw.targets.0.into_iter().map(|t| t.0).collect(),
        noise: raw.noise.0,
        bias_model: raw.bias_model.map(|b| b.0).unwrap_or_default(),
        speed_of_light: raw.speed_of_light,
        frame: raw.frame,
        angles: raw.angles.map(|a| a.0),
    })
}

/// Whether a case uses only what version 1 of the contract has.
fn is_version_1(case: &CaseJson) -> bool {
    case.receiver.as_ref().is_none_or(|r| r.len() == 2)
        && case.transmitters.iter().all(|q| q.len() == 2)
        && case.noise.azimuth_std.is_some()
        && case.bias_model.elevation.is_none_or(|w| w == AzimuthWord::None)
        && case.bias_model.azimuth != AzimuthWord::PerTrack
        && case.frame.is_none()
        && case.angles.is_none()
        && case.targets.iter().all(TargetJson::is_version_1)
}

fn classify(case: CaseJson) -> Result<(ParsedCase, Vec<Option<String>>, Presentation)> {
    if is_version_1(&case) {
        into_observations(case).map(|(o, ids)| (ParsedCase::Planar(o), ids, Presentation::default()))
    } else {
        into_detections(case).map(|(d, ids, p)| (ParsedCase::Detections(d), ids, p))
    }
}

/// `field` is named only on failure: formatting it for every transmitter
/// cost more than the rest of the check.
fn pair(field: impl FnOnce() -> String, v: &[f64]) -> Result<[f64; 2]> {
    match v {
        [x, y] => Ok([*x, *y]),
        _ => Err(invalid(
            field(),
            format!("expected [x, y], got {} values", v.len()),
        )),
    }
}

/// Validates a parsed case of the paper's kind (see [`parse_case`]).
pub fn case_to_observations(case: &CaseJson) -> Result<(Observations, Vec<Option<String>>)> {
    if !is_version_1(case) {
        return Err(invalid(
            "input",
            "the case uses version-2 fields: validate it with json::case_to_detections",
        ));
    }
    into_observations(case.clone())
}

/// Validates a parsed case of any kind as [`Detections`].
pub fn case_to_detections(case: &CaseJson) -> Result<(Detections, Vec<Option<String>>)> {
    into_detections(case.clone()).map(|(d, ids, _)| (d, ids))
}

/// Latitude and longitude in range, every value finite.
fn geodetic_point(field: impl Fn() -> String, v: &[f64]) -> Result<Geodetic> {
    let [lat, lon, h] = v else {
        return Err(invalid(
            field(),
            format!(
                "expected [latitude_deg, longitude_deg, height_m] under a geodetic frame, got {} values",
                v.len()
            ),
        ));
    };
    if !(lat.is_finite() && (-90.0..=90.0).contains(lat)) {
        return Err(invalid(
            field(),
            format!("latitude must lie in [−90, 90] degrees, got {lat}"),
        ));
    }
    if !(lon.is_finite() && (-360.0..=360.0).contains(lon)) {
        return Err(invalid(
            field(),
            format!("longitude must lie in [−360, 360] degrees, got {lon}"),
        ));
    }
    if !h.is_finite() {
        return Err(invalid(
            field(),
            format!("height must be a finite number, got {h}"),
        ));
    }
    Ok(Geodetic::new(*lat, *lon, *h))
}

fn positive(field: impl FnOnce() -> String, v: f64) -> Result<f64> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(invalid(
            field(),
            format!("must be a positive finite number, got {v}"),
        ))
    }
}

fn speed_of_light(case: &CaseJson) -> Result<f64> {
    let c = case.speed_of_light.unwrap_or(SPEED_OF_LIGHT);
    if c.is_finite() && c > 0.0 {
        Ok(c)
    } else {
        Err(invalid(
            "speed_of_light",
            format!("must be a positive finite number, got {c}"),
        ))
    }
}

/// The case-wide range-sum std (m) from `noise`, if given.
fn global_range_std(noise: &NoiseJson, c: f64) -> Result<Option<f64>> {
    match (noise.bistatic_range_std, noise.tdoa_std) {
        (Some(s), None) => Ok(Some(s)),
        (None, Some(t)) => positive(|| "noise.tdoa_std".into(), t).map(|t| Some(c * t)),
        (Some(_), Some(_)) => Err(invalid("noise", "give bistatic_range_std or tdoa_std, not both")),
        (None, None) => Ok(None),
    }
}

/// [`case_to_observations`], moving the measurements and ids.
fn into_observations(case: CaseJson) -> Result<(Observations, Vec<Option<String>>)> {
    let receiver = match &case.receiver {
        Some(r) => pair(|| "receiver".into(), r).map(|r| Point::new(r[0], r[1]))?,
        None => Point::zeros(),
    };
    let geometry = Geometry {
        receiver,
        transmitters: case
            .transmitters
            .iter()
            .enumerate()
            .map(|(m, q)| pair(|| format!("transmitters[{m}]"), q).map(|q| Point::new(q[0], q[1])))
            .collect::<Result<_>>()?,
    };
    let c = speed_of_light(&case)?;
    let Some(bistatic_range_std) = global_range_std(&case.noise, c)? else {
        return Err(invalid("noise", "bistatic_range_std or tdoa_std is required"));
    };
    let noise = NoiseLevels {
        azimuth_std: case.noise.azimuth_std.unwrap_or(f64::NAN),
        bistatic_range_std,
    };
    let m = geometry.transmitters.len();
    let baselines: Vec<f64> = (0..m).map(|j| geometry.baseline(j)).collect();
    let mut targets = Vec::with_capacity(case.targets.len());
    let mut ids = Vec::with_capacity(case.targets.len());
    // Every value is present here (`is_version_1`).
    let present =
        |v: Vec<Option<f64>>| -> Vec<f64> { v.into_iter().map(|u| u.unwrap_or(f64::NAN)).collect() };
    for (p, t) in case.targets.into_iter().enumerate() {
        let bistatic_range = match (t.bistatic_range, t.tdoa) {
            (Some(u), None) => present(u),
            (None, Some(tau)) => {
                let mut tau = present(tau);
                if tau.len() != m {
                    return Err(invalid(
                        format!("targets[{p}].tdoa"),
                        format!("expected {m} values (one per transmitter), got {}", tau.len()),
                    ));
                }
                if let Some(j) = tau.iter().position(|v| !v.is_finite()) {
                    return Err(invalid(
                        format!("targets[{p}].tdoa[{j}]"),
                        "must be a finite number",
                    ));
                }
                for (t, d) in tau.iter_mut().zip(&baselines) {
                    *t = c * *t + d;
                }
                tau
            }
            (Some(_), Some(_)) => {
                return Err(invalid(
                    format!("targets[{p}]"),
                    "give bistatic_range or tdoa, not both",
                ));
            }
            (None, None) => {
                return Err(invalid(
                    format!("targets[{p}]"),
                    "bistatic_range or tdoa is required",
                ));
            }
        };
        targets.push(TargetObservation {
            azimuth: t.azimuth.unwrap_or(f64::NAN),
            bistatic_range,
        });
        ids.push(t.id);
    }
    let obs = Observations::new(geometry, targets, noise, case.bias_model.into())?;
    Ok((obs, ids))
}

/// A position of the case's dimension (`z = 0` in 2D).
fn point(field: impl FnOnce() -> String, v: &[f64], dim: Dimension, like: &str) -> Result<Point3> {
    match (dim, v) {
        (Dimension::Two, [x, y]) => Ok(Point3::new(*x, *y, 0.0)),
        (Dimension::Three, [x, y, z]) => Ok(Point3::new(*x, *y, *z)),
        _ => Err(invalid(
            field(),
            format!(
                "expected {} like {like}, got {} values",
                if dim == Dimension::Two {
                    "[x, y]"
                } else {
                    "[x, y, z]"
                },
                v.len()
            ),
        )),
    }
}

fn dimension_of(field: &str, v: &[f64]) -> Result<Dimension> {
    match v.len() {
        2 => Ok(Dimension::Two),
        3 => Ok(Dimension::Three),
        n => Err(invalid(
            field,
            format!("expected [x, y] or [x, y, z], got {n} values"),
        )),
    }
}

/// A list of `M` optional values: the field's length checked.
fn list_of(
    field: impl Fn() -> String,
    v: Option<Vec<Option<f64>>>,
    m: usize,
) -> Result<Option<Vec<Option<f64>>>> {
    match v {
        Some(v) if v.len() != m => Err(invalid(
            field(),
            format!(
                "expected {m} values (one per transmitter, null where missing), got {}",
                v.len()
            ),
        )),
        other => Ok(other),
    }
}

/// [`case_to_detections`], moving the measurements and ids.
fn into_detections(mut case: CaseJson) -> Result<(Detections, Vec<Option<String>>, Presentation)> {
    let angles = case.angles.unwrap_or_default();
    let mut presentation = Presentation {
        angles,
        geodetic: None,
    };
    if let Some(FrameJson::Geodetic { origin }) = &case.frame {
        // Every position to ENU at the receiver, where the angles are.
        let Some(rx) = &case.receiver else {
            return Err(invalid("receiver", "is required under a geodetic frame"));
        };
        let rx = geodetic_point(|| "receiver".into(), rx)?;
        let solve = Enu::at(&rx);
        let output = match origin {
            Some(o) => Enu::at(&geodetic_point(|| "frame.origin".into(), o)?),
            None => solve,
        };
        presentation.geodetic = Some(GeodeticFrame { solve, output });
        let to_enu = |field: &dyn Fn() -> String, v: &mut Vec<f64>| -> Result<()> {
            let r = solve.from_geodetic(&geodetic_point(field, v)?);
            *v = vec![r.x, r.y, r.z];
            Ok(())
        };
        if let Some(r) = &mut case.receiver {
            to_enu(&|| "receiver".into(), r)?;
        }
        for (m, q) in case.transmitters.iter_mut().enumerate() {
            to_enu(&|| format!("transmitters[{m}]"), q)?;
        }
        for (p, t) in case.targets.iter_mut().enumerate() {
            if let Some(k) = &mut t.known_position {
                to_enu(&|| format!("targets[{p}].known_position"), k)?;
            }
        }
    }
    if angles != AnglesJson::default() {
        let n = &mut case.noise;
        n.azimuth_std = n.azimuth_std.map(|v| angles.magnitude_in(v));
        n.elevation_std = n.elevation_std.map(|v| angles.magnitude_in(v));
        for t in &mut case.targets {
            t.azimuth = t.azimuth.map(|v| angles.azimuth_in(v));
            t.azimuth_std = t.azimuth_std.map(|v| angles.magnitude_in(v));
            t.elevation = t.elevation.map(|v| angles.magnitude_in(v));
            t.elevation_std = t.elevation_std.map(|v| angles.magnitude_in(v));
        }
    }
    let (dim, like) = match (&case.receiver, case.transmitters.first()) {
        (Some(r), _) => (dimension_of("receiver", r)?, "the receiver"),
        (None, Some(q)) => (dimension_of("transmitters[0]", q)?, "transmitters[0]"),
        (None, None) => return Err(invalid("transmitters", "at least one transmitter is required")),
    };
    let receiver = match &case.receiver {
        Some(r) => point(|| "receiver".into(), r, dim, like)?,
        None => Point3::zeros(),
    };
    let transmitters: Vec<Point3> = case
        .transmitters
        .iter()
        .enumerate()
        .map(|(m, q)| point(|| format!("transmitters[{m}]"), q, dim, like))
        .collect::<Result<_>>()?;
    let c = speed_of_light(&case)?;
    let noise = &case.noise;
    let azimuth_std = noise
        .azimuth_std
        .map(|s| positive(|| "noise.azimuth_std".into(), s))
        .transpose()?;
    let elevation_std = noise
        .elevation_std
        .map(|s| positive(|| "noise.elevation_std".into(), s))
        .transpose()?;
    let range_std = global_range_std(noise, c)?
        .map(|s| positive(|| "noise.bistatic_range_std".into(), s))
        .transpose()?;
    let biases: DetectionBiases = case.bias_model.into();
    if dim == Dimension::Two && biases.elevation != AngleBias::None {
        return Err(invalid(
            "bias_model.elevation",
            "a 2D case has no elevations (give [x, y, z] positions)",
        ));
    }
    let m = transmitters.len();
    let baselines: Vec<f64> = transmitters.iter().map(|q| (q - receiver).norm()).collect();
    let mut targets = Vec::with_capacity(case.targets.len());
    let mut ids = Vec::with_capacity(case.targets.len());
    for (p, t) in case.targets.into_iter().enumerate() {
        let field = |name: &str| format!("targets[{p}].{name}");
        let angle = |value: Option<f64>,
                     own: Option<f64>,
                     global: Option<f64>,
                     name: &str|
         -> Result<Option<Measured>> {
            let std_name = format!("{name}_std");
            match (value, own) {
                (None, Some(_)) => Err(invalid(field(&std_name), format!("given without an {name}"))),
                (None, None) => Ok(None),
                (Some(v), own) => {
                    let std = match (own, global) {
                        (Some(s), _) => positive(|| field(&std_name), s)?,
                        (None, Some(g)) => g,
                        (None, None) => {
                            return Err(invalid(
                                format!("noise.{std_name}"),
                                format!("is required: targets[{p}] has an {name} without its own {std_name}"),
                            ));
                        }
                    };
                    Ok(Some(Measured::new(v, std)))
                }
            }
        };
        let azimuth = angle(t.azimuth, t.azimuth_std, azimuth_std, "azimuth")?;
        let elevation = angle(t.elevation, t.elevation_std, elevation_std, "elevation")?;
        let altitude = match (t.altitude, t.altitude_std) {
            (None, None) => None,
            (None, Some(_)) => return Err(invalid(field("altitude_std"), "given without an altitude")),
            (Some(a), None) => Some(Altitude::Exact(a)),
            (Some(a), Some(s)) => Some(Altitude::Measured(Measured::new(
                a,
                positive(|| field("altitude_std"), s)?,
            ))),
        };
        let values = match (t.bistatic_range, t.tdoa) {
            (Some(u), None) => list_of(|| field("bistatic_range"), Some(u), m)?.unwrap_or_default(),
            (None, Some(tau)) => {
                let mut tau = list_of(|| field("tdoa"), Some(tau), m)?.unwrap_or_default();
                for (j, (t, d)) in tau.iter_mut().zip(&baselines).enumerate() {
                    if let Some(v) = t {
                        if !v.is_finite() {
                            return Err(invalid(
                                format!("targets[{p}].tdoa[{j}]"),
                                "must be a finite number",
                            ));
                        }
                        *v = c * *v + d;
                    }
                }
                tau
            }
            (Some(_), Some(_)) => {
                return Err(invalid(
                    format!("targets[{p}]"),
                    "give bistatic_range or tdoa, not both",
                ));
            }
            (None, None) => {
                return Err(invalid(
                    format!("targets[{p}]"),
                    "bistatic_range or tdoa is required",
                ));
            }
        };
        let (own_std, unit, std_name) = match (t.bistatic_range_std, t.tdoa_std) {
            (Some(s), None) => (
                list_of(|| field("bistatic_range_std"), Some(s), m)?,
                1.0,
                "bistatic_range_std",
            ),
            (None, Some(s)) => (list_of(|| field("tdoa_std"), Some(s), m)?, c, "tdoa_std"),
            (None, None) => (None, 1.0, "bistatic_range_std"),
            (Some(_), Some(_)) => {
                return Err(invalid(
                    format!("targets[{p}]"),
                    "give bistatic_range_std or tdoa_std, not both",
                ));
            }
        };
        let mut bistatic_range = Vec::with_capacity(m);
        for (j, v) in values.into_iter().enumerate() {
            let own = own_std.as_ref().and_then(|s| s[j]);
            bistatic_range.push(match v {
                None => None,
                Some(v) => {
                    let std = match (own, range_std) {
                        (Some(s), _) => unit * positive(|| format!("targets[{p}].{std_name}[{j}]"), s)?,
                        (None, Some(g)) => g,
                        (None, None) => {
                            return Err(invalid(
                                "noise",
                                format!(
                                    "bistatic_range_std or tdoa_std is required: targets[{p}]'s range sum {j} \
                                     has no standard deviation of its own"
                                ),
                            ));
                        }
                    };
                    Some(Measured::new(v, std))
                }
            });
        }
        let reference = match (&t.known_position, t.known_position_std) {
            (None, None) => None,
            (None, Some(_)) => {
                return Err(invalid(
                    field("known_position_std"),
                    "given without a known_position",
                ));
            }
            (Some(v), std) => Some(Reference {
                position: point(|| field("known_position"), v, dim, like)?,
                std: std
                    .map(|s| positive(|| field("known_position_std"), s))
                    .transpose()?,
            }),
        };
        targets.push(TargetDetections {
            azimuth,
            elevation,
            altitude,
            bistatic_range,
            track: t.track,
            time: t.time,
            reference,
        });
        ids.push(t.id);
    }
    let mut case = Detections::new(dim, receiver, transmitters, targets, biases)?;
    if let Some(g) = presentation.geodetic {
        case = case.with_ellipsoid_heights(g.solve)?;
    }
    Ok((case, ids, presentation))
}

/// A fixed-size array written as a sequence, as JSON has it: serde
/// calls it a tuple, which a serialiser into another data model (Python's)
/// would keep.
fn as_list<S: serde::Serializer>(v: &[f64; 2], s: S) -> std::result::Result<S::Ok, S::Error> {
    s.collect_seq(v)
}

/// [`as_list`] for a 2×2 matrix.
fn as_lists<S: serde::Serializer>(v: &[[f64; 2]; 2], s: S) -> std::result::Result<S::Ok, S::Error> {
    s.collect_seq(v.iter().map(|row| row.as_slice()))
}

/// One result, as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResultJson {
    /// The targets, in input order.
    pub targets: Vec<TargetResultJson>,
    /// `M` range biases (m; zeros under `none`).
    pub range_bias: Vec<f64>,
    /// How the estimate was obtained.
    pub diagnostics: DiagnosticsJson,
}

/// One target's estimate, as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TargetResultJson {
    /// The input id, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub id: Option<String>,
    /// Position `[x, y]` (m), input frame.
    #[serde(serialize_with = "as_list")]
    pub position: [f64; 2],
    /// The azimuth bias that applies to this target (rad).
    pub azimuth_bias: f64,
    /// First-order 2×2 position covariance (m²); for an ambiguous target
    /// it includes the spread to the other image.
    #[serde(serialize_with = "as_lists")]
    pub covariance: [[f64; 2]; 2],
    /// `true` when the mirror image fits almost as well (only under
    /// `--allow-ambiguous`; absent otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ambiguous: Option<bool>,
    /// The other image, when `ambiguous`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alternative: Option<AlternativeJson>,
}

/// The other image of an ambiguous target, as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AlternativeJson {
    /// Its position `[x, y]` (m), input frame.
    #[serde(serialize_with = "as_list")]
    pub position: [f64; 2],
    /// Its cost less the estimate's (≥ 0).
    pub cost_increase: f64,
}

/// Diagnostics, as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticsJson {
    /// Whether every stage met its stopping rule.
    pub converged: bool,
    /// Total solver iterations.
    pub iterations: usize,
    /// Exact-model cost `Σ (z − h)²/σ²` at the estimate.
    pub cost: f64,
    /// Its χ² degrees of freedom, `P(M+1) − #unknowns` (additive field).
    pub degrees_of_freedom: usize,
    /// Posterior passes of the pipeline (additive field).
    pub passes: usize,
    /// Which estimator produced the result (additive field).
    pub estimator: String,
    /// Standard deviations of the range biases (m; additive field).
    pub range_bias_std: Vec<f64>,
    /// Standard deviations of the azimuth biases, per target (rad;
    /// additive field).
    pub azimuth_bias_std: Vec<f64>,
}

fn finite_or_zero(v: f64) -> f64 {
    if v.is_finite() { v } else { 0.0 }
}

/// The result document of an estimate.
///
/// Every number written is finite: a covariance entry that overflowed (the
/// dependent LS on an axis, eq. 22) is written as `1e300`.
pub fn result_json(
    obs: &Observations,
    ids: &[Option<String>],
    est: &Estimate,
    estimator: &str,
) -> ResultJson {
    let state: &RadarState = &est.state;
    let m = obs.transmitter_count();
    let clamp = |v: f64| {
        if v.is_finite() {
            v
        } else {
            1e300f64.copysign(if v.is_nan() { 1.0 } else { v })
        }
    };
    let targets = state
        .positions
        .iter()
        .enumerate()
        .map(|(p, r)| {
            let covariance = match &est.covariance {
                Ok(c) => {
                    let a = c.position(p);
                    [
                        [clamp(a[(0, 0)]), clamp(a[(0, 1)])],
                        [clamp(a[(1, 0)]), clamp(a[(1, 1)])],
                    ]
                }
                Err(_) => [[1e300, 0.0], [0.0, 1e300]],
            };
            let alternative = est
                .ambiguities
                .iter()
                .find(|a| a.target == p)
                .map(|a| AlternativeJson {
                    position: [a.position.x, a.position.y],
                    cost_increase: finite_or_zero(a.cost_increase),
                });
            TargetResultJson {
                id: ids.get(p).cloned().flatten(),
                position: [r.x, r.y],
                azimuth_bias: state.azimuth_bias_of(p),
                covariance,
                ambiguous: alternative.is_some().then_some(true),
                alternative,
            }
        })
        .collect();
    let (measurements, unknowns) = exact_model_counts(obs);
    let (range_bias_std, azimuth_bias_std) = match &est.covariance {
        Ok(c) => (
            (0..m).map(|j| clamp(c.range_bias_std(j))).collect(),
            (0..state.positions.len())
                .map(|p| clamp(c.azimuth_bias_std(p)))
                .collect(),
        ),
        Err(_) => (vec![0.0; m], vec![0.0; state.positions.len()]),
    };
    ResultJson {
        targets,
        range_bias: (0..m).map(|j| state.range_bias_of(j)).collect(),
        diagnostics: DiagnosticsJson {
            converged: est.report.converged,
            iterations: est.report.iterations,
            cost: finite_or_zero(est.report.cost),
            degrees_of_freedom: measurements.saturating_sub(unknowns),
            passes: est.report.passes,
            estimator: estimator.to_string(),
            range_bias_std,
            azimuth_bias_std,
        },
    }
}

/// How a written case gives its range measurements.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RangeForm {
    /// Bistatic range sums in metres (`bistatic_range`).
    RangeSums,
    /// Delays `(u − d)/c` in seconds (`tdoa`), at this speed of light.
    Delays {
        /// The speed of light, m/s.
        speed_of_light: f64,
    },
}

/// A `locate` input document for observations, with the ranges in `form`.
pub fn case_json(obs: &Observations, ids: &[Option<String>], form: RangeForm) -> CaseJson {
    let (as_tdoa, speed_of_light) = match form {
        RangeForm::RangeSums => (false, 1.0),
        RangeForm::Delays { speed_of_light } => (true, speed_of_light),
    };
    let g = obs.geometry();
    let baselines: Vec<f64> = (0..g.transmitter_count()).map(|m| g.baseline(m)).collect();
    let noise = obs.noise();
    CaseJson {
        receiver: Some(vec![g.receiver.x, g.receiver.y]),
        transmitters: g.transmitters.iter().map(|q| vec![q.x, q.y]).collect(),
        targets: obs
            .targets()
            .iter()
            .enumerate()
            .map(|(p, t)| TargetJson {
                id: ids.get(p).cloned().flatten(),
                azimuth: Some(t.azimuth),
                bistatic_range: (!as_tdoa).then(|| t.bistatic_range.iter().map(|&u| Some(u)).collect()),
                tdoa: as_tdoa.then(|| {
                    t.bistatic_range
                        .iter()
                        .zip(&baselines)
                        .map(|(u, d)| Some((u - d) / speed_of_light))
                        .collect()
                }),
                ..TargetJson::default()
            })
            .collect(),
        noise: NoiseJson {
            azimuth_std: Some(noise.azimuth_std),
            elevation_std: None,
            bistatic_range_std: (!as_tdoa).then_some(noise.bistatic_range_std),
            tdoa_std: as_tdoa.then_some(noise.bistatic_range_std / speed_of_light),
        },
        bias_model: obs.bias_model().into(),
        speed_of_light: as_tdoa.then_some(speed_of_light),
        frame: None,
        angles: None,
    }
}

/// The one value every entry shares, if they all do.
fn common_value(mut v: impl Iterator<Item = f64>) -> Option<f64> {
    let first = v.next()?;
    v.all(|x| x.to_bits() == first.to_bits()).then_some(first)
}

fn coordinates(r: &Point3, dim: Dimension) -> Vec<f64> {
    match dim {
        Dimension::Two => vec![r.x, r.y],
        Dimension::Three => vec![r.x, r.y, r.z],
    }
}

/// The same case document written in `presentation`'s angle unit and
/// zero and, under a geodetic frame, with every position as
/// `[lat, lon, h]` (the case's positions are taken as ENU at the
/// receiver's geodetic position). The inverse of what [`parse_presented`]
/// reads.
pub fn present_case(mut case: CaseJson, presentation: &Presentation) -> Result<CaseJson> {
    let a = presentation.angles;
    if a != AnglesJson::default() {
        case.angles = Some(a);
        let n = &mut case.noise;
        n.azimuth_std = n.azimuth_std.map(|v| a.magnitude_out(v));
        n.elevation_std = n.elevation_std.map(|v| a.magnitude_out(v));
        for t in &mut case.targets {
            t.azimuth = t.azimuth.map(|v| a.azimuth_out(v));
            t.azimuth_std = t.azimuth_std.map(|v| a.magnitude_out(v));
            t.elevation = t.elevation.map(|v| a.magnitude_out(v));
            t.elevation_std = t.elevation_std.map(|v| a.magnitude_out(v));
        }
    }
    if let Some(g) = presentation.geodetic {
        // The case's altitudes are z in its frame, not heights.
        if case.targets.iter().any(|t| t.altitude.is_some()) {
            return Err(invalid(
                "frame",
                "a case with altitudes cannot be written in a geodetic frame (its altitudes are z, not \
                 heights above the ellipsoid)",
            ));
        }
        let geo = |v: &mut Vec<f64>| {
            let r = Point3::new(v[0], v[1], v.get(2).copied().unwrap_or(0.0));
            let p = g.solve.to_geodetic(&r);
            *v = vec![p.latitude, p.longitude, p.height];
        };
        let rx = case.receiver.get_or_insert_with(|| vec![0.0, 0.0, 0.0]);
        geo(rx);
        for q in &mut case.transmitters {
            geo(q);
        }
        for t in &mut case.targets {
            if let Some(k) = &mut t.known_position {
                geo(k);
            }
        }
        let origin = g.output.to_geodetic(&Point3::zeros());
        case.frame = Some(FrameJson::Geodetic {
            origin: (g.output != g.solve).then(|| vec![origin.latitude, origin.longitude, origin.height]),
        });
    }
    Ok(case)
}

/// A `locate` input document for detections, with the ranges in `form`:
/// one noise level per kind in `noise` where every measurement shares it,
/// otherwise a standard deviation per measurement.
pub fn detections_case_json(case: &Detections, ids: &[Option<String>], form: RangeForm) -> CaseJson {
    let (as_tdoa, c) = match form {
        RangeForm::RangeSums => (false, 1.0),
        RangeForm::Delays { speed_of_light } => (true, speed_of_light),
    };
    let dim = case.dimension();
    let rx = *case.receiver();
    let baselines: Vec<f64> = case.transmitters().iter().map(|q| (q - rx).norm()).collect();
    let ts = case.targets();
    let az = common_value(ts.iter().filter_map(|t| t.azimuth.map(|a| a.std)));
    let el = common_value(ts.iter().filter_map(|t| t.elevation.map(|a| a.std)));
    let rg = common_value(
        ts.iter()
            .flat_map(|t| t.bistatic_range.iter().flatten().map(|u| u.std)),
    );
    let targets = ts
        .iter()
        .enumerate()
        .map(|(p, t)| {
            let ranges: Vec<Option<f64>> = t
                .bistatic_range
                .iter()
                .zip(&baselines)
                .map(|(u, d)| u.map(|u| if as_tdoa { (u.value - d) / c } else { u.value }))
                .collect();
            let stds: Vec<Option<f64>> = t
                .bistatic_range
                .iter()
                .map(|u| u.map(|u| if as_tdoa { u.std / c } else { u.std }))
                .collect();
            let (altitude, altitude_std) = match t.altitude {
                None => (None, None),
                Some(Altitude::Exact(z)) => (Some(z), None),
                Some(Altitude::Measured(a)) => (Some(a.value), Some(a.std)),
            };
            TargetJson {
                id: ids.get(p).cloned().flatten(),
                azimuth: t.azimuth.map(|a| a.value),
                azimuth_std: t.azimuth.map(|a| a.std).filter(|_| az.is_none()),
                elevation: t.elevation.map(|a| a.value),
                elevation_std: t.elevation.map(|a| a.std).filter(|_| el.is_none()),
                altitude,
                altitude_std,
                bistatic_range: (!as_tdoa).then(|| ranges.clone()),
                tdoa: as_tdoa.then_some(ranges),
                bistatic_range_std: (!as_tdoa && rg.is_none()).then(|| stds.clone()),
                tdoa_std: (as_tdoa && rg.is_none()).then_some(stds),
                track: t.track.clone(),
                time: t.time,
                known_position: t.reference.map(|r| coordinates(&r.position, dim)),
                known_position_std: t.reference.and_then(|r| r.std),
            }
        })
        .collect();
    CaseJson {
        receiver: Some(coordinates(&rx, dim)),
        transmitters: case.transmitters().iter().map(|q| coordinates(q, dim)).collect(),
        targets,
        noise: NoiseJson {
            azimuth_std: az,
            elevation_std: el,
            bistatic_range_std: rg.filter(|_| !as_tdoa),
            tdoa_std: rg.filter(|_| as_tdoa).map(|s| s / c),
        },
        bias_model: case.biases().into(),
        speed_of_light: as_tdoa.then_some(c),
        frame: None,
        angles: None,
    }
}

/// One result of a [`Detections`] case, as written (version 2 of the
/// contract): positions and covariances of the case's dimension.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetectionsResultJson {
    /// The targets, in input order.
    pub targets: Vec<DetectionTargetJson>,
    /// `M` range biases (m): 0 under `none`, `null` for a transmitter with
    /// no range sum in the case.
    pub range_bias: Vec<Option<f64>>,
    /// How the estimate was obtained.
    pub diagnostics: DetectionDiagnosticsJson,
}

/// One target's estimate, as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetectionTargetJson {
    /// The input id, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub id: Option<String>,
    /// Position `[x, y]` or `[x, y, z]` (m), input frame.
    pub position: Vec<f64>,
    /// The azimuth bias that applies to this target (rad).
    pub azimuth_bias: f64,
    /// The elevation bias that applies to it (rad; only when elevation
    /// biases are modelled).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub elevation_bias: Option<f64>,
    /// First-order d×d position covariance (m²); a known coordinate has
    /// zero variance; for an ambiguous 2D target it includes the spread to
    /// the other image.
    pub covariance: Vec<Vec<f64>>,
    /// `true` when the mirror image fits almost as well (only under
    /// `--allow-ambiguous`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ambiguous: Option<bool>,
    /// The other image, when `ambiguous`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alternative: Option<DetectionAlternativeJson>,
    /// `true` for a reference target (its position the posterior one, the
    /// given one when exact).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference: Option<bool>,
    /// The input track, echoed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub track: Option<String>,
    /// The input time (s), echoed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time: Option<f64>,
    /// Under a geodetic frame: the position in ENU metres at the frame's
    /// origin (the frame of `covariance`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position_enu: Option<Vec<f64>>,
    /// Whitened residuals (measured − modelled)/σ, under `--residuals`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub residuals: Option<ResidualsJson>,
}

/// One target's whitened residuals, as written; `null` where the
/// measurement is not present.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResidualsJson {
    /// The azimuth's.
    pub azimuth: Option<f64>,
    /// The elevation's (3D cases).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub elevation: Option<Option<f64>>,
    /// The `M` range sums'.
    pub bistatic_range: Vec<Option<f64>>,
    /// A measured altitude's (3D cases).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub altitude: Option<Option<f64>>,
}

/// The other image of an ambiguous target, as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetectionAlternativeJson {
    /// Its position (m), input frame.
    pub position: Vec<f64>,
    /// Its cost less the reported image's (≥ 0).
    pub cost_increase: f64,
}

/// Diagnostics of a [`Detections`] result, as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetectionDiagnosticsJson {
    /// Whether every solve met its stopping rule.
    pub converged: bool,
    /// Total solver iterations.
    pub iterations: usize,
    /// Exact-model cost `Σ (z − h)²/σ²` over the measurements present.
    pub cost: f64,
    /// Its χ² degrees of freedom: measurements present − unknowns.
    pub degrees_of_freedom: usize,
    /// Solves run (a re-solve after a mirror choice or a restart counts).
    pub passes: usize,
    /// Which estimator produced the result.
    pub estimator: String,
    /// Standard deviations of the range biases (m; `null` where there is
    /// no unknown, 0 under `none`).
    pub range_bias_std: Vec<Option<f64>>,
    /// Standard deviations of the azimuth biases, per target (rad).
    pub azimuth_bias_std: Vec<f64>,
    /// Standard deviations of the elevation biases, per target (rad; only
    /// when elevation biases are modelled).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub elevation_bias_std: Option<Vec<f64>>,
    /// What a user should know, one sentence each (empty when nothing).
    pub warnings: Vec<String>,
}

/// The result document of a [`Detections`] estimate. Every number written
/// is finite.
pub fn detections_result_json(
    case: &Detections,
    ids: &[Option<String>],
    est: &DetectionEstimate,
    estimator: &str,
) -> DetectionsResultJson {
    detections_result_json_in(case, ids, est, estimator, &Presentation::default(), false)
}

/// [`detections_result_json`] with the case's angle unit and zero and its
/// frame, and the whitened residuals if `residuals`.
pub fn detections_result_json_in(
    case: &Detections,
    ids: &[Option<String>],
    est: &DetectionEstimate,
    estimator: &str,
    presentation: &Presentation,
    residuals: bool,
) -> DetectionsResultJson {
    let angles = presentation.angles;
    let geo = presentation.geodetic;
    let write = |r: &Point3| match geo {
        Some(g) => {
            let p = g.solve.to_geodetic(r);
            vec![p.latitude, p.longitude, p.height]
        }
        None => coordinates(r, case.dimension()),
    };
    // Covariances from the receiver's ENU frame to the output's.
    let rotate = geo.map(|g| g.solve.rotation_to(&g.output));
    let whitened = residuals.then(|| crate::detections::detection_residuals(case, &est.state));
    let three = case.dimension() == Dimension::Three;
    let dim = case.dimension();
    let d = dim.count();
    let clamp = |v: f64| {
        if v.is_finite() {
            v
        } else {
            1e300f64.copysign(if v.is_nan() { 1.0 } else { v })
        }
    };
    let elevation_modelled = case.biases().elevation != AngleBias::None;
    let cov = est.covariance.as_ref().ok();
    let targets = est
        .state
        .positions
        .iter()
        .enumerate()
        .map(|(p, r)| {
            let covariance = match cov {
                Some(c) => {
                    let a = match rotate {
                        Some(rot) => rot * c.position(p) * rot.transpose(),
                        None => c.position(p),
                    };
                    (0..d)
                        .map(|i| (0..d).map(|j| clamp(a[(i, j)])).collect())
                        .collect()
                }
                None => (0..d)
                    .map(|i| (0..d).map(|j| if i == j { 1e300 } else { 0.0 }).collect())
                    .collect(),
            };
            let alternative =
                est.ambiguities
                    .iter()
                    .find(|a| a.target == p)
                    .map(|a| DetectionAlternativeJson {
                        position: write(&a.alternative),
                        cost_increase: finite_or_zero(a.cost_increase),
                    });
            let t = &case.targets()[p];
            DetectionTargetJson {
                id: ids.get(p).cloned().flatten(),
                position: write(r),
                azimuth_bias: angles.azimuth_bias_out(est.state.azimuth_bias[p]),
                elevation_bias: elevation_modelled.then(|| angles.magnitude_out(est.state.elevation_bias[p])),
                covariance,
                ambiguous: alternative.is_some().then_some(true),
                alternative,
                reference: t.reference.is_some().then_some(true),
                track: t.track.clone(),
                time: t.time,
                position_enu: geo.map(|g| {
                    let e = g.output.from_ecef(&g.solve.to_ecef(r));
                    vec![e.x, e.y, e.z]
                }),
                residuals: whitened.as_ref().map(|w| {
                    let w = &w[p];
                    let f = |v: Option<f64>| v.map(finite_or_zero);
                    ResidualsJson {
                        azimuth: f(w.azimuth),
                        elevation: three.then(|| f(w.elevation)),
                        bistatic_range: w.bistatic_range.iter().map(|v| f(*v)).collect(),
                        altitude: three.then(|| f(w.altitude)),
                    }
                }),
            }
        })
        .collect();
    let np = est.state.positions.len();
    let m = case.transmitter_count();
    let range_bias_std = (0..m)
        .map(|j| est.state.range_bias[j].map(|_| cov.and_then(|c| c.range_bias_std(j)).map_or(0.0, clamp)))
        .collect();
    DetectionsResultJson {
        targets,
        range_bias: est.state.range_bias.clone(),
        diagnostics: DetectionDiagnosticsJson {
            converged: est.report.converged,
            iterations: est.report.iterations,
            cost: finite_or_zero(est.report.cost),
            degrees_of_freedom: est.degrees_of_freedom,
            passes: est.report.stages.len(),
            estimator: estimator.to_string(),
            range_bias_std,
            azimuth_bias_std: (0..np)
                .map(|p| angles.magnitude_out(cov.map_or(0.0, |c| clamp(c.azimuth_bias_std(p)))))
                .collect(),
            elevation_bias_std: elevation_modelled.then(|| {
                (0..np)
                    .map(|p| angles.magnitude_out(cov.map_or(0.0, |c| clamp(c.elevation_bias_std(p)))))
                    .collect()
            }),
            warnings: est.warnings.clone(),
        },
    }
}
