//! What the stages of the paper's pipeline hand each other: a working
//! state and, when asked for, a covariance in the pipeline's unknowns.

use ctls_core::CovarianceError;

use super::covariance::Covariance;
use super::ml::exact_cost;
use super::report::{Estimate, EstimateReport};
use crate::case::Case;
use crate::model::frame::PlanarState;
use crate::model::unknowns::Unknowns;

/// What a stage of the pipeline returns: its working state and, when it
/// was asked for, the covariance in the pipeline's unknowns.
#[derive(Debug, Clone)]
pub(crate) struct PipelineEstimate {
    pub state: PlanarState,
    pub covariance: Result<PlanarCovariance, CovarianceError>,
    pub report: EstimateReport,
}

/// A covariance over the pipeline's exact layout, which is the exact
/// model's for a regular case (with or without the azimuth rows).
#[derive(Debug, Clone)]
pub(crate) struct PlanarCovariance {
    pub inner: ctls_core::Covariance,
    /// After the dependent LS: `d(position)/d(square)` per unknown.
    pub scale: Option<Vec<f64>>,
    pub doa_rows: bool,
}

impl PipelineEstimate {
    /// The estimate in the case's terms; its cost the exact model's when
    /// `with_cost` (else the report's).
    pub(crate) fn finish(self, case: &Case, with_cost: bool) -> Estimate {
        let state = self.state.to_state(case.transmitter_count());
        let mut report = self.report;
        if with_cost {
            report.cost = exact_cost(case, &state);
        }
        let covariance = self.covariance.map(|c| {
            let cov = Covariance::new(c.inner, Unknowns::new(case, c.doa_rows));
            match c.scale {
                Some(scale) => cov.with_scale(scale),
                None => cov,
            }
        });
        Estimate {
            state,
            covariance,
            report,
            ambiguities: Vec::new(),
            warnings: Vec::new(),
            degrees_of_freedom: crate::identifiability::measurement_counts(case).degrees_of_freedom(),
        }
    }
}
