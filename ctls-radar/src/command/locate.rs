//! `ctls-radar locate`: one case's text in, its result document out.

use serde::{Deserialize, Serialize};

use super::CommandError;
use super::words::{self, Word};
use crate::ctls_core::{Weighting, Workspace};
use crate::io::{self, ResultJson};
use crate::{DoaForm, Estimator, LocateOptions, Loss, PipelineOptions, Refinement, locate_in};

/// The loss on the whitened residuals of the ML solve (`--loss`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LossKind {
    /// e²: maximum likelihood under Gaussian noise.
    #[default]
    Linear,
    /// Huber's loss (default scale 1.5 σ).
    Huber,
    /// Cauchy's loss (default scale 2.4 σ).
    Cauchy,
}

impl Word for LossKind {
    const WORDS: &'static [(&'static str, Self)] = &[
        ("linear", Self::Linear),
        ("huber", Self::Huber),
        ("cauchy", Self::Cauchy),
    ];
}

/// Everything `locate` can be told besides the case, declared once: the
/// command line's options (`--loss-scale`), the JSON settings and the
/// Python keywords (`loss_scale`) are these fields.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::Args))]
#[serde(default, deny_unknown_fields)]
#[non_exhaustive]
pub struct LocateSettings {
    /// Which estimator: `default` (the paper's pipeline, then the
    /// exact-model ML refinement, with the azimuth-ray fallback),
    /// `pipeline` (the paper's pipeline only) or `ml` (the azimuth-ray
    /// start, then the ML refinement).
    #[serde(with = "words")]
    #[cfg_attr(feature = "cli", arg(long, value_parser = words::parser::<Estimator>(),
        default_value = LocateSettings::DEFAULT.estimator.word()))]
    pub estimator: Estimator,
    /// Form of the DOA equation in the pipeline: `robust` (sin/cos, no
    /// singularity) or `tan` (the paper's eq. 6, singular at ±π/2).
    #[serde(with = "words")]
    #[cfg_attr(feature = "cli", arg(long, value_parser = words::parser::<DoaForm>(),
        default_value = LocateSettings::DEFAULT.doa_form.word()))]
    pub doa_form: DoaForm,
    /// Weighting of the pipeline's CTLS cost: `ml` (W = Q, maximum
    /// likelihood) or `frobenius` (the paper's W = G⁻¹).
    #[serde(with = "words")]
    #[cfg_attr(feature = "cli", arg(long, value_parser = words::parser::<Weighting>(),
        default_value = LocateSettings::DEFAULT.weighting.word()))]
    pub weighting: Weighting,
    /// How the pipeline re-imposes R = ‖r‖: `dependent-ls` (the paper's
    /// dependent LS with the sign choice) or `eliminate-range`.
    #[serde(with = "words")]
    #[cfg_attr(feature = "cli", arg(long, value_parser = words::parser::<Refinement>(),
        default_value = LocateSettings::DEFAULT.refinement.word()))]
    pub refinement: Refinement,
    /// The paper as printed: tan form, Frobenius weighting, unweighted LS
    /// start, no ML refinement (overrides the three options above and the
    /// estimator).
    #[cfg_attr(feature = "cli", arg(long))]
    pub paper: bool,
    /// Fall back to the azimuth-ray start when the pipeline fails
    /// (`--no-fallback` turns it off).
    #[cfg_attr(feature = "cli", arg(long = "no-fallback", action = clap::ArgAction::SetFalse))]
    pub fallback: bool,
    /// Answer for a target whose mirror image fits almost as well (the
    /// better image, `ambiguous` and `alternative` in the output) instead
    /// of exit 2.
    #[cfg_attr(feature = "cli", arg(long))]
    pub allow_ambiguous: bool,
    /// Loss on the whitened residuals in the ML refinement: `linear`,
    /// `huber` or `cauchy` (robust ones for multipath ghosts).
    #[serde(with = "words")]
    #[cfg_attr(feature = "cli", arg(long, value_parser = words::parser::<LossKind>(),
        default_value = LocateSettings::DEFAULT.loss.word()))]
    pub loss: LossKind,
    /// Scale of a robust loss, in σ (default 1.5 for Huber, 2.4 for
    /// Cauchy).
    #[cfg_attr(feature = "cli", arg(long, value_parser = words::positive, allow_negative_numbers = true))]
    pub loss_scale: Option<f64>,
    /// Add each target's whitened residuals to the output.
    #[cfg_attr(feature = "cli", arg(long))]
    pub residuals: bool,
}

