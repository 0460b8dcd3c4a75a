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

use crate::error::{Result, invalid};
use crate::estimate::Estimate;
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
    /// Receiver position (m), default `[0, 0]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub receiver: Option<[f64; 2]>,
    /// Transmitter positions (m).
    pub transmitters: Vec<[f64; 2]>,
    /// The targets' measurements.
    pub targets: Vec<TargetJson>,
    /// Noise levels.
    pub noise: NoiseJson,
    /// Bias model, default `per_target` / `per_transmitter`.
    #[serde(default)]
    pub bias_model: BiasModelJson,
    /// Speed of light for `tdoa` (m/s), default 299 792 458.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_of_light: Option<f64>,
}

/// One target's measurements, as read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TargetJson {
    /// Echoed back.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub id: Option<String>,
    /// Azimuth (rad, any branch).
    pub azimuth: f64,
    /// `M` range sums (m) …
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "optional_values"
    )]
    pub bistatic_range: Option<Vec<f64>>,
    /// … or `M` delays after the direct signal (s).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "optional_values"
    )]
    pub tdoa: Option<Vec<f64>>,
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
) -> std::result::Result<Option<Vec<f64>>, D::Error> {
    Ok(Option::<Seq<f64, TYPICAL_TRANSMITTERS>>::deserialize(d)?.map(|s| s.0))
}

/// Noise levels, as read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NoiseJson {
    /// Azimuth noise (rad).
    pub azimuth_std: f64,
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
    /// `per_target`, `common` or `none`.
    #[serde(default)]
    pub azimuth: AzimuthWord,
    /// `per_transmitter` or `none`.
    #[serde(default)]
    pub range: RangeWord,
}

/// Azimuth bias words.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AzimuthWord {
    /// One per target.
    #[default]
    PerTarget,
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

impl From<BiasModelJson> for BiasModel {
    fn from(b: BiasModelJson) -> Self {
        Self {
            azimuth: match b.azimuth {
                AzimuthWord::PerTarget => AzimuthBias::PerTarget,
                AzimuthWord::Common => AzimuthBias::Common,
                AzimuthWord::None => AzimuthBias::None,
            },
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
            azimuth: match b.azimuth {
                AzimuthBias::PerTarget => AzimuthWord::PerTarget,
                AzimuthBias::Common => AzimuthWord::Common,
                AzimuthBias::None => AzimuthWord::None,
            },
            range: match b.range {
                RangeBias::PerTransmitter => RangeWord::PerTransmitter,
                RangeBias::None => RangeWord::None,
            },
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

/// Parses and validates one case; returns the observations and the
/// targets' ids. Errors name the field (`targets[1].azimuth: …`).
pub fn parse_case(text: &str) -> Result<(Observations, Vec<Option<String>>)> {
    // Valid input takes the plain parser; only a failure is parsed again
    // with path tracking, to name the field.
    let raw = match serde_json::from_str::<ObjectOnly<RawCase>>(text) {
        Ok(raw) => raw,
        Err(_) => parse_with_path(text)?,
    };
    finish_case(raw)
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

fn finish_case(raw: ObjectOnly<RawCase>) -> Result<(Observations, Vec<Option<String>>)> {
    let raw = raw.0;
    let case = CaseJson {
        receiver: raw
            .receiver
            .map(|r| pair(|| "receiver".into(), &r.0))
            .transpose()?,
        transmitters: raw
            .transmitters
            .0
            .iter()
            .enumerate()
            .map(|(m, q)| pair(|| format!("transmitters[{m}]"), &q.0))
            .collect::<Result<_>>()?,
        targets: raw.targets.0.into_iter().map(|t| t.0).collect(),
        noise: raw.noise.0,
        bias_model: raw.bias_model.map(|b| b.0).unwrap_or_default(),
        speed_of_light: raw.speed_of_light,
    };
    into_observations(case)
}

/// Validates a parsed case.
pub fn case_to_observations(case: &CaseJson) -> Result<(Observations, Vec<Option<String>>)> {
    into_observations(case.clone())
}

/// [`case_to_observations`], moving the measurements and ids.
fn into_observations(case: CaseJson) -> Result<(Observations, Vec<Option<String>>)> {
    let receiver = case.receiver.map_or(Point::zeros(), |r| Point::new(r[0], r[1]));
    let geometry = Geometry {
        receiver,
        transmitters: case.transmitters.iter().map(|q| Point::new(q[0], q[1])).collect(),
    };
    let c = case.speed_of_light.unwrap_or(SPEED_OF_LIGHT);
    if !(c.is_finite() && c > 0.0) {
        return Err(invalid(
            "speed_of_light",
            format!("must be a positive finite number, got {c}"),
        ));
    }
    let bistatic_range_std = match (case.noise.bistatic_range_std, case.noise.tdoa_std) {
        (Some(s), None) => s,
        (None, Some(t)) if !(t.is_finite() && t > 0.0) => {
            return Err(invalid(
                "noise.tdoa_std",
                format!("must be a positive finite number, got {t}"),
            ));
        }
        (None, Some(t)) => c * t,
        (Some(_), Some(_)) => {
            return Err(invalid("noise", "give bistatic_range_std or tdoa_std, not both"));
        }
        (None, None) => return Err(invalid("noise", "bistatic_range_std or tdoa_std is required")),
    };
    let noise = NoiseLevels {
        azimuth_std: case.noise.azimuth_std,
        bistatic_range_std,
    };
    let m = geometry.transmitters.len();
    let baselines: Vec<f64> = (0..m).map(|j| geometry.baseline(j)).collect();
    let mut targets = Vec::with_capacity(case.targets.len());
    let mut ids = Vec::with_capacity(case.targets.len());
    for (p, t) in case.targets.into_iter().enumerate() {
        let bistatic_range = match (t.bistatic_range, t.tdoa) {
            (Some(u), None) => u,
            (None, Some(mut tau)) => {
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
            azimuth: t.azimuth,
            bistatic_range,
        });
        ids.push(t.id);
    }
    let obs = Observations::new(geometry, targets, noise, case.bias_model.into())?;
    Ok((obs, ids))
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
    pub position: [f64; 2],
    /// The azimuth bias that applies to this target (rad).
    pub azimuth_bias: f64,
    /// First-order 2×2 position covariance (m²); for an ambiguous target
    /// it includes the spread to the other image.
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
        receiver: Some([g.receiver.x, g.receiver.y]),
        transmitters: g.transmitters.iter().map(|q| [q.x, q.y]).collect(),
        targets: obs
            .targets()
            .iter()
            .enumerate()
            .map(|(p, t)| TargetJson {
                id: ids.get(p).cloned().flatten(),
                azimuth: t.azimuth,
                bistatic_range: (!as_tdoa).then(|| t.bistatic_range.clone()),
                tdoa: as_tdoa.then(|| {
                    t.bistatic_range
                        .iter()
                        .zip(&baselines)
                        .map(|(u, d)| (u - d) / speed_of_light)
                        .collect()
                }),
            })
            .collect(),
        noise: NoiseJson {
            azimuth_std: noise.azimuth_std,
            bistatic_range_std: (!as_tdoa).then_some(noise.bistatic_range_std),
            tdoa_std: as_tdoa.then_some(noise.bistatic_range_std / speed_of_light),
        },
        bias_model: obs.bias_model().into(),
        speed_of_light: as_tdoa.then_some(speed_of_light),
    }
}
