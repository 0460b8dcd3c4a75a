//! Joint DOA/TDOA bias registration and passive localisation for a
//! multistatic passive radar: one receiver, `M` illuminators of
//! opportunity at known positions, `P` targets, each seen as an azimuth
//! and `M` bistatic range sums, all corrupted by unknown biases and noise.
//!
//! The crate implements the seed paper (Zuo, Chen & Cai, *Single-observer
//! DOA/TDOA registration and passive localization based on constrained
//! total least squares*, JEIT 2019) on top of `ctls-core`, stage by stage —
//! [`ls_start`], [`ctls_step`], [`dependent_ls`], the posterior iteration
//! [`paper_pipeline`] — and around it what an engineer needs: bias models
//! ([`BiasModel`]), a robust DOA equation ([`DoaForm`]), an exact-model ML
//! refinement ([`ml_refine`]), the Cramér–Rao bound
//! ([`cramer_rao_bound`]), identifiability checks — including the
//! near-ambiguity rule, which refuses (or, under
//! [`LocateOptions::allow_ambiguous`], flags) a target whose mirror image
//! fits almost as well ([`mirror_images`]) — and a seeded simulator
//! ([`Scenario`]). [`locate`] is the default estimator.
//!
//! # Example
//!
//! ```
//! use ctls_radar::{Scenario, locate, LocateOptions};
//!
//! // One noisy draw of the paper's scenario (8 targets, 10 illuminators).
//! let scenario = Scenario::paper();
//! let observations = scenario.observe(42)?;
//! let estimate = locate(&observations, &LocateOptions::default())?;
//! assert!(estimate.report.converged);
//!
//! let crlb = scenario.crlb()?;
//! let cov = estimate.covariance.as_ref().expect("identifiable");
//! for (p, (est, truth)) in estimate.state.positions.iter().zip(&scenario.truth.positions).enumerate() {
//!     let error = (est - truth).norm();
//!     // Within a few standard deviations of the truth…
//!     assert!(error < 6.0 * cov.position_rms(p));
//!     // …and the covariance is close to the bound.
//!     assert!((cov.position_rms(p) / crlb.position_rms(p) - 1.0).abs() < 0.2);
//! }
//! # Ok::<(), ctls_radar::RadarError>(())
//! ```

pub mod command;
mod covariance;
mod crlb;
mod detections;
mod error;
mod estimate;
pub mod geodesy;
mod geometry;
mod identifiability;
pub mod json;
mod model;
mod simulate;
mod state;

pub use covariance::RadarCovariance;
pub use crlb::{cramer_rao_bound, noise_free_observations, tdoa_only_bound};
pub use detections::{
    Altitude, AltitudeMode, AngleBias, DetectionBiases, DetectionCovariance, DetectionEstimate,
    DetectionOptions, DetectionScenario, DetectionState, Detections, Dimension, Loss, Measured, MirrorChoice,
    Point3, Reference, ReferenceMode, TargetDetections, TargetResiduals, detection_counts,
    detection_residuals, detections_crlb, locate_detections, refine_detections,
};
pub use error::{RadarError, Result};
pub use estimate::{
    Ambiguity, CtlsEstimate, Estimate, EstimateReport, InitialGuess, LocateOptions, MIRROR_COST_THRESHOLD,
    MirrorAxis, PipelineOptions, Refinement, Stage, StageReport, baselines, ctls_step, dependent_ls,
    eliminate_range, exact_cost, initial_guess, locate, locate_in, ls_start, mirror_images, ml_refine,
    paper_pipeline,
};
pub use geometry::{
    AzimuthBias, BiasModel, Geometry, NoiseLevels, Observations, Point, RangeBias, TargetObservation,
    wrap_angle,
};
pub use identifiability::{
    Checked, check as check_identifiable, exact_model_counts, pseudo_linear_counts, pseudo_linear_solvable,
    transmitters_collinear_with_receiver,
};
pub use model::DoaForm;
pub use simulate::{PAPER_SCENARIO_JSON, RandomScenario, Scenario, standard_normal};
pub use state::RadarState;

/// The core solver this crate builds on.
pub use ctls_core;
