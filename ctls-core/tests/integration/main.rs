//! ctls-core's integration tests, in one binary (one build and link for
//! all of them): the paths against each other, the derivative checks, the
//! statistics and the examples' problem classes.

mod common;
#[path = "../../examples/problems/mod.rs"]
mod problems;

mod blocks;
mod coupled;
mod derivatives;
mod examples;
mod linearized;
mod schur;
mod sparse;
mod statistics;
