//! Cross-crate integration tests of the ctls workspace; the tests live in
//! `tests/tests/radar/` (one binary). The README's Rust examples are compiled and run as
//! doc-tests of this crate.

#[doc = include_str!("../../README.md")]
#[cfg(doctest)]
pub struct ReadmeDoctests;

/// The property tests' configuration: `cases` cases from a fixed seed, so
/// that `cargo test` explores the same cases on every machine; set
/// `PROPTEST_RNG_SEED` to explore others.
pub fn proptest_config(cases: u32) -> proptest::test_runner::Config {
    let mut config = proptest::test_runner::Config::with_cases(cases);
    if config.rng_seed == proptest::test_runner::RngSeed::Random {
        config.rng_seed = proptest::test_runner::RngSeed::Fixed(20_261_213);
    }
    config
}
