//! Reading a case: the JSON text into a validated [`Case`], with the
//! presentation (angle unit and zero, geodetic frame) its result is
//! written in.

use super::known::check_keys;
use super::schema::{CaseJson, ObjectOnly, RawCase};
use super::validate::{Presentation, into_case};
use crate::case::Case;
use crate::error::{Result, invalid};

/// A case as read: the case, its targets' ids, how it writes its angles
/// and positions (for writing its result the same way), and what the
/// reader has to say about it (a field it does not know).
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct Parsed {
    /// The validated case.
    pub case: Case,
    /// Each target's `id`, if any.
    pub ids: Vec<Option<String>>,
    /// Its angle unit and zero, and its frame.
    pub presentation: Presentation,
    /// Warnings about the text (an unknown field and the closest known
    /// one), one sentence each.
    pub warnings: Vec<String>,
}

/// Parses and validates one case; errors name the field
/// (`targets[1].azimuth: …`).
///
/// # Errors
/// Malformed JSON, a missing or invalid field.
pub fn parse(text: &str) -> Result<Parsed> {
    // Valid input with known keys only takes the fast parser; anything
    // else is parsed again by serde_json, its unknown keys named and
    // dropped, and the rest read with path tracking to name a bad field.
    // Both parsers round every number correctly: they read the same case.
    let (raw, warnings) = match sonic_rs::from_str::<ObjectOnly<RawCase>>(text) {
        Ok(raw) => (raw, Vec::new()),
        Err(_) => parse_slowly(text)?,
    };
    let (case, ids, presentation) = into_case(raw.0.into_case_json())?;
    Ok(Parsed {
        case,
        ids,
        presentation,
        warnings,
    })
}

fn parse_slowly(text: &str) -> Result<(ObjectOnly<RawCase>, Vec<String>)> {
    let Ok(mut value) = serde_json::from_str::<serde_json::Value>(text) else {
        // Malformed JSON: the path-tracking parse says where.
        return parse_with_path(text).map(|raw| (raw, Vec::new()));
    };
    let warnings = check_keys(&mut value)?;
    let raw = serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        let field = if path == "." || path.is_empty() {
            "input".to_string()
        } else {
            path
        };
        invalid(field, e.into_inner().to_string())
    })?;
    Ok((raw, warnings))
}

/// Validates a case document.
///
/// # Errors
/// A missing or invalid field.
pub fn case_from_json(case: &CaseJson) -> Result<(Case, Vec<Option<String>>)> {
    into_case(case.clone()).map(|(c, ids, _)| (c, ids))
}

fn parse_with_path(text: &str) -> Result<ObjectOnly<RawCase>> {
    let mut de = serde_json::Deserializer::from_str(text);
    let raw: ObjectOnly<RawCase> = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        let field = if path == "." || path.is_empty() {
            "input".to_string()
        } else {
            path
        };
        let reason = if inner.is_eof() {
            format!("the JSON ends too early ({inner})")
        } else {
            inner.to_string()
        };
        invalid(field, reason)
    })?;
    de.end()
        .map_err(|e| invalid("input", format!("trailing characters after the case ({e})")))?;
    Ok(raw)
}
