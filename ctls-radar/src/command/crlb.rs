//! `ctls-radar crlb`: the Cramér–Rao bound of a case at its truth.

use serde::{Deserialize, Serialize};

use super::CommandError;
use crate::geodesy::Geodetic;
use crate::{AngleBias, Dimension, Point, State, cramer_rao_bound, io};

/// The bound of one case, in the case's frame and angle convention.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CrlbJson {
    /// The targets, in input order.
    pub targets: Vec<CrlbTargetJson>,
    /// Bound on each range bias's standard deviation (m; `null` where the
    /// case has no such unknown, 0 under `none`).
    pub range_bias_std: Vec<Option<f64>>,
    /// Bound on the standard deviation of the azimuth bias that applies
    /// to each target (the case's angle unit).
    pub azimuth_bias_std: Vec<f64>,
    /// The same for elevation biases, when they are modelled.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub elevation_bias_std: Option<Vec<f64>>,
}

/// One target's bound.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CrlbTargetJson {
    /// The input id, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub id: Option<String>,
    /// The d×d bound on the position covariance (m²; ENU at the frame's
    /// origin under a geodetic frame).
    pub covariance: Vec<Vec<f64>>,
    /// `√trace` of `covariance` (m).
    pub position_rms: f64,
}

/// The `truth` field `simulate --truth` writes.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TruthJson {
    positions: Vec<Vec<f64>>,
    #[serde(default)]
    azimuth_bias: Option<Vec<f64>>,
    #[serde(default)]
    elevation_bias: Option<Vec<f64>>,
    range_bias: Vec<Option<f64>>,
}

#[derive(Deserialize)]
struct WithTruth {
    truth: Option<TruthJson>,
}

/// The bound of a case whose text carries the `truth` field that
/// `simulate --truth` writes: positions in the case's frame (`[lat, lon,
/// h]` under a geodetic one), biases in its angle convention.
pub fn crlb(text: &str) -> Result<CrlbJson, CommandError> {
    let io::Parsed {
        case,
        ids,
        presentation,
        ..
    } = io::parse(text)?;
    let truth = serde_json::from_str::<WithTruth>(text)
        .map_err(|e| CommandError::invalid(format!("truth: {e}")))?
        .truth
        .ok_or_else(|| CommandError::invalid("truth: the bound needs the case's truth (simulate --truth)"))?;
    let (np, nm) = (case.target_count(), case.transmitter_count());
    let d = case.dimension().count();
    let angles = presentation.angles;
    let positions = truth
        .positions
        .iter()
        .enumerate()
        .map(|(p, r)| {
            if r.len() != d || !r.iter().all(|v| v.is_finite()) {
                return Err(CommandError::invalid(format!(
                    "truth.positions[{p}]: expected {d} finite coordinates"
                )));
            }
            Ok(match presentation.geodetic {
                Some(g) => g.solve.from_geodetic(&Geodetic::new(r[0], r[1], r[2])),
                None if d == 2 => Point::new(r[0], r[1], 0.0),
                None => Point::new(r[0], r[1], r[2]),
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let per_target = |field: &str, v: Option<Vec<f64>>, convert: &dyn Fn(f64) -> f64| match v {
        None => Ok(vec![0.0; np]),
        Some(v) if v.len() == np => Ok(v.into_iter().map(convert).collect()),
        Some(v) => Err(CommandError::invalid(format!(
            "truth.{field}: expected {np} values (one per target), got {}",
            v.len()
        ))),
    };
    let state = State {
        positions,
        azimuth_bias: per_target("azimuth_bias", truth.azimuth_bias, &|b| angles.azimuth_bias_in(b))?,
        elevation_bias: per_target("elevation_bias", truth.elevation_bias, &|b| {
            angles.magnitude_in(b)
        })?,
        range_bias: truth.range_bias,
    };
    if state.positions.len() != np || state.range_bias.len() != nm {
        return Err(CommandError::invalid(format!(
            "truth: expected {np} positions and {nm} range biases"
        )));
    }
    let bound = cramer_rao_bound(&case, &state)?;
    let rotate = presentation.geodetic.map(|g| g.solve.rotation_to(&g.output));
    let targets = (0..np)
        .map(|p| {
            let c = match rotate {
                Some(rot) => rot * bound.position(p) * rot.transpose(),
                None => bound.position(p),
            };
            CrlbTargetJson {
                id: ids.get(p).cloned().flatten(),
                covariance: (0..d).map(|i| (0..d).map(|j| c[(i, j)]).collect()).collect(),
                position_rms: bound.position_rms(p),
            }
        })
        .collect();
    let elevation_modelled =
        case.biases().elevation != AngleBias::None && case.dimension() == Dimension::Three;
    Ok(CrlbJson {
        targets,
        range_bias_std: (0..nm)
            .map(|m| state.range_bias[m].map(|_| bound.range_bias_std(m).unwrap_or(0.0)))
            .collect(),
        azimuth_bias_std: (0..np)
            .map(|p| angles.magnitude_out(bound.azimuth_bias_std(p)))
            .collect(),
        elevation_bias_std: elevation_modelled.then(|| {
            (0..np)
                .map(|p| angles.magnitude_out(bound.elevation_bias_std(p)))
                .collect()
        }),
    })
}
