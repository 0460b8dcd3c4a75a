//! The JSON documents of the command-line contract (`docs/cli.md`) as
//! serde types: a case as read and written, and its parts.

use serde::{Deserialize, Serialize};

use crate::case::{AngleBias, BiasModel, RangeBias};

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
#[serde(deny_unknown_fields)]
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
#[serde(deny_unknown_fields)]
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
#[serde(deny_unknown_fields)]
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

impl From<BiasModelJson> for BiasModel {
    fn from(b: BiasModelJson) -> Self {
        Self {
            azimuth: b.azimuth.into(),
            elevation: b.elevation.unwrap_or(AzimuthWord::None).into(),
            range: range_bias(b.range),
        }
    }
}

impl From<BiasModel> for BiasModelJson {
    fn from(b: BiasModel) -> Self {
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

/// A value that must be written as a JSON object: serde's derived structs
/// also accept arrays (`"noise": [0.02]`), which only confuses.
pub(crate) struct ObjectOnly<T>(pub T);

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
/// Unknown keys fail it, and the slow path names them (`known.rs`).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawCase {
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
    /// `simulate --truth`'s, for `crlb`.
    #[serde(default)]
    #[allow(dead_code)]
    truth: Option<serde::de::IgnoredAny>,
}

impl RawCase {
    /// The document read.
    pub(crate) fn into_case_json(self) -> CaseJson {
        let raw = self;
        CaseJson {
            receiver: raw.receiver.map(|r| r.0),
            transmitters: raw.transmitters.0.into_iter().map(|q| q.0).collect(),
            targets: raw.targets.0.into_iter().map(|t| t.0).collect(),
            noise: raw.noise.0,
            bias_model: raw.bias_model.map(|b| b.0).unwrap_or_default(),
            speed_of_light: raw.speed_of_light,
            frame: raw.frame,
            angles: raw.angles.map(|a| a.0),
        }
    }
}
