//! Reading a case: the JSON text into a validated [`Case`], with the
//! presentation (angle unit and zero, geodetic frame) its result is
//! written in.

use super::known::check_keys;
use super::schema::{AnglesJson, CaseJson, FrameJson, NoiseJson, ObjectOnly, RawCase, SPEED_OF_LIGHT};
use crate::case::{
    Altitude, AngleBias, BiasModel, Case, Dimension, Measured, Point, Reference, Sighting, Target,
};
use crate::error::{Result, invalid};
use crate::geodesy::{Enu, Geodetic};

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

/// A case as read: the case, its targets' ids, how it writes its angles
/// and positions (for writing its result the same way), and what the
/// reader has to say about it (a field it does not know).
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct Parsed {
    /// The validated case.
    pub case: Case,
    /// Each target's `id`, if any.
    pub ids: Vec<Option<String>>,
    /// Its angle unit and zero, and its frame.
    pub presentation: Presentation,
    /// Warnings about the text (an unknown field and the closest known
    /// one), one sentence each.
    pub warnings: Vec<String>,
}

/// Parses and validates one case; errors name the field
/// (`targets[1].azimuth: …`).
///
/// # Errors
/// Malformed JSON, a missing or invalid field.
pub fn parse(text: &str) -> Result<Parsed> {
    // Valid input with known keys only takes the fast parser; anything
    // else is parsed again by serde_json, its unknown keys named and
    // dropped, and the rest read with path tracking to name a bad field.
    // Both parsers round every number correctly: they read the same case.
    let (raw, warnings) = match sonic_rs::from_str::<ObjectOnly<RawCase>>(text) {
        Ok(raw) => (raw, Vec::new()),
        Err(_) => parse_slowly(text)?,
    };
    let (case, ids, presentation) = into_case(raw.0.into_case_json())?;
    Ok(Parsed {
        case,
        ids,
        presentation,
        warnings,
    })
}

fn parse_slowly(text: &str) -> Result<(ObjectOnly<RawCase>, Vec<String>)> {
    let Ok(mut value) = serde_json::from_str::<serde_json::Value>(text) else {
        // Malformed JSON: the path-tracking parse says where.
        return parse_with_path(text).map(|raw| (raw, Vec::new()));
    };
    let warnings = check_keys(&mut value)?;
    let raw = serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        let field = if path == "." || path.is_empty() {
            "input".to_string()
        } else {
            path
        };
        invalid(field, e.into_inner().to_string())
    })?;
    Ok((raw, warnings))
}

/// Validates a case document.
///
/// # Errors
/// A missing or invalid field.
pub fn case_from_json(case: &CaseJson) -> Result<(Case, Vec<Option<String>>)> {
    into_case(case.clone()).map(|(c, ids, _)| (c, ids))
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

/// A position of the case's dimension (`z = 0` in 2D).
fn point(field: impl FnOnce() -> String, v: &[f64], dim: Dimension, like: &str) -> Result<Point> {
    match (dim, v) {
        (Dimension::Two, [x, y]) => Ok(Point::new(*x, *y, 0.0)),
        (Dimension::Three, [x, y, z]) => Ok(Point::new(*x, *y, *z)),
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

/// [`case_from_json`], moving the measurements and ids.
fn into_case(mut case: CaseJson) -> Result<(Case, Vec<Option<String>>, Presentation)> {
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
        None => Point::zeros(),
    };
    let transmitters: Vec<Point> = case
        .transmitters
        .iter()
        .enumerate()
        .map(|(m, q)| point(|| format!("transmitters[{m}]"), q, dim, like))
        .collect::<Result<_>>()?;
    if transmitters.is_empty() {
        return Err(invalid("transmitters", "at least one transmitter is required"));
    }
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
    let biases: BiasModel = case.bias_model.into();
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
        targets.push(Target {
            sightings: vec![Sighting {
                azimuth,
                elevation,
                bistatic_range,
            }],
            altitude,
            track: t.track,
            time: t.time,
            reference,
        });
        ids.push(t.id);
    }
    let mut case = Case::new(dim, vec![receiver], transmitters, targets, biases)?;
    if let Some(g) = presentation.geodetic {
        case = case.with_ellipsoid_heights(g.solve)?;
    }
    Ok((case, ids, presentation))
}
