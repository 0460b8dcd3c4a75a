//! `ctls-radar locate`: one case's text in, its result document out.

use super::CommandError;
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

/// Everything `locate` can be told besides the case: the command line's
/// options, one field each.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct LocateSettings {
    /// `--estimator`.
    pub estimator: Estimator,
    /// `--doa-form`.
    pub doa_form: DoaForm,
    /// `--weighting` of the pipeline's CTLS cost.
    pub weighting: Weighting,
    /// `--refinement`: how the pipeline re-imposes `R = ‖r‖`.
    pub refinement: Refinement,
    /// `--paper`: the paper as printed (overrides the three above and the
    /// estimator).
    pub paper: bool,
    /// The fallback start when the first start fails (off under
    /// `--no-fallback`).
    pub fallback: bool,
    /// `--allow-ambiguous`.
    pub allow_ambiguous: bool,
    /// `--loss`.
    pub loss: LossKind,
    /// `--loss-scale`, in σ (a robust loss's default when `None`).
    pub loss_scale: Option<f64>,
    /// `--residuals`.
    pub residuals: bool,
}

impl Default for LocateSettings {
    fn default() -> Self {
        Self {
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
        }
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
