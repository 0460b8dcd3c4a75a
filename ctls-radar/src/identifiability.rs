//! What the measurements can determine, checked before solving.

use crate::error::{RadarError, Result};
use crate::geometry::{AzimuthBias, Observations};

/// Counts for the exact measurement model: `P(M + 1)` measurements for
/// `2P + (#azimuth biases) + (#range biases)` unknowns.
pub fn exact_model_counts(obs: &Observations) -> (usize, usize) {
    let (p, m) = (obs.target_count(), obs.transmitter_count());
    let model = obs.bias_model();
    (
        p * (m + 1),
        2 * p + model.azimuth_bias_count(p) + model.range_bias_count(m),
    )
}

/// Counts for the pseudo-linear system of the CTLS step: `P(M + 1)`
/// equations for `3P + (#azimuth biases) + (#range biases)` unknowns (the
/// auxiliary range adds one per target). Under the paper's bias model this
/// is its condition `(M + 1)P ≥ 4P + M`.
pub fn pseudo_linear_counts(obs: &Observations) -> (usize, usize) {
    let (p, m) = (obs.target_count(), obs.transmitter_count());
    let model = obs.bias_model();
    (
        p * (m + 1),
        3 * p + model.azimuth_bias_count(p) + model.range_bias_count(m),
    )
}

/// Whether the pseudo-linear CTLS step can run on this case.
pub fn pseudo_linear_solvable(obs: &Observations) -> bool {
    let (n, l) = pseudo_linear_counts(obs);
    n >= l
}

/// Rejects cases the measurements cannot determine: fewer measurements
/// than unknowns in the exact model, and the mirror ambiguity — every
/// transmitter on one line through the receiver while the azimuths cannot
/// tell a target from its mirror image across that line (free per-target
/// azimuth biases, or one common bias and a single target).
///
/// Local rank deficiencies that only show at the estimate are reported by
/// the estimators (a singular information matrix).
pub fn check(obs: &Observations) -> Result<Checked<'_>> {
    let (measurements, unknowns) = exact_model_counts(obs);
    if measurements < unknowns {
        return Err(RadarError::TooFewMeasurements {
            measurements,
            unknowns,
            model: "exact measurement model",
        });
    }
    let mirror_blind = match obs.bias_model().azimuth {
        AzimuthBias::PerTarget => true,
        AzimuthBias::Common => obs.target_count() == 1,
        AzimuthBias::None => false,
    };
    if mirror_blind && transmitters_collinear_with_receiver(obs) {
        return Err(RadarError::DegenerateGeometry {
            reason: "every transmitter lies on one line through the receiver, and with free azimuth \
                     biases each target's mirror image across that line fits all measurements equally well"
                .into(),
        });
    }
    Ok(Checked { obs })
}

/// Observations that passed [`check`]: what the estimators' plans run on,
/// so that a case is checked once however many stages it goes through.
#[derive(Debug, Clone, Copy)]
pub struct Checked<'a> {
    obs: &'a Observations,
}

impl<'a> Checked<'a> {
    /// The observations.
    pub fn observations(&self) -> &'a Observations {
        self.obs
    }

    /// Whether the pseudo-linear CTLS step can run on this case.
    pub fn pseudo_linear_solvable(&self) -> bool {
        pseudo_linear_solvable(self.obs)
    }

    /// Degrees of freedom of the exact model's χ²: measurements less
    /// unknowns.
    pub fn degrees_of_freedom(&self) -> usize {
        let (measurements, unknowns) = exact_model_counts(self.obs);
        measurements - unknowns
    }
}

/// Whether all transmitters lie on one line through the receiver (to a
/// relative tolerance of 1e-9 of the largest baseline).
pub fn transmitters_collinear_with_receiver(obs: &Observations) -> bool {
    let g = obs.geometry();
    let rel: Vec<_> = g.transmitters.iter().map(|q| q - g.receiver).collect();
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
