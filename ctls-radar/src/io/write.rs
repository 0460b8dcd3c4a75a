//! Writing: a result document of an estimate, and a case document (what
//! `simulate` writes and `locate` reads).

use serde::{Deserialize, Serialize};

use super::schema::{AnglesJson, CaseJson, FrameJson, NoiseJson, TargetJson};
use super::validate::Presentation;
use crate::case::{Altitude, AngleBias, Case, Dimension, Point};
use crate::error::{Result, invalid};
use crate::estimate::Estimate;

fn finite_or_zero(v: f64) -> f64 {
    if v.is_finite() { v } else { 0.0 }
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

/// The one value every entry shares, if they all do.
fn common_value(mut v: impl Iterator<Item = f64>) -> Option<f64> {
    let first = v.next()?;
    v.all(|x| x.to_bits() == first.to_bits()).then_some(first)
}

fn coordinates(r: &Point, dim: Dimension) -> Vec<f64> {
    match dim {
        Dimension::Two => vec![r.x, r.y],
        Dimension::Three => vec![r.x, r.y, r.z],
    }
}

/// The same case document written in `presentation`'s angle unit and
/// zero and, under a geodetic frame, with every position as
/// `[lat, lon, h]` (the case's positions are taken as ENU at the
/// receiver's geodetic position). The inverse of what [`parse`](super::parse)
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
            let r = Point::new(v[0], v[1], v.get(2).copied().unwrap_or(0.0));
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
        let origin = g.output.to_geodetic(&Point::zeros());
        case.frame = Some(FrameJson::Geodetic {
            origin: (g.output != g.solve).then(|| vec![origin.latitude, origin.longitude, origin.height]),
        });
    }
    Ok(case)
}

/// A `locate` input document for a case, with the ranges in `form`:
/// one noise level per kind in `noise` where every measurement shares it,
/// otherwise a standard deviation per measurement.
pub fn case_json(case: &Case, ids: &[Option<String>], form: RangeForm) -> CaseJson {
    let (as_tdoa, c) = match form {
        RangeForm::RangeSums => (false, 1.0),
        RangeForm::Delays { speed_of_light } => (true, speed_of_light),
    };
    let dim = case.dimension();
    let rx = *case.receiver();
    let baselines: Vec<f64> = case.transmitters().iter().map(|q| (q - rx).norm()).collect();
    let ts = case.targets();
    let az = common_value(ts.iter().filter_map(|t| t.sighting().azimuth.map(|a| a.std)));
    let el = common_value(ts.iter().filter_map(|t| t.sighting().elevation.map(|a| a.std)));
    let rg = common_value(
        ts.iter()
            .flat_map(|t| t.sighting().bistatic_range.iter().flatten().map(|u| u.std)),
    );
    let targets = ts
        .iter()
        .enumerate()
        .map(|(p, t)| {
            let s = t.sighting();
            let ranges: Vec<Option<f64>> = s
                .bistatic_range
                .iter()
                .zip(&baselines)
                .map(|(u, d)| u.map(|u| if as_tdoa { (u.value - d) / c } else { u.value }))
                .collect();
            let stds: Vec<Option<f64>> = s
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
                azimuth: s.azimuth.map(|a| a.value),
                azimuth_std: s.azimuth.map(|a| a.std).filter(|_| az.is_none()),
                elevation: s.elevation.map(|a| a.value),
                elevation_std: s.elevation.map(|a| a.std).filter(|_| el.is_none()),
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

/// One result, as written: positions and covariances of the case's
/// dimension.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResultJson {
    /// The targets, in input order.
    pub targets: Vec<TargetResultJson>,
    /// `M` range biases (m): 0 under `none`, `null` for a transmitter with
    /// no range sum in the case.
    pub range_bias: Vec<Option<f64>>,
    /// How the estimate was obtained.
    pub diagnostics: DiagnosticsJson,
}

/// One target's estimate, as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TargetResultJson {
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
    pub alternative: Option<AlternativeJson>,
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
pub struct AlternativeJson {
    /// Its position (m), input frame.
    pub position: Vec<f64>,
    /// Its cost less the reported image's (≥ 0).
    pub cost_increase: f64,
}

/// Diagnostics of a result, as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticsJson {
    /// Whether every solve met its stopping rule.
    pub converged: bool,
    /// Total solver iterations.
    pub iterations: usize,
    /// Exact-model cost `Σ (z − h)²/σ²` over the measurements present.
    pub cost: f64,
    /// Its χ² degrees of freedom: measurements present − unknowns.
    pub degrees_of_freedom: usize,
    /// Posterior passes of the paper's pipeline (1 without it).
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

/// The result document of an estimate, in the case's angle unit and zero
/// and its frame, with the whitened residuals if `residuals`. Every
/// number written is finite: a covariance entry that overflowed (the
/// dependent LS on an axis, eq. 22) is written as `1e300`.
pub fn result_json(
    case: &Case,
    ids: &[Option<String>],
    est: &Estimate,
    presentation: &Presentation,
    residuals: bool,
) -> ResultJson {
    let angles = presentation.angles;
    let geo = presentation.geodetic;
    let write = |r: &Point| match geo {
        Some(g) => {
            let p = g.solve.to_geodetic(r);
            vec![p.latitude, p.longitude, p.height]
        }
        None => coordinates(r, case.dimension()),
    };
    // Covariances from the receiver's ENU frame to the output's.
    let rotate = geo.map(|g| g.solve.rotation_to(&g.output));
    let whitened = residuals.then(|| crate::robust::residuals(case, &est.state));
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
            let alternative = est
                .ambiguities
                .iter()
                .find(|a| a.target == p)
                .map(|a| AlternativeJson {
                    position: write(&a.alternative),
                    cost_increase: finite_or_zero(a.cost_increase),
                });
            let t = &case.targets()[p];
            TargetResultJson {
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
    ResultJson {
        targets,
        range_bias: est.state.range_bias.clone(),
        diagnostics: DiagnosticsJson {
            converged: est.report.converged,
            iterations: est.report.iterations,
            cost: finite_or_zero(est.report.cost),
            degrees_of_freedom: est.degrees_of_freedom,
            passes: est.report.passes,
            estimator: est.report.estimator.to_string(),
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
