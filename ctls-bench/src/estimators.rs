//! The estimators the study compares, by name.

use ctls_core::{Curvature, LinearWeights, SolverOptions, Weighting};
use ctls_radar::baselines::{dependent_posterior_ils, ignore_biases, two_step_wls};
use ctls_radar::{
    Case, DoaForm, Estimate, InitialGuess, LocateOptions, PipelineOptions, Refinement, Result, ctls_step,
    dependent_ls, initial_guess, locate, ls_start, paper_pipeline,
};

/// A named estimator.
#[derive(Debug, Clone, Copy)]
pub struct Estimator {
    /// Short key (CSV column, file names).
    pub key: &'static str,
    /// Legend label.
    pub label: &'static str,
    /// Runs it.
    pub run: fn(&Case) -> Result<Estimate>,
}

fn pipeline(form: DoaForm, weighting: Weighting) -> PipelineOptions {
    {
        let mut o = PipelineOptions::default();
        o.doa_form = form;
        o.weighting = weighting;
        o
    }
}

/// Every estimator of the study, the proposed ones first.
pub fn all() -> Vec<Estimator> {
    vec![
        Estimator {
            key: "proposed_robust_ml",
            label: "proposed: robust DOA, ML weighting",
            run: |o| paper_pipeline(o, &pipeline(DoaForm::Robust, Weighting::MaximumLikelihood)),
        },
        Estimator {
            key: "proposed_tan_ml",
            label: "proposed: tan DOA, ML weighting",
            run: |o| paper_pipeline(o, &pipeline(DoaForm::Tan, Weighting::MaximumLikelihood)),
        },
        Estimator {
            key: "proposed_robust_frobenius",
            label: "proposed: robust DOA, Frobenius weighting",
            run: |o| paper_pipeline(o, &pipeline(DoaForm::Robust, Weighting::Frobenius)),
        },
        Estimator {
            key: "paper_as_printed",
            label: "paper as printed: tan DOA, Frobenius, unweighted LS start",
            run: |o| paper_pipeline(o, &PipelineOptions::paper()),
        },
        Estimator {
            key: "proposed_eliminate_range",
            label: "proposed with R eliminated instead of dependent LS",
            run: |o| {
                paper_pipeline(o, &{
                    let mut o = PipelineOptions::default();
                    o.refinement = Refinement::EliminateRange;
                    o
                })
            },
        },
        Estimator {
            key: "ml_refined",
            label: "proposed + exact-model ML refinement (default)",
            run: |o| locate(o, &LocateOptions::default()),
        },
        Estimator {
            key: "ignore_biases",
            label: "without bias correction",
            run: |o| ignore_biases(o, &LocateOptions::default()),
        },
        Estimator {
            key: "two_step_wls",
            label: "two-step WLS (Wang & Ho style)",
            // The Newton solves' budget (SolverOptions::max_iterations).
            run: |o| two_step_wls(o, SolverOptions::default().max_iterations),
        },
        Estimator {
            key: "dp_ils",
            label: "dependent posterior ILS (Yi et al. style)",
            run: |o| dependent_posterior_ils(o, &PipelineOptions::default()),
        },
    ]
}

/// One pass of the pseudo-linear pipeline from the azimuth-ray guess: the
/// LS start and the CTLS step.
fn ctls_pass(o: &Case, curvature: Curvature) -> Result<ctls_radar::CtlsEstimate> {
    let guess = initial_guess(o, InitialGuess::AzimuthRay)?;
    let ml = Weighting::MaximumLikelihood;
    let start = ls_start(o, DoaForm::Robust, ml, LinearWeights::Ctls(ml), &guess)?;
    let mut solver = SolverOptions::default();
    solver.curvature = curvature;
    solver.gradient_tolerance = PipelineOptions::default().solver.gradient_tolerance;
    ctls_step(o, &start, &solver)
}

/// The ablations of the paper's algorithm: its step 3 (the dependent LS)
/// and the curvature of its Newton step, each from the same starts.
pub fn ablations() -> Vec<Estimator> {
    vec![
        Estimator {
            key: "ctls_only",
            label: "one pass: LS start + CTLS (R free, no dependent LS)",
            run: |o| Ok(ctls_pass(o, Curvature::Newton)?.to_estimate(o)),
        },
        Estimator {
            key: "ctls_dls",
            label: "one pass: LS start + CTLS + dependent LS",
            run: |o| dependent_ls(o, &ctls_pass(o, Curvature::Newton)?),
        },
        Estimator {
            key: "proposed_robust_ml",
            label: "proposed: robust DOA, ML weighting (Newton)",
            run: |o| paper_pipeline(o, &pipeline(DoaForm::Robust, Weighting::MaximumLikelihood)),
        },
        Estimator {
            key: "proposed_gauss_newton",
            label: "proposed: robust DOA, ML weighting, Gauss–Newton",
            run: |o| {
                let mut options = pipeline(DoaForm::Robust, Weighting::MaximumLikelihood);
                options.solver.curvature = Curvature::GaussNewton;
                paper_pipeline(o, &options)
            },
        },
    ]
}

/// The subset of [`all`] with the given keys, in that order.
pub fn by_keys(keys: &[&str]) -> Vec<Estimator> {
    let all = all();
    keys.iter()
        .filter_map(|k| all.iter().find(|e| e.key == *k).copied())
        .collect()
}
