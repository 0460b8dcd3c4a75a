//! The JSON contract of the `ctls-radar` command line (`docs/cli.md`): a
//! case in ([`parse`]), its result out ([`result_json`]), and the case
//! documents `simulate` writes ([`case_json`]); with the `cli` feature,
//! the batch driver ([`batch`]).
//!
//! ```
//! use ctls_radar::{LocateOptions, io, locate};
//! let text = r#"{
//!   "transmitters": [[12000, -3500], [-20000, 8000], [5000, 15000], [-8000, -12000]],
//!   "targets": [{"id": "t1", "azimuth": 0.7854,
//!                "bistatic_range": [53108.7, 70045.5, 44095.7, 70804.9]}],
//!   "noise": {"azimuth_std": 0.02, "bistatic_range_std": 5.0},
//!   "bias_model": {"azimuth": "none", "range": "none"}
//! }"#;
//! let parsed = io::parse(text)?;
//! let estimate = locate(&parsed.case, &LocateOptions::default())?;
//! let out = io::result_json(&parsed.case, &parsed.ids, &estimate, &parsed.presentation, false);
//! assert!(out.diagnostics.converged);
//! let (x, y) = (out.targets[0].position[0], out.targets[0].position[1]);
//! assert!((x - 20_000.0).abs() < 50.0 && (y - 20_000.0).abs() < 50.0);
//! # Ok::<(), ctls_radar::RadarError>(())
//! ```

#[cfg(feature = "cli")]
pub mod batch;
mod known;
mod read;
mod schema;
mod validate;
mod write;

pub use read::{Parsed, case_from_json, parse};
pub use schema::{
    AngleUnit, AnglesJson, AzimuthWord, AzimuthZero, BiasModelJson, CaseJson, FrameJson, NoiseJson,
    RangeWord, SPEED_OF_LIGHT, TargetJson,
};
pub use validate::{GeodeticFrame, Presentation};
pub use write::{
    AlternativeJson, DiagnosticsJson, RangeForm, ResidualsJson, ResultJson, TargetResultJson, case_json,
    present_case, result_json,
};
