//! Why an operation refused a case.

use crate::RadarError;

/// Why an operation refused a case.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandErrorKind {
    /// The input or the settings are invalid (the message names the field).
    InvalidInput,
    /// The case is valid but does not determine its answer: too few
    /// measurements, a degenerate geometry, or a mirror image that fits
    /// almost as well.
    NotIdentifiable,
}

/// An operation's refusal: its kind and the one-line message the command
/// line prints after `error: `.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{message}")]
pub struct CommandError {
    kind: CommandErrorKind,
    message: String,
}

impl CommandError {
    /// An invalid input, the message folded onto one line.
    pub fn invalid(message: impl AsRef<str>) -> Self {
        Self {
            kind: CommandErrorKind::InvalidInput,
            message: one_line(message.as_ref()),
        }
    }

    /// What kind of refusal.
    pub fn kind(&self) -> CommandErrorKind {
        self.kind
    }

    /// The one-line message.
    pub fn message(&self) -> &str {
        &self.message
    }
}

impl From<RadarError> for CommandError {
    fn from(e: RadarError) -> Self {
        let kind = match e {
            RadarError::TooFewMeasurements { .. }
            | RadarError::DegenerateGeometry { .. }
            | RadarError::Ambiguous { .. }
            | RadarError::Unbounded { .. } => CommandErrorKind::NotIdentifiable,
            _ => CommandErrorKind::InvalidInput,
        };
        Self {
            kind,
            message: one_line(&e.to_string()),
        }
    }
}

/// `msg` with every run of white space, line breaks included, made one
/// space.
pub fn one_line(msg: &str) -> String {
    msg.split_whitespace().collect::<Vec<_>>().join(" ")
}
