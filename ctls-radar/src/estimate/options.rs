//! The options of the estimators: which plan ([`Estimator`]), the paper's
//! pipeline, the ML solve, the rules for mirror images and misfits.

use ctls_core::{LinearWeights, SolverOptions, Weighting};

use crate::error::Result;
use crate::model::DoaForm;
use crate::robust::Loss;

/// Which plan of stages [`locate`](super::locate) runs.
///
/// | estimator | stages |
/// |---|---|
/// | `Default` | a start (the paper's pipeline on a regular case, else the linear start), the ML solve, the goodness-of-fit guard, the mirror rule |
/// | `Pipeline` | the paper's pipeline alone (a regular case only) |
/// | `Ml` | a start without the pipeline (the azimuth rays on a regular case, else the linear start), then as `Default` |
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub enum Estimator {
    /// The paper's pipeline (where the case allows it), then the
    /// exact-model ML solve.
    #[default]
    Default,
    /// The paper's pipeline only (posterior CTLS + dependent LS).
    Pipeline,
    /// A start without the pipeline, then the ML solve.
    Ml,
}

/// Configuration of [`locate`](super::locate).
///
/// | field | default |
/// |---|---|
/// | `estimator` | `Default` |
/// | `pipeline` | [`PipelineOptions::default`] (its `solver` is the ML solve's too) |
/// | `fallback` | on |
/// | `handoff_tolerance` | `Some(0.5)` |
/// | `allow_ambiguous` | off |
/// | `loss` | `Linear` |
/// | `start_rounds` | 4 |
/// | `ctls_step` | off |
/// | `ml_refinement` | on |
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct LocateOptions {
    /// Which plan.
    pub estimator: Estimator,
    /// The pipeline's options; its `solver` is also the ML solve's.
    pub pipeline: PipelineOptions,
    /// When the start fails, does not converge, or ends at an implausible
    /// cost, also try the start that follows each target's measured
    /// rays, and keep the better result by the exact-model likelihood.
    pub fallback: bool,
    /// Gradient tolerance of the pipeline's Newton solves when the ML
    /// solve follows. The ML solve re-converges over positions and biases
    /// jointly to `pipeline.solver.gradient_tolerance`, so the pipeline
    /// need only hand it a start in the right basin. The rule is the
    /// solver's relative one (`maxⱼ |gⱼ|/dⱼ ≤ tol·(1 + √f)`); the final
    /// estimates move by less than 1e-6 of their standard deviations (the
    /// `radar_shortcuts` test checks it). `None`: the pipeline's own
    /// tolerance.
    pub handoff_tolerance: Option<f64>,
    /// Report a 2D target whose mirror image fits within
    /// [`MIRROR_COST_THRESHOLD`](super::MIRROR_COST_THRESHOLD) (in
    /// [`Estimate::ambiguities`](super::Estimate::ambiguities), the better
    /// image as the position and a covariance that spans both) instead of
    /// failing with [`RadarError::Ambiguous`](crate::RadarError::Ambiguous).
    /// (In 3D the above-plane image is always reported, with a warning.)
    pub allow_ambiguous: bool,
    /// The loss on the whitened residuals of the ML solve. A robust one is
    /// minimised by IRLS after the first ML solve.
    pub loss: Loss,
    /// Rounds of the block-coordinate start (each target re-fitted alone,
    /// then every bias set to the median misfit).
    pub start_rounds: usize,
    /// After the linear start, Newton on the CTLS cost of the same
    /// equations (the paper's step 2 on a case its pipeline cannot take).
    pub ctls_step: bool,
    /// Solve the exact model by ML after the linear start (default on).
    /// Off: the linear start (and CTLS step) is the estimate, with the
    /// exact model's covariance there; the mirror rule and the restarts,
    /// which need the ML solve, are off with it. (On a regular case the
    /// paper's pipeline alone is [`Estimator::Pipeline`].)
    pub ml_refinement: bool,
}

