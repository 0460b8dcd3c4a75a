//! The command line's operations as library functions: a case's JSON text
//! in, the document `ctls-radar` writes out. The tool, the Python package
//! and the tests call these, so that a result is the same to the last bit
//! whichever way it was asked for.
//!
//! ```
//! use ctls_radar::command::{LocateSettings, Locator, SimulateSettings, simulate};
//! use ctls_radar::ctls_core::Workspace;
//!
//! let case = simulate(&SimulateSettings::default())?;
//! let locator = Locator::new(&LocateSettings::default())?;
//! let located = locator.locate(&case, &mut Workspace::new())?;
//! assert!(located.converged);
//! let text = serde_json::to_string(&located.result).expect("serialisable");
//! assert!(text.starts_with("{\"targets\":"));
//! # Ok::<(), ctls_radar::command::CommandError>(())
//! ```

mod crlb;
mod error;
mod locate;
mod simulate;
mod words;

pub use crlb::{CrlbJson, CrlbTargetJson, crlb};
pub use error::{CommandError, CommandErrorKind, one_line};
pub use locate::{LocateSettings, Located, Locator, LossKind};
pub use simulate::{ScenarioKind, SimulateAltitude, SimulateSettings, simulate};
pub use words::Word;
