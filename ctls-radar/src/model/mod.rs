//! The radar equations stated for the core solver: where the unknowns
//! live, the exact measurement model (the ML cost, the covariance and the
//! bound), a target fitted alone, the pseudo-linear equations of the
//! paper's pipeline (on the regular view of a case) and of the linear
//! start.

pub(crate) mod exact;
pub(crate) mod frame;
pub(crate) mod linear;
pub(crate) mod pseudo_linear;
pub(crate) mod sensors;
mod target_fit;
pub(crate) mod unknowns;

pub use pseudo_linear::DoaForm;

#[cfg(test)]
mod tests;