impl Default for LocateOptions {
    fn default() -> Self {
        Self {
            estimator: Estimator::Default,
            pipeline: PipelineOptions::default(),
            fallback: true,
            handoff_tolerance: Some(0.5),
            allow_ambiguous: false,
            loss: Loss::Linear,
            start_rounds: 4,
            ctls_step: false,
            ml_refinement: true,
        }
    }
}

impl LocateOptions {
    /// The options of `estimator`, the rest default.
    pub fn of(estimator: Estimator) -> Self {
        Self {
            estimator,
            ..Self::default()
        }
    }

    /// The seed paper as printed: its pipeline alone, tan-form DOA,
    /// Frobenius weighting, unweighted LS start.
    pub fn paper() -> Self {
        Self {
            estimator: Estimator::Pipeline,
            pipeline: PipelineOptions::paper(),
            ..Self::default()
        }
    }

    pub(crate) fn validate(&self) -> Result<()> {
        if let Some(t) = self.handoff_tolerance
            && !(t.is_finite() && t > 0.0)
        {
            return Err(crate::error::invalid(
                "handoff_tolerance",
                "must be finite and positive",
            ));
        }
        self.loss.check()?;
        self.pipeline.validate()
    }
}

/// How the dependency `R_p = ‖r_p‖` is re-imposed after the CTLS step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub enum Refinement {
    /// The paper's dependent LS on squared coordinates with the four-way
    /// sign choice (eqs. 17–22).
    #[default]
    DependentLs,
    /// CTLS with `R_p` eliminated (no singularity on the axes).
    EliminateRange,
}

/// Configuration of [`paper_pipeline`](super::paper_pipeline).
///
/// | field | default | paper |
/// |---|---|---|
/// | `doa_form` | `Robust` | `Tan` (eq. 6) |
/// | `weighting` | `MaximumLikelihood` | `Frobenius` (eq. 10) |
/// | `refinement` | `DependentLs` | `DependentLs` |
/// | `initial_guess` | `AzimuthRay` | `Paper` (step 1) |
/// | `ls_weights` | CTLS weights at the guess | `Unit` (step 2(1)) |
/// | `newton_bias_tolerance` | none: the solver's own rules | `(ε₁ m, ε₂ rad)` (step 2(3)) |
/// | `posterior_tolerance` | `(ε₃, ε₄) = (1e-3 m, 1e-7 rad)` | step 4(3) |
/// | `max_posterior_iterations` | 20 | — |
/// | `warm_start` | true: passes after the first start Newton from the previous pass | false: every pass from the LS start |
/// | `skip_idempotent_passes` | true: one pass when a second provably repeats it (see the field) | — |
/// | `solver` | core defaults with `gradient_tolerance = 1e-8` | — |
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct PipelineOptions {
    /// Form of the DOA equation.
    pub doa_form: DoaForm,
    /// Weighting of the CTLS cost (and hence of the dependent LS).
    pub weighting: Weighting,
    /// How `R_p = ‖r_p‖` is re-imposed.
    pub refinement: Refinement,
    /// The first guess of each pass.
    pub initial_guess: InitialGuess,
    /// Row weights of the LS start; `None` uses the CTLS weights of
    /// `weighting` at the first guess.
    pub ls_weights: Option<LinearWeights>,
    /// `(ε₁, ε₂)`: also stop Newton when every range-bias increment is
    /// below ε₁ (m) and every azimuth-bias increment below ε₂ (rad).
    pub newton_bias_tolerance: Option<(f64, f64)>,
    /// `(ε₃, ε₄)`: stop the posterior iteration when every range-bias
    /// correction is below ε₃ (m) and every azimuth-bias correction below
    /// ε₄ (rad).
    pub posterior_tolerance: (f64, f64),
    /// Limit on the posterior passes.
    pub max_posterior_iterations: usize,
    /// Start each pass after the first from the previous pass's CTLS
    /// estimate (its biases zeroed, as the data now carry the correction)
    /// instead of a new LS start. Same fixed point, fewer iterations.
    pub warm_start: bool,
    /// End the posterior iteration after a pass when the next would repeat
    /// it: with the robust DOA form, the ML weighting, the CTLS core and a
    /// warm start, every equation, weight and sign criterion sees the
    /// measurements and the biases only through `u − δ` and `θ − Δθ`. The
    /// whole pass is then equivariant under the bias correction of
    /// eqs. 23–24: if its Newton solves stopped at a minimum (scaled
    /// gradient below tolerance), that minimum seen from the corrected data
    /// is the next pass's warm start and already its minimum, the dependent
    /// LS returns the same positions, and the next corrections are rounding,
    /// far below ε₃ and ε₄. A pass whose Newton solve stalled (step tolerance,
    /// iteration limit) is followed by the next pass as usual, which carries
    /// on from it. Off: the verifying pass always runs. The tan form and
    /// the Frobenius weighting are not equivariant and always iterate.
    pub skip_idempotent_passes: bool,
    /// The Newton solver's options (its weighting is overridden by
    /// `weighting`). With `covariance` off no stage computes one.
    pub solver: SolverOptions,
}

