//! Typed errors of the radar layer.

use ctls_core::CtlsError;

/// Why a case cannot be solved, or why a stage failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RadarError {
    /// A field is missing, has the wrong length or an invalid value.
    #[error("{field}: {reason}")]
    InvalidInput {
        /// The field, named as in the JSON contract (`targets[2].azimuth`).
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// Fewer measurements than unknowns.
    #[error(
        "not identifiable: {measurements} measurements for {unknowns} unknowns ({model}); \
         add transmitters or targets, or choose a bias model with fewer biases"
    )]
    TooFewMeasurements {
        /// Number of scalar measurements (or pseudo-linear equations).
        measurements: usize,
        /// Number of unknowns.
        unknowns: usize,
        /// Which model was counted.
        model: &'static str,
    },
    /// The geometry leaves the answer undetermined.
    #[error("not identifiable: {reason}")]
    DegenerateGeometry {
        /// The cause, in words.
        reason: String,
    },
    /// A target's mirror image fits its measurements almost as well as the
    /// estimate (within [`MIRROR_COST_THRESHOLD`](crate::MIRROR_COST_THRESHOLD)):
    /// the data do not say which of the two it is.
    #[error(
        "not identifiable: targets[{target}]: its mirror image across the sensors' line (through \
         ({axis_x:.1}, {axis_y:.1}) at bearing {axis_bearing:.6} rad), at ({x:.1}, {y:.1}), fits \
         within a cost increase of {cost_increase:.3} (< 10.83); pass --allow-ambiguous for both images"
    )]
    Ambiguous {
        /// The target index.
        target: usize,
        /// The other image (m).
        x: f64,
        /// The other image (m).
        y: f64,
        /// Its cost less the estimate's.
        cost_increase: f64,
        /// A point of the mirror line (m).
        axis_x: f64,
        /// A point of the mirror line (m).
        axis_y: f64,
        /// The line's direction (rad).
        axis_bearing: f64,
    },
    /// A re-fit of a target from another start ran out far beyond every
    /// sensor and still fits within
    /// [`MIRROR_COST_THRESHOLD`](crate::MIRROR_COST_THRESHOLD): the
    /// measurements do not bound its position.
    #[error(
        "not identifiable: targets[{target}]: its measurements do not bound its position: a fit {:.0} km \
         from the receiver is within a cost increase of {cost_increase:.3} (< 10.83)",
        distance / 1e3
    )]
    Unbounded {
        /// The target index.
        target: usize,
        /// How far from the receiver the other fit is (m).
        distance: f64,
        /// Its cost less the estimate's.
        cost_increase: f64,
    },
    /// The paper's tan-form DOA equation is singular for this target.
    #[error(
        "the tan-form DOA equation is singular for target {target} (azimuth {azimuth:.6} rad is within \
         1e-6 of ±π/2); use the robust DOA form"
    )]
    TanSingularity {
        /// The target index.
        target: usize,
        /// Its (corrected) azimuth.
        azimuth: f64,
    },
    /// A stage could not produce an estimate (a numerical breakdown of the
    /// solver at its start, typically a target on a transmitter or on the
    /// receiver, or options the solver rejects): the one way a core error
    /// reaches the caller, with the stage it happened in.
    #[error("{stage} failed: {source}")]
    Stage {
        /// The stage.
        stage: &'static str,
        /// The solver's error.
        #[source]
        source: CtlsError,
    },
}

/// Shorthand for results of this crate.
pub type Result<T, E = RadarError> = std::result::Result<T, E>;

pub(crate) fn invalid(field: impl Into<String>, reason: impl Into<String>) -> RadarError {
    RadarError::InvalidInput {
        field: field.into(),
        reason: reason.into(),
    }
}
