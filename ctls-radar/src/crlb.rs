//! The Cramér–Rao bound of the exact measurement model, biases as nuisance
//! parameters.

use ctls_core::{CovarianceError, CtlsError, SolverOptions};

use crate::case::{Case, State};
use crate::error::{RadarError, Result};
use crate::estimate::{Covariance, recover_spent_biases};
use crate::model::exact::Exact;

/// The Cramér–Rao bound at `truth` on the measurement pattern and noise
/// levels of `case`: the inverse Fisher information of the exact model
/// (the seed paper's eqs. 2–3 and their 3D kin) over every position and
/// bias unknown. Its position blocks bound the covariance of any unbiased
/// estimator of the positions when the biases are unknown. The bound from
/// the range sums alone is that of [`Case::without_angles`]; under
/// per-target azimuth biases the two position blocks are equal (each
/// azimuth is spent on its own bias).
///
/// # Errors
/// A truth that does not fit the case; a singular Fisher information (the
/// measurements do not determine every unknown).
pub fn cramer_rao_bound(case: &Case, truth: &State) -> Result<Covariance> {
    let noise_free = case.noise_free(truth)?;
    let model = Exact::new(&noise_free);
    let x = model.unknowns.pack(truth, noise_free.receiver());
    let stage = |source| RadarError::Stage {
        stage: "the Cramér–Rao bound",
        source,
    };
    let solver = ctls_core::CtlsSolver::new(SolverOptions::default()).map_err(stage)?;
    match solver.covariance_separable(&model, &x) {
        Ok(inner) => {
            let mut state = truth.clone();
            let recovered = recover_spent_biases(&model, &mut state);
            Ok(Covariance::new(inner, model.unknowns.clone())
                .with_recovered(recovered)
                .with_slopes(crate::estimate::surface_slopes(&model.unknowns, &x)))
        }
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
