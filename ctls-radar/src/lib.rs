//! Joint DOA/TDOA bias registration and passive localisation for a
//! multistatic passive radar: a receiver, `M` illuminators of opportunity
//! at known positions, `P` targets, each seen as an azimuth (and in 3D an
//! elevation) and `M` bistatic range sums, all corrupted by unknown biases
//! and noise; measurements may be missing, weighted one by one, grouped in
//! tracks, referenced to known positions, and written in a geodetic frame.
//!
//! One model serves every case ([`Case`], in 2D or 3D): the estimators are
//! plans of stages run on it ([`locate`], chosen by [`Estimator`]). The
//! seed paper (Zuo, Chen & Cai, *Single-observer DOA/TDOA registration and
//! passive localization based on constrained total least squares*, JEIT
//! 2019) is one plan, stage by stage — [`ls_start`], [`ctls_step`],
//! [`dependent_ls`], the posterior iteration [`paper_pipeline`] — on a
//! regular case ([`Case::is_regular`]); around it: bias models
//! ([`BiasModel`]), a robust DOA equation ([`DoaForm`]), the exact-model
//! ML solve ([`ml_refine`]), robust losses ([`Loss`]), the goodness-of-fit
//! guard, the near-ambiguity rule (a target whose mirror image fits almost
//! as well is refused, or under [`LocateOptions::allow_ambiguous`]
//! flagged), the Cramér–Rao bound ([`cramer_rao_bound`]) and a seeded
//! simulator ([`Scenario`]).
//!
//! # Example
//!
//! ```
//! use ctls_radar::{LocateOptions, Scenario, locate};
//!
//! // One noisy draw of the paper's scenario (8 targets, 10 illuminators).
//! let scenario = Scenario::paper();
//! let case = scenario.observe(42)?;
//! let estimate = locate(&case, &LocateOptions::default())?;
//! assert!(estimate.report.converged && estimate.warnings.is_empty());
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

mod case;
pub mod command;
mod crlb;
mod error;
mod estimate;
pub mod geodesy;
mod identifiability;
pub mod io;
mod model;
mod robust;
mod simulate;

pub use case::{
    Altitude, AngleBias, BiasModel, Case, Dimension, Measured, Point, RangeBias, Reference, Sighting, State,
    Target, wrap_angle,
};
pub use crlb::cramer_rao_bound;
pub use error::{RadarError, Result};
pub use estimate::{
    Ambiguity, Covariance, CtlsEstimate, Estimate, EstimateReport, Estimator, InitialGuess, LocateOptions,
    MIRROR_COST_THRESHOLD, MISFIT_PROBABILITY, PipelineOptions, Refinement, SCREEN_GATE, Stage, StageReport,
    baselines, chi_square_quantile, ctls_step, dependent_ls, eliminate_range, exact_cost, initial_guess,
    locate, locate_in, ls_start, ml_refine, paper_pipeline,
};
pub use identifiability::{Counts, measurement_counts, transmitters_collinear_with_receiver};
pub use model::DoaForm;
pub use robust::{Loss, Residuals, residuals};
pub use simulate::{
    AltitudeMode, PAPER_SCENARIO_JSON, RandomScenario, ReferenceMode, Scenario, standard_normal,
};

/// The core solver this crate builds on.
pub use ctls_core;
