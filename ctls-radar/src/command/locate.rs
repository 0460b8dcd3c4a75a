//! `ctls-radar locate`: one case's text in, its result document out.

use serde::Serialize;

use super::CommandError;
use crate::ctls_core::{Weighting, Workspace};
use crate::json::{self, ParsedCase};
use crate::{
    DetectionOptions, Detections, Dimension, DoaForm, LocateOptions, Loss, PipelineOptions, Refinement,
    locate_detections, locate_in,
};

/// Which estimator `locate` runs (`--estimator`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Estimator {
    /// The paper's pipeline, then the exact-model ML refinement (with the
    /// azimuth-ray fallback).
    #[default]
    Default,
    /// The paper's pipeline only (posterior CTLS + dependent LS).
    Pipeline,
    /// The azimuth-ray start, then the ML refinement.
    Ml,
}

/// The loss on the whitened residuals of the ML refinement (`--loss`).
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
    /// The azimuth-ray fallback when the pipeline fails (off under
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

/// A result of either kind of case, as written.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum LocateResult {
    /// A version-1 case solved by the paper's pipeline.
    Planar(json::ResultJson),
    /// A case of version 2 (or one asked for residuals or a robust loss).
    Detections(json::DetectionsResultJson),
}

/// One solved case.
#[derive(Debug, Clone, PartialEq)]
pub struct Located {
    /// The document `locate` writes.
    pub result: LocateResult,
    /// `diagnostics.converged`: `false` makes the command line exit 1.
    pub converged: bool,
}

/// Validated [`LocateSettings`], ready to solve many cases.
#[derive(Debug, Clone)]
pub struct Locator {
    options: LocateOptions,
    loss: Loss,
    residuals: bool,
    estimator: &'static str,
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
                "--loss-scale: must be a positive number of σ, got {k}"
            )));
        }
        Ok(Self {
            options: locate_options(settings),
            loss,
            residuals: settings.residuals,
            estimator: match (settings.paper, settings.estimator) {
                (true, _) => "paper",
                (false, Estimator::Default) => "pipeline+ml",
                (false, Estimator::Pipeline) => "pipeline",
                (false, Estimator::Ml) => "ml",
            },
        })
    }

    /// The options of the planar estimator these settings select.
    pub fn options(&self) -> &LocateOptions {
        &self.options
    }

    /// The estimator's name, as `diagnostics.estimator` writes it for a
    /// planar case.
    pub fn estimator(&self) -> &'static str {
        self.estimator
    }

    /// Solves one case (`text` in the contract's input format); the
    /// solves of one thread may share `workspace`.
    pub fn locate(&self, text: &str, workspace: &mut Workspace) -> Result<Located, CommandError> {
        let options = &self.options;
        let (case, ids, presentation) = json::parse_presented(text)?;
        // A robust loss and the residuals are the detections estimator's.
        let case = match case {
            ParsedCase::Planar(obs) if !self.loss.is_linear() || self.residuals => {
                ParsedCase::Detections(Detections::from_observations(&obs))
            }
            other => other,
        };
        let result = match case {
            ParsedCase::Planar(obs) => {
                let est = locate_in(&obs, options, workspace)?;
                LocateResult::Planar(json::result_json(&obs, &ids, &est, self.estimator))
            }
            ParsedCase::Detections(case) => {
                if options.use_pipeline && !options.ml_refinement {
                    return Err(CommandError::invalid(format!(
                        "the paper's pipeline needs a 2D case with every azimuth and range sum present and one \
                         noise level per kind; this case has {}: use --estimator default or ml",
                        version_2_features(&case)
                    )));
                }
                let o = DetectionOptions {
                    solver: options.pipeline.solver.clone(),
                    allow_ambiguous: options.allow_ambiguous,
                    loss: self.loss,
                    ..Default::default()
                };
                let est = locate_detections(&case, &o)?;
                LocateResult::Detections(json::detections_result_json_in(
                    &case,
                    &ids,
                    &est,
                    "ml",
                    &presentation,
                    self.residuals,
                ))
            }
        };
        let converged = match &result {
            LocateResult::Planar(r) => r.diagnostics.converged,
            LocateResult::Detections(r) => r.diagnostics.converged,
        };
        Ok(Located { result, converged })
    }
}

fn locate_options(settings: &LocateSettings) -> LocateOptions {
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
    let (use_pipeline, ml_refinement) = match (settings.estimator, settings.paper) {
        (_, true) | (Estimator::Pipeline, _) => (true, false),
        (Estimator::Default, false) => (true, true),
        (Estimator::Ml, false) => (false, true),
    };
    LocateOptions {
        pipeline,
        use_pipeline,
        ml_refinement,
        fallback: settings.fallback,
        allow_ambiguous: settings.allow_ambiguous,
        ..Default::default()
    }
}

/// What a detections case has that the paper's pipeline cannot take.
fn version_2_features(case: &Detections) -> String {
    let mut v = Vec::new();
    if case.dimension() == Dimension::Three {
        v.push("3D positions");
    }
    let ts = case.targets();
    if ts.iter().any(|t| t.azimuth.is_none()) {
        v.push("targets without azimuth");
    }
    if ts.iter().any(|t| t.bistatic_range.iter().any(Option::is_none)) {
        v.push("missing range sums");
    }
    if ts.iter().any(|t| t.elevation.is_some() || t.altitude.is_some()) {
        v.push("elevations or altitudes");
    }
    if v.is_empty() {
        v.push("per-measurement noise");
    }
    v.join(", ")
}
