//! The radar equations stated for the core solver.

pub(crate) mod exact;
pub(crate) mod pseudo_linear;

pub use pseudo_linear::DoaForm;

#[cfg(test)]
mod tests;
