//! Validating a case document: each field's rule on its own, and
//! [`into_case`] applying them in the order the contract reads a case
//! (frame, angle convention, sensors, noise, bias model, then each
//! target). Every error names its field as the input spells it.

use super::schema::{AnglesJson, CaseJson, FrameJson, NoiseJson, SPEED_OF_LIGHT, TargetJson};
use crate::case::{
    Altitude, AngleBias, BiasModel, Case, Dimension, Measured, Point, Reference, Sighting, Target,
};
use crate::error::{Result, invalid};
use crate::geodesy::{Enu, Geodetic};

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

/// A validated case: the case, its ids and how its result is written.
type Validated = (Case, Vec<Option<String>>, Presentation);

/// The case-wide noise levels, each checked (rad, rad, m).
struct Levels {
    azimuth: Option<f64>,
    elevation: Option<f64>,
    range: Option<f64>,
}

/// What every target's rules read: the case's sensors and noise.
struct Context<'a> {
    dim: Dimension,
    /// Which position the others' dimension follows, for messages.
    like: &'a str,
    c: f64,
    levels: Levels,
    /// `‖q_m − receiver‖`, which turns a delay into a range sum.
    baselines: Vec<f64>,
}

/// Rule of `frame`: under `geodetic`, every position to ENU metres at the
/// receiver (where the angles are measured), and the frames of the
/// result.
fn frame_rule(case: &mut CaseJson, presentation: &mut Presentation) -> Result<()> {
    let Some(FrameJson::Geodetic { origin }) = &case.frame else {
        return Ok(());
    };
    let Some(rx) = &case.receiver else {
        return Err(invalid("receiver", "is required under a geodetic frame"));
    };
    let solve = Enu::at(&geodetic_point(|| "receiver".into(), rx)?);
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
    Ok(())
}

