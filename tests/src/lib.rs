//! Cross-crate integration tests of the ctls workspace; the tests live in
//! `tests/tests/`. The README's Rust examples are compiled and run as
//! doc-tests of this crate.

#[doc = include_str!("../../README.md")]
#[cfg(doctest)]
pub struct ReadmeDoctests;
