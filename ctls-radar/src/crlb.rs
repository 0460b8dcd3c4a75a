//! The Cramér–Rao bound of the exact measurement model, biases as nuisance
//! parameters.

use ctls_core::{CovarianceError, CtlsError, SolverOptions};

use crate::covariance::RadarCovariance;
use crate::error::{RadarError, Result};
use crate::geometry::{AzimuthBias, BiasModel, Geometry, NoiseLevels, Observations, TargetObservation};
use crate::model::exact::Exact;
use crate::state::{RadarState, TargetRange, Unknowns};

/// The noise-free measurements of `truth` (biases included).
pub fn noise_free_observations(
    geometry: &Geometry,
    truth: &RadarState,
    noise: NoiseLevels,
    model: BiasModel,
) -> Result<Observations> {
    truth.check("truth", truth.positions.len(), geometry.transmitter_count())?;
    let targets = truth
        .positions
        .iter()
        .enumerate()
        .map(|(p, r)| TargetObservation {
            azimuth: geometry.azimuth(r) + truth.azimuth_bias_of(p),
            bistatic_range: (0..geometry.transmitter_count())
                .map(|m| geometry.bistatic_range(r, m) + truth.range_bias_of(m))
                .collect(),
        })
        .collect();
    Observations::new(geometry.clone(), targets, noise, model)
}

/// Which measurements a bound counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Measurements {
    All,
    RangeSumsOnly,
}

fn bound(obs: &Observations, truth: &RadarState, measurements: Measurements) -> Result<RadarCovariance> {
    let model = obs.bias_model();
    let frame = obs.frame();
    let unknowns = Unknowns {
        doa_rows: measurements == Measurements::All,
        ..Unknowns::new(
            obs.target_count(),
            obs.transmitter_count(),
            model,
            TargetRange::Norm,
        )
    };
    let x = unknowns.pack(&truth.restricted_to(model), &frame.receiver);
    let problem = Exact::new(frame, unknowns.clone());
    let stage = |source| RadarError::Stage {
        stage: "the Cramér–Rao bound",
        source,
    };
    let solver = ctls_core::CtlsSolver::new(SolverOptions::default()).map_err(stage)?;
    match solver.covariance_separable(&problem, &x) {
        Ok(c) => Ok(RadarCovariance::new(c, unknowns, None)),
        Err(CtlsError::Covariance(CovarianceError::Singular)) => Err(RadarError::DegenerateGeometry {
            reason: "the Fisher information is singular: the measurements do not determine every unknown"
                .into(),
        }),
        Err(CtlsError::Covariance(_)) => Err(RadarError::DegenerateGeometry {
            reason:
                "the Fisher information cannot be evaluated (a target on the receiver or on a transmitter)"
                    .into(),
        }),
        Err(e) => Err(stage(e)),
    }
}

/// The Cramér–Rao bound at `truth`: the inverse Fisher information of the
/// exact model (eqs. 2–3) over positions and the biases of `model`. Its
/// position blocks bound the covariance of any unbiased estimator of the
/// positions when the biases are unknown.
pub fn cramer_rao_bound(
    geometry: &Geometry,
    truth: &RadarState,
    noise: NoiseLevels,
    model: BiasModel,
) -> Result<RadarCovariance> {
    let obs = noise_free_observations(geometry, truth, noise, model)?;
    bound(&obs, &truth.restricted_to(model), Measurements::All)
}

/// The bound from the range sums alone (no azimuths, hence no azimuth
/// biases). Under per-target azimuth biases the full bound's position
/// blocks equal these: each azimuth is spent on its own bias.
pub fn tdoa_only_bound(
    geometry: &Geometry,
    truth: &RadarState,
    noise: NoiseLevels,
    range_model: crate::geometry::RangeBias,
) -> Result<RadarCovariance> {
    let model = BiasModel {
        azimuth: AzimuthBias::None,
        range: range_model,
    };
    let obs = noise_free_observations(geometry, truth, noise, model)?;
    bound(&obs, &truth.restricted_to(model), Measurements::RangeSumsOnly)
}