/// Rule of `angles`: every angle and angle σ to rad counter-clockwise
/// from +x.
fn angles_rule(case: &mut CaseJson, angles: AnglesJson) {
    if angles == AnglesJson::default() {
        return;
    }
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

/// Rule of `receiver` and `transmitters`: the case's dimension (the
/// receiver's, else the first transmitter's) and every sensor in it.
fn sensors_rule(case: &CaseJson) -> Result<(Dimension, &'static str, Point, Vec<Point>)> {
    let (dim, like) = match (&case.receiver, case.transmitters.first()) {
        (Some(r), _) => (dimension_of("receiver", r)?, "the receiver"),
        (None, Some(q)) => (dimension_of("transmitters[0]", q)?, "transmitters[0]"),
        (None, None) => return Err(invalid("transmitters", "at least one transmitter is required")),
    };
    let receiver = match &case.receiver {
        Some(r) => point(|| "receiver".into(), r, dim, like)?,
        None => Point::zeros(),
    };
    let transmitters = case
        .transmitters
        .iter()
        .enumerate()
        .map(|(m, q)| point(|| format!("transmitters[{m}]"), q, dim, like))
        .collect::<Result<Vec<_>>>()?;
    if transmitters.is_empty() {
        return Err(invalid("transmitters", "at least one transmitter is required"));
    }
    Ok((dim, like, receiver, transmitters))
}

/// Rule of `noise`: each level positive where given.
fn noise_rule(noise: &NoiseJson, c: f64) -> Result<Levels> {
    let checked = |v: Option<f64>, name: &str| v.map(|s| positive(|| format!("noise.{name}"), s)).transpose();
    Ok(Levels {
        azimuth: checked(noise.azimuth_std, "azimuth_std")?,
        elevation: checked(noise.elevation_std, "elevation_std")?,
        range: checked(global_range_std(noise, c)?, "bistatic_range_std")?,
    })
}

/// Rule of `bias_model`: an elevation bias only where there are
/// elevations.
fn bias_model_rule(case: &CaseJson, dim: Dimension) -> Result<BiasModel> {
    let biases: BiasModel = case.bias_model.into();
    if dim == Dimension::Two && biases.elevation != AngleBias::None {
        return Err(invalid(
            "bias_model.elevation",
            "a 2D case has no elevations (give [x, y, z] positions)",
        ));
    }
    Ok(biases)
}

/// Rule of an angle and its σ (`azimuth`, `elevation`): a σ of its own or
/// the case's, and no σ without the angle.
fn angle_rule(
    p: usize,
    (name, std_name): (&str, &str),
    value: Option<f64>,
    own: Option<f64>,
    global: Option<f64>,
) -> Result<Option<Measured>> {
    match (value, own) {
        (None, Some(_)) => Err(invalid(
            format!("targets[{p}].{std_name}"),
            format!("given without an {name}"),
        )),
        (None, None) => Ok(None),
        (Some(v), own) => {
            let std = match (own, global) {
                (Some(s), _) => positive(|| format!("targets[{p}].{std_name}"), s)?,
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
}

/// Rule of `altitude` and `altitude_std`: exact without a σ.
fn altitude_rule(p: usize, t: &TargetJson) -> Result<Option<Altitude>> {
    Ok(match (t.altitude, t.altitude_std) {
        (None, None) => None,
        (None, Some(_)) => {
            return Err(invalid(
                format!("targets[{p}].altitude_std"),
                "given without an altitude",
            ));
        }
        (Some(a), None) => Some(Altitude::Exact(a)),
        (Some(a), Some(s)) => Some(Altitude::Measured(Measured::new(
            a,
            positive(|| format!("targets[{p}].altitude_std"), s)?,
        ))),
    })
}

/// Rule of `bistatic_range` or `tdoa` and their σ: one of the two, `M`
/// values each, delays to range sums, and a σ for every value present.
fn range_rule(p: usize, t: &mut TargetJson, cx: &Context<'_>) -> Result<Vec<Option<Measured>>> {
    let m = cx.baselines.len();
    let field = |name: &str| format!("targets[{p}].{name}");
    let values = match (t.bistatic_range.take(), t.tdoa.take()) {
        (Some(u), None) => list_of(|| field("bistatic_range"), Some(u), m)?.unwrap_or_default(),
        (None, Some(tau)) => {
            let mut tau = list_of(|| field("tdoa"), Some(tau), m)?.unwrap_or_default();
            for (j, (t, d)) in tau.iter_mut().zip(&cx.baselines).enumerate() {
                if let Some(v) = t {
                    if !v.is_finite() {
                        return Err(invalid(
                            format!("targets[{p}].tdoa[{j}]"),
                            "must be a finite number",
                        ));
                    }
                    *v = cx.c * *v + d;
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
    let (own_std, unit, std_name) = match (t.bistatic_range_std.take(), t.tdoa_std.take()) {
        (Some(s), None) => (
            list_of(|| field("bistatic_range_std"), Some(s), m)?,
            1.0,
            "bistatic_range_std",
        ),
        (None, Some(s)) => (list_of(|| field("tdoa_std"), Some(s), m)?, cx.c, "tdoa_std"),
        (None, None) => (None, 1.0, "bistatic_range_std"),
        (Some(_), Some(_)) => {
            return Err(invalid(
                format!("targets[{p}]"),
                "give bistatic_range_std or tdoa_std, not both",
            ));
        }
    };
    let mut out = Vec::with_capacity(m);
    for (j, v) in values.into_iter().enumerate() {
        let own = own_std.as_ref().and_then(|s| s[j]);
        out.push(match v {
            None => None,
            Some(v) => {
                let std = match (own, cx.levels.range) {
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
    Ok(out)
}

/// Rule of `known_position` and `known_position_std`: exact without a σ.
fn reference_rule(p: usize, t: &TargetJson, cx: &Context<'_>) -> Result<Option<Reference>> {
    let field = |name: &str| format!("targets[{p}].{name}");
    match (&t.known_position, t.known_position_std) {
        (None, None) => Ok(None),
        (None, Some(_)) => Err(invalid(
            field("known_position_std"),
            "given without a known_position",
        )),
        (Some(v), std) => Ok(Some(Reference {
            position: point(|| field("known_position"), v, cx.dim, cx.like)?,
            std: std
                .map(|s| positive(|| field("known_position_std"), s))
                .transpose()?,
        })),
    }
}

/// The rules of one target.
fn target_rule(p: usize, mut t: TargetJson, cx: &Context<'_>) -> Result<(Target, Option<String>)> {
    let azimuth = angle_rule(
        p,
        ("azimuth", "azimuth_std"),
        t.azimuth,
        t.azimuth_std,
        cx.levels.azimuth,
    )?;
    let elevation = angle_rule(
        p,
        ("elevation", "elevation_std"),
        t.elevation,
        t.elevation_std,
        cx.levels.elevation,
    )?;
    let altitude = altitude_rule(p, &t)?;
    let bistatic_range = range_rule(p, &mut t, cx)?;
    let reference = reference_rule(p, &t, cx)?;
    let target = Target {
        sightings: vec![Sighting {
            azimuth,
            elevation,
            bistatic_range,
        }],
        altitude,
        track: t.track,
        time: t.time,
        reference,
    };
    Ok((target, t.id))
}

/// Validates a case document, moving its measurements and ids.
pub(super) fn into_case(mut case: CaseJson) -> Result<Validated> {
    let angles = case.angles.unwrap_or_default();
    let mut presentation = Presentation {
        angles,
        geodetic: None,
    };
    frame_rule(&mut case, &mut presentation)?;
    angles_rule(&mut case, angles);
    let (dim, like, receiver, transmitters) = sensors_rule(&case)?;
    let c = speed_of_light(&case)?;
    let levels = noise_rule(&case.noise, c)?;
    let biases = bias_model_rule(&case, dim)?;
    let cx = Context {
        dim,
        like,
        c,
        levels,
        baselines: transmitters.iter().map(|q| (q - receiver).norm()).collect(),
    };
    let mut targets = Vec::with_capacity(case.targets.len());
    let mut ids = Vec::with_capacity(case.targets.len());
    for (p, t) in case.targets.into_iter().enumerate() {
        let (target, id) = target_rule(p, t, &cx)?;
        targets.push(target);
        ids.push(id);
    }
    let mut case = Case::new(dim, vec![receiver], transmitters, targets, biases)?;
    if let Some(g) = presentation.geodetic {
        case = case.with_ellipsoid_heights(g.solve)?;
    }
    Ok((case, ids, presentation))
}
