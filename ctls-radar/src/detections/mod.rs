//! Detections as a radar delivers them: a case in 2D or 3D, elevations
//! and altitudes, measurements that are missing, and a standard deviation
//! per measurement (version 2 of the command-line contract).
//!
//! [`Observations`](crate::Observations) is the seed paper's case — a
//! plane, every target seen by every illuminator with an azimuth, one noise
//! level — and keeps the paper's pipeline. A [`Detections`] case can hold
//! any of it and is solved by the exact-model maximum-likelihood path
//! ([`locate_detections`]): a block-coordinate start, then safeguarded
//! Newton over every position and bias on the rows that are present.
//!
//! ```
//! use ctls_radar::{DetectionScenario, locate_detections, DetectionOptions};
//!
//! // The paper's geometry lifted to 3D, with elevations, 20 % of the
//! // range sums missing.
//! let scenario = DetectionScenario::paper_3d().with_missing_rate(0.2);
//! let case = scenario.observe(7)?;
//! let estimate = locate_detections(&case, &DetectionOptions::default())?;
//! assert!(estimate.report.converged);
//! let crlb = scenario.crlb()?;
//! for (p, truth) in scenario.truth.positions.iter().enumerate() {
//!     let error = (estimate.state.positions[p] - truth).norm();
//!     assert!(error < 6.0 * crlb.position_rms(p) + 1e-6);
//! }
//! # Ok::<(), ctls_radar::RadarError>(())
//! ```

mod case;
mod estimate;
mod model;
mod pseudo_linear;
mod robust;
mod simulate;
#[cfg(test)]
mod tests;

pub use estimate::{
    DetectionCovariance, DetectionEstimate, DetectionOptions, MirrorChoice, detection_counts,
    detections_crlb, locate_detections, refine_detections,
};
pub use robust::{Loss, TargetResiduals, detection_residuals};
pub use simulate::{AltitudeMode, DetectionScenario, ReferenceMode};

pub use case::{
    Altitude, AngleBias, DetectionBiases, DetectionState, Detections, Dimension, Measured, Point3, Reference,
    TargetDetections,
};
