//! Cross-crate tests of ctls-radar on ctls-core, in one binary (one build
//! and link for all of them): the bound, noise-free recovery, the Monte
//! Carlo checks of the estimators, the shortcuts, the property tests of
//! the input.

mod crlb;
mod detections_monte_carlo;
mod fuzz;
mod monte_carlo;
mod noise_free;
mod off_line;
mod registration_monte_carlo;
mod shortcuts;
