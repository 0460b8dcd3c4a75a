//! The words of the options that take one of a few values (`--loss
//! huber`, `"estimator": "ml"`): declared once per choice, read the same
//! way by the command line, serde (JSON settings, the Python keywords) and
//! the library, with one error: `'l1' is not one of linear, huber, cauchy`.

use crate::ctls_core::Weighting;
use crate::{DoaForm, Estimator, Refinement};

/// A choice written as one word.
pub trait Word: Sized + Copy + PartialEq + 'static {
    /// Each word and its value; the first word of a value is how it is
    /// written.
    const WORDS: &'static [(&'static str, Self)];

    /// The value of `word`.
    ///
    /// # Errors
    /// The sentence naming the word and every allowed one.
    fn from_word(word: &str) -> Result<Self, String> {
        Self::WORDS
            .iter()
            .find(|(w, _)| *w == word)
            .map(|(_, v)| *v)
            .ok_or_else(|| {
                let mut allowed: Vec<&str> = Vec::new();
                for (w, v) in Self::WORDS {
                    if !Self::WORDS.iter().any(|(u, x)| x == v && allowed.contains(u)) {
                        allowed.push(w);
                    }
                }
                format!("'{word}' is not one of {}", allowed.join(", "))
            })
    }

    /// How the value is written.
    fn word(self) -> &'static str {
        Self::WORDS
            .iter()
            .find(|(_, v)| *v == self)
            .map_or("?", |(w, _)| w)
    }
}

impl Word for Estimator {
    const WORDS: &'static [(&'static str, Self)] = &[
        ("default", Self::Default),
        ("pipeline", Self::Pipeline),
        ("ml", Self::Ml),
    ];
}

impl Word for DoaForm {
    const WORDS: &'static [(&'static str, Self)] = &[("robust", Self::Robust), ("tan", Self::Tan)];
}

impl Word for Weighting {
    const WORDS: &'static [(&'static str, Self)] =
        &[("ml", Self::MaximumLikelihood), ("frobenius", Self::Frobenius)];
}

impl Word for Refinement {
    const WORDS: &'static [(&'static str, Self)] = &[
        ("dependent-ls", Self::DependentLs),
        ("eliminate-range", Self::EliminateRange),
        ("dependent_ls", Self::DependentLs),
        ("eliminate_range", Self::EliminateRange),
    ];
}

/// `#[serde(with = "words")]` for a [`Word`] field.
pub(crate) fn serialize<T: Word, S: serde::Serializer>(v: &T, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(v.word())
}

/// `#[serde(with = "words")]` for a [`Word`] field.
pub(crate) fn deserialize<'de, T: Word, D: serde::Deserializer<'de>>(d: D) -> Result<T, D::Error> {
    let word = <std::borrow::Cow<'de, str> as serde::Deserialize>::deserialize(d)?;
    T::from_word(&word).map_err(serde::de::Error::custom)
}

/// The command line's parser of a [`Word`] option: its words, the other
/// spellings of a value as aliases.
#[cfg(feature = "cli")]
pub(crate) fn parser<T: Word + Send + Sync>() -> impl clap::builder::TypedValueParser<Value = T> {
    use clap::builder::{PossibleValue, TypedValueParser};
    let mut values: Vec<(PossibleValue, T)> = Vec::new();
    for (w, x) in T::WORDS {
        match values.iter_mut().find(|(_, v)| v == x) {
            Some((p, _)) => *p = p.clone().alias(*w),
            None => values.push((PossibleValue::new(*w), *x)),
        }
    }
    clap::builder::PossibleValuesParser::new(values.into_iter().map(|(p, _)| p))
        .map(|w| T::from_word(&w).unwrap_or(T::WORDS[0].1))
}

/// A positive finite number (`--loss-scale`).
#[cfg(feature = "cli")]
pub(crate) fn positive(text: &str) -> Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!("must be a positive number, got {text}")),
    }
}
