//! The estimators: the seed paper's pipeline stage by stage, the
//! exact-model ML refinement, and the default estimator that combines them.

mod ambiguity;
pub mod baselines;
mod ctls;
mod dls;
mod locate;
mod ml;
mod pipeline;
mod report;
mod start;

pub use ambiguity::{Ambiguity, MIRROR_COST_THRESHOLD, MirrorAxis, mirror_images};
pub use ctls::{CtlsEstimate, ctls_step};
pub use dls::{dependent_ls, eliminate_range};
pub use locate::{LocateOptions, locate, locate_in};
pub use ml::ml_refine;
pub use pipeline::{PipelineOptions, Refinement, paper_pipeline};
pub use start::{InitialGuess, initial_guess, ls_start};

pub(crate) use report::exact_problem;
pub use report::{Estimate, EstimateReport, Stage, StageReport, exact_cost};