impl LocateSettings {
    /// The defaults, which every surface shares.
    pub const DEFAULT: Self = Self {
        estimator: Estimator::Default,
        doa_form: DoaForm::Robust,
        weighting: Weighting::MaximumLikelihood,
        refinement: Refinement::DependentLs,
        paper: false,
        fallback: true,
        allow_ambiguous: false,
        loss: LossKind::Linear,
        loss_scale: None,
        residuals: false,
    };
}

impl Default for LocateSettings {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// One solved case.
#[derive(Debug, Clone, PartialEq)]
pub struct Located {
    /// The document `locate` writes.
    pub result: ResultJson,
    /// `diagnostics.converged`: `false` makes the command line exit 1.
    pub converged: bool,
}

/// Validated [`LocateSettings`], ready to solve many cases.
#[derive(Debug, Clone)]
pub struct Locator {
    options: LocateOptions,
    residuals: bool,
}

impl Locator {
    /// Checks `settings` (a scale without a robust loss, a scale that is
    /// not a positive number).
    pub fn new(settings: &LocateSettings) -> Result<Self, CommandError> {
        let loss = match (settings.loss, settings.loss_scale) {
            (LossKind::Linear, None) => Loss::Linear,
            (LossKind::Linear, Some(_)) => {
                return Err(CommandError::invalid(
                    "--loss-scale: needs --loss huber or cauchy",
                ));
            }
            (LossKind::Huber, k) => Loss::Huber(k.unwrap_or(1.5)),
            (LossKind::Cauchy, k) => Loss::Cauchy(k.unwrap_or(2.4)),
        };
        if let Loss::Huber(k) | Loss::Cauchy(k) = loss
            && !(k.is_finite() && k > 0.0)
        {
            return Err(CommandError::invalid(format!(
                "--loss-scale: must be a positive number, got {k}"
            )));
        }
        let pipeline = if settings.paper {
            PipelineOptions::paper()
        } else {
            PipelineOptions {
                doa_form: settings.doa_form,
                weighting: settings.weighting,
                refinement: settings.refinement,
                ..Default::default()
            }
        };
        let options = LocateOptions {
            estimator: if settings.paper {
                Estimator::Pipeline
            } else {
                settings.estimator
            },
            pipeline,
            fallback: settings.fallback,
            allow_ambiguous: settings.allow_ambiguous,
            loss,
            ..Default::default()
        };
        if options.estimator == Estimator::Pipeline && !loss.is_linear() {
            return Err(CommandError::invalid(
                "--loss: the paper's pipeline minimises the squared cost; a robust loss needs --estimator \
                 default or ml",
            ));
        }
        options.validate()?;
        Ok(Self {
            options,
            residuals: settings.residuals,
        })
    }

    /// The options of the estimator these settings select.
    pub fn options(&self) -> &LocateOptions {
        &self.options
    }

    /// Solves one case (`text` in the contract's input format); the
    /// solves of one thread may share `workspace`.
    pub fn locate(&self, text: &str, workspace: &mut Workspace) -> Result<Located, CommandError> {
        let parsed = io::parse(text)?;
        let mut est = locate_in(&parsed.case, &self.options, workspace)?;
        est.warnings.splice(0..0, parsed.warnings.iter().cloned());
        let result = io::result_json(
            &parsed.case,
            &parsed.ids,
            &est,
            &parsed.presentation,
            self.residuals,
        );
        let converged = result.diagnostics.converged;
        Ok(Located { result, converged })
    }
}
