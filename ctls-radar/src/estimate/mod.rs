//! The estimators: the seed paper's pipeline stage by stage, the
//! exact-model ML solve, the goodness-of-fit guard and the mirror rule,
//! and the plans that combine them ([`locate`]).

pub mod baselines;
mod covariance;
mod ctls;
mod dls;
mod guard;
mod mirror;
mod ml;
mod options;
mod pipeline;
mod plan;
mod planar;
mod report;
mod start;

pub use covariance::Covariance;
pub use ctls::{CtlsEstimate, ctls_step};
pub use dls::{dependent_ls, eliminate_range};
pub use guard::{MISFIT_PROBABILITY, chi_square_quantile};
pub use mirror::SCREEN_GATE;

pub use ml::{exact_cost, ml_refine};
pub use options::InitialGuess;
pub use options::{Estimator, LocateOptions, PipelineOptions, Refinement};
pub use pipeline::paper_pipeline;
pub use plan::{locate, locate_in};
pub use start::{initial_guess, ls_start};

pub(crate) use covariance::SpentAngle;

pub(crate) use ml::{covariance_of, recover_spent_biases, surface_slopes};

pub use report::{Ambiguity, Estimate, EstimateReport, MIRROR_COST_THRESHOLD, Stage, StageReport};