impl Default for PipelineOptions {
    fn default() -> Self {
        Self {
            doa_form: DoaForm::Robust,
            weighting: Weighting::MaximumLikelihood,
            refinement: Refinement::DependentLs,
            initial_guess: InitialGuess::AzimuthRay,
            ls_weights: None,
            newton_bias_tolerance: None,
            posterior_tolerance: (1e-3, 1e-7),
            max_posterior_iterations: 20,
            warm_start: true,
            skip_idempotent_passes: true,
            // 1e-8 instead of the core's 1e-10: the last Newton step then
            // moves an estimate by ~1e-8 of its standard deviation, far
            // below its noise, and a verification iteration per solve is
            // saved.
            solver: {
                let mut solver = SolverOptions::default();
                solver.gradient_tolerance = 1e-8;
                solver
            },
        }
    }
}

impl PipelineOptions {
    /// The seed paper as printed: tan-form DOA, Frobenius weighting,
    /// unweighted LS start.
    pub fn paper() -> Self {
        Self {
            doa_form: DoaForm::Tan,
            weighting: Weighting::Frobenius,
            initial_guess: InitialGuess::Paper,
            ls_weights: Some(LinearWeights::Unit),
            warm_start: false,
            ..Self::default()
        }
    }

    pub(crate) fn validate(&self) -> Result<()> {
        let (e3, e4) = self.posterior_tolerance;
        if !(e3 >= 0.0 && e4 >= 0.0) {
            return Err(crate::error::invalid(
                "posterior_tolerance",
                "must be non-negative",
            ));
        }
        if let Some((e1, e2)) = self.newton_bias_tolerance
            && !(e1 >= 0.0 && e2 >= 0.0)
        {
            return Err(crate::error::invalid(
                "newton_bias_tolerance",
                "must be non-negative",
            ));
        }
        if self.max_posterior_iterations == 0 {
            return Err(crate::error::invalid(
                "max_posterior_iterations",
                "must be at least 1",
            ));
        }
        Ok(())
    }
}

/// How the first guess of positions and biases is formed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub enum InitialGuess {
    /// The paper's step 1: every bias zero and each target on its measured
    /// bearing at `R̂_p = (1/2M) Σ_m u_mp`.
    Paper,
    /// Each target on its measured bearing at the median, over
    /// transmitters, of the range at which the bearing meets the bistatic
    /// ellipse `‖r − q_m‖ + ‖r‖ = u_mp`; each range bias then the median
    /// misfit over targets. It needs no pseudo-linear solve, so it stays
    /// usable when that system is badly conditioned (transmitters nearly in
    /// a line with the receiver). The default: from it the CTLS step
    /// needs 4–7 Newton iterations whatever the number of targets, against
    /// 7–57 from the paper's guess (measured on random scenarios of 8 to
    /// 5000 targets).
    #[default]
    AzimuthRay,
}
