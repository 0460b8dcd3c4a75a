//! What the measurements can determine, checked before solving: enough
//! measurements for every target's position and in all, and no exact
//! mirror symmetry in the plane.

use crate::case::{AngleBias, Case, Dimension};
use crate::error::{RadarError, Result};
use crate::model::exact::Exact;
use crate::model::unknowns::Kind;

/// The measurements of a case and its unknowns (every angle and every
/// angle bias counted, also those spent on each other).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Counts {
    /// Scalar measurements present (a reference's prior counts one per
    /// coordinate).
    pub measurements: usize,
    /// Positions and biases to estimate.
    pub unknowns: usize,
}

impl Counts {
    /// `measurements − unknowns`: the χ² degrees of freedom of the cost
    /// (0 when there are too few measurements).
    pub fn degrees_of_freedom(&self) -> usize {
        self.measurements.saturating_sub(self.unknowns)
    }
}

/// The number of measurements present and of unknowns of a case.
pub fn measurement_counts(case: &Case) -> Counts {
    let model = Exact::with_spent_rows(case);
    Counts {
        measurements: ctls_core::SeparableProblem::equations(&model),
        unknowns: model.unknowns.len(),
    }
}

/// Rejects a case the measurements cannot determine whatever the noise:
/// in 2D, every transmitter on one line through the receiver while no
/// azimuth can tell a target from its mirror image across that line (each
/// azimuth spent on a bias of its own, or a single one under a common
/// bias, or none): each target's image fits every measurement equally.
///
/// Counts are checked on the exact model ([`check_model`]); local rank
/// deficiencies that only show at the estimate are reported by the
/// estimators (a singular information matrix).
pub fn check(case: &Case) -> Result<()> {
    if case.dimension() != Dimension::Two || !transmitters_collinear_with_receiver(case) {
        return Ok(());
    }
    let with_azimuth = case
        .targets()
        .iter()
        .filter(|t| t.sighting().azimuth.is_some())
        .count();
    let blind = match case.biases().azimuth {
        AngleBias::PerTarget => true,
        AngleBias::PerTrack => {
            // Blind when no track has two azimuths.
            let mut tracks: Vec<&str> = case
                .targets()
                .iter()
                .filter(|t| t.sighting().azimuth.is_some())
                .filter_map(|t| t.track.as_deref())
                .collect();
            tracks.sort_unstable();
            tracks.windows(2).all(|w| w[0] != w[1])
        }
        AngleBias::Common => with_azimuth <= 1,
        AngleBias::None => with_azimuth == 0,
    };
    if blind {
        return Err(RadarError::DegenerateGeometry {
            reason: "every transmitter lies on one line through the receiver, and with free azimuth \
                     biases each target's mirror image across that line fits all measurements equally well"
                .into(),
        });
    }
    Ok(())
}

/// Checks, target by target, that the measurements present can fix the
/// position, then the totals. The error names the target and what it
/// lacks.
pub(crate) fn check_model(model: &Exact<'_>) -> Result<()> {
    let case = model.case();
    let u = &model.unknowns;
    for (p, t) in case.targets().iter().enumerate() {
        let rows = model.target_rows(p);
        let bearing = rows.iter().filter(|s| !u.own_angle_bias(p, s.kind)).count();
        let need = u.position_count(p);
        if bearing < need {
            let s = t.sighting();
            let present = s.bistatic_range.iter().filter(|v| v.is_some()).count();
            let angle = |name: &str, have: bool, own: bool| match (have, own) {
                (false, _) => format!("no {name}"),
                (true, true) => format!("an {name} spent on its own bias"),
                (true, false) => format!("an {name}"),
            };
            let mut what = vec![
                format!("{present} of {} range sums", case.transmitter_count()),
                angle("azimuth", s.azimuth.is_some(), u.spent(p, Kind::Azimuth)),
            ];
            if case.dimension() == Dimension::Three {
                what.push(angle(
                    "elevation",
                    s.elevation.is_some(),
                    u.spent(p, Kind::Elevation),
                ));
                what.push(
                    match t.altitude {
                        None => "no altitude",
                        Some(crate::case::Altitude::Exact(_)) => "an exact altitude",
                        Some(crate::case::Altitude::Measured(_)) => "a measured altitude",
                    }
                    .to_string(),
                );
            }
            return Err(RadarError::DegenerateGeometry {
                reason: format!(
                    "targets[{p}]: {bearing} measurement(s) bear on its {need} position unknowns ({}); \
                     it needs at least {need}",
                    what.join(", ")
                ),
            });
        }
    }
    let (n, l) = (ctls_core::SeparableProblem::equations(model), u.len());
    if n < l {
        let counts = measurement_counts(case);
        return Err(RadarError::TooFewMeasurements {
            measurements: counts.measurements,
            unknowns: counts.unknowns,
            model: "exact measurement model",
        });
    }
    Ok(())
}

/// Whether all transmitters lie on one line through the receiver (to a
/// relative tolerance of 1e-9 of the largest baseline), in the plane.
pub fn transmitters_collinear_with_receiver(case: &Case) -> bool {
    let rx = case.receiver();
    let rel: Vec<_> = case.transmitters().iter().map(|q| q - rx).collect();
    let Some(far) = rel.iter().copied().max_by(|a, b| a.norm().total_cmp(&b.norm())) else {
        return true;
    };
    let scale = far.norm();
    if scale == 0.0 {
        return true;
    }
    let dir = far / scale;
    rel.iter()
        .all(|q| (q.x * dir.y - q.y * dir.x).abs() <= 1e-9 * scale)
}
