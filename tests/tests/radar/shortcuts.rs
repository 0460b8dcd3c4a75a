//! The work the default estimator skips must not change its answer: the
//! second posterior pass that an equivariant pipeline provably repeats,
//! and the last CTLS iterations that the ML refinement redoes.

use ctls_radar::{
    AngleBias, BiasModel, LocateOptions, PipelineOptions, RangeBias, Scenario, Stage, locate, paper_pipeline,
};

/// The largest distance between the two estimates' positions, in standard
/// deviations of `reference`'s.
fn largest_move(estimate: &ctls_radar::Estimate, reference: &ctls_radar::Estimate) -> f64 {
    let cov = reference.covariance.as_ref().expect("identifiable");
    estimate
        .state
        .positions
        .iter()
        .zip(&reference.state.positions)
        .enumerate()
        .map(|(p, (a, b))| (a - b).norm() / cov.position_rms(p))
        .fold(0.0, f64::max)
}

/// The paper's scenario with range-sum noise `sigma` (m).
fn paper_at(sigma: f64) -> Scenario {
    Scenario::paper().with_noise(0.02, sigma)
}

/// Paper noise and 10⁴ times it (σ_u = 300 m), every bias model with
/// biases to estimate.
fn cases() -> Vec<ctls_radar::Case> {
    let mut out = Vec::new();
    for sigma in [0.03, 300.0] {
        for azimuth in [AngleBias::PerTarget, AngleBias::Common] {
            let sc = paper_at(sigma).with_bias_model(BiasModel::new(azimuth, RangeBias::PerTransmitter));
            out.extend((1..=10).map(|seed| sc.observe(seed).expect("valid scenario")));
        }
    }
    out
}

#[test]
fn verifying_pass_returns_rounding_corrections() {
    let verify = {
        let mut o = PipelineOptions::default();
        o.skip_idempotent_passes = false;
        o
    };
    let mut skipped = 0;
    for (k, obs) in cases().iter().enumerate() {
        let short = paper_pipeline(obs, &PipelineOptions::default()).expect("solvable");
        let full = paper_pipeline(obs, &verify).expect("solvable");
        assert!(short.report.converged && full.report.converged, "case {k}");
        // The theorem: after a pass that reached the CTLS minimum, the next
        // pass changes nothing but rounding, so it ends the iteration.
        assert_eq!(full.report.passes, 2, "case {k}");
        let ctls_iterations: usize = full
            .report
            .stages
            .iter()
            .filter(|s| s.stage == Stage::Ctls && s.pass == 1)
            .map(|s| s.report.iterations)
            .sum();
        assert_eq!(ctls_iterations, 0, "case {k}: the warm start is the new minimum");
        // Passes ending by the step or cost rule are not certified minima
        // and get their verifying pass.
        let certified = short
            .report
            .stages
            .iter()
            .find(|s| s.stage == Stage::Ctls)
            .is_some_and(|s| s.report.termination == ctls_core::Termination::GradientTolerance);
        assert_eq!(short.report.passes, if certified { 1 } else { 2 }, "case {k}");
        skipped += usize::from(certified);
        for (a, b) in short.state.positions.iter().zip(&full.state.positions) {
            // Rounding in coordinates of ~2e4 m.
            assert!((a - b).norm() <= 1e-9 * b.norm(), "case {k}: {a} vs {b}");
        }
        for (a, b) in short.state.range_bias.iter().zip(&full.state.range_bias) {
            let (a, b) = (a.unwrap_or(0.0), b.unwrap_or(0.0));
            assert!((a - b).abs() <= 1e-8, "case {k}: range bias {a} vs {b}");
        }
        for (a, b) in short.state.azimuth_bias.iter().zip(&full.state.azimuth_bias) {
            assert!((a - b).abs() <= 1e-12, "case {k}: azimuth bias {a} vs {b}");
        }
    }
    assert!(skipped > 0, "no pass was skipped");
}

/// At σ_u = 3 km (σ_τ = 10⁴ ns) the first CTLS solve of many draws stops
/// short of a certified minimum: on the cost or step tolerance after a
/// crawl of 15–100 iterations, or at the iteration limit (which of these
/// depends on rounding along such a crawl). The equivariance argument then
/// does not apply: after a converged but uncertified pass the next pass
/// must run and carry on from it, exactly as with the shortcut off; a pass
/// at the iteration limit ends the pipeline as not converged.
#[test]
fn a_stalled_pass_is_followed_by_another() {
    let sc = paper_at(2997.9);
    let verify = {
        let mut o = PipelineOptions::default();
        o.skip_idempotent_passes = false;
        o
    };
    let (mut stalled, mut limited) = (0, 0);
    for seed in 140..200 {
        let obs = sc.observe(seed).expect("valid scenario");
        let short = paper_pipeline(&obs, &PipelineOptions::default()).expect("solvable");
        let first = short
            .report
            .stages
            .iter()
            .find(|s| s.stage == Stage::Ctls)
            .expect("a CTLS stage");
        match first.report.termination {
            ctls_core::Termination::GradientTolerance | ctls_core::Termination::LinearSolve => continue,
            ctls_core::Termination::MaxIterations => {
                limited += 1;
                assert!(!short.report.converged && short.report.passes == 1, "seed {seed}");
                continue;
            }
            _ => stalled += 1,
        }
        let full = paper_pipeline(&obs, &verify).expect("solvable");
        assert!(
            short.report.passes >= 2,
            "seed {seed}: {} passes",
            short.report.passes
        );
        assert!(short.report.passes <= full.report.passes, "seed {seed}");
        for (a, b) in short.state.positions.iter().zip(&full.state.positions) {
            assert!((a - b).norm() <= 1e-9 * b.norm(), "seed {seed}: {a} vs {b}");
        }
    }
    // 60 draws: 28 stalled and 6 at the limit when this was written; the
    // bound only guards against the draws no longer exercising the rule.
    assert!(
        stalled >= 20 && limited >= 1,
        "{stalled} stalled, {limited} at the limit"
    );
}

#[test]
fn the_tan_form_still_iterates() {
    let tan = {
        let mut o = PipelineOptions::default();
        o.doa_form = ctls_radar::DoaForm::Tan;
        o
    };
    let obs = Scenario::paper().observe(3).expect("valid scenario");
    let est = paper_pipeline(&obs, &tan).expect("solvable");
    assert!(est.report.converged);
    // First order in Δθ: the correction changes the equations.
    assert!(est.report.passes >= 3, "passes {}", est.report.passes);
}

#[test]
fn handoff_tolerance_moves_the_estimate_by_a_negligible_fraction_of_its_spread() {
    let tight = {
        let mut o = LocateOptions::default();
        o.handoff_tolerance = None;
        o
    };
    let mut saved = 0i64;
    for (k, obs) in cases().iter().enumerate() {
        let fast = locate(obs, &LocateOptions::default()).expect("solvable");
        let slow = locate(obs, &tight).expect("solvable");
        assert!(fast.report.converged && slow.report.converged, "case {k}");
        saved += slow.report.iterations as i64 - fast.report.iterations as i64;
        // Both are ML minima to the ML's own tolerance (a last step of
        // ~1e-8 σ); 1e-6 σ leaves room for the path taken (measured
        // ≤ 3.7e-8 σ).
        let moved = largest_move(&fast, &slow);
        assert!(moved <= 1e-6, "case {k}: moved {moved:.3e} σ");
    }
    assert!(saved > 0, "the looser hand-off saved no iteration");
}

/// At σ_u = 3 km the CTLS step crawls; handing over early lets the ML
/// refinement finish in far fewer iterations, at the same minima.
#[test]
fn handoff_at_high_noise_saves_most_iterations() {
    let sc = paper_at(2997.9);
    let tight = {
        let mut o = LocateOptions::default();
        o.handoff_tolerance = None;
        o
    };
    let (mut fast_iterations, mut slow_iterations) = (0, 0);
    for seed in 1..=20 {
        let obs = sc.observe(seed).expect("valid scenario");
        let fast = locate(&obs, &LocateOptions::default()).expect("solvable");
        let slow = locate(&obs, &tight).expect("solvable");
        assert!(fast.report.converged && slow.report.converged, "seed {seed}");
        fast_iterations += fast.report.iterations;
        slow_iterations += slow.report.iterations;
        // The same ML minimum, reached along other paths: the ML's own
        // tolerance (a last step of ~1e-8 σ) and the path (measured
        // ≤ 2.0e-7 σ over these draws).
        let moved = largest_move(&fast, &slow);
        assert!(moved <= 1e-6, "seed {seed}: moved {moved:.3e} σ");
    }
    // Measured: 219 against 1269 iterations over these 20 draws.
    assert!(
        2 * fast_iterations < slow_iterations,
        "iterations with the hand-off {fast_iterations}, without {slow_iterations}"
    );
}

/// From P ≈ 1000 targets on the LS start already meets the hand-off rule
/// (relative to `√f`): the CTLS step takes no iteration, and the ML
/// refinement must still land on the minimum it reaches after a converged
/// CTLS step.
#[test]
fn handoff_on_many_targets_keeps_the_estimate() {
    let tight = {
        let mut o = LocateOptions::default();
        o.handoff_tolerance = None;
        o
    };
    for (sigma, seed) in [(0.03, 1), (300.0, 3)] {
        let config = ctls_radar::RandomScenario {
            targets: 1000,
            azimuth_std: 0.02,
            range_std: sigma,
            ..Default::default()
        };
        let obs = Scenario::random(&config, seed)
            .and_then(|s| s.observe(seed))
            .expect("valid scenario");
        let fast = locate(&obs, &LocateOptions::default()).expect("solvable");
        let slow = locate(&obs, &tight).expect("solvable");
        assert!(fast.report.converged && slow.report.converged);
        let ctls = |e: &ctls_radar::Estimate| -> usize {
            e.report
                .stages
                .iter()
                .filter(|s| s.stage == Stage::Ctls)
                .map(|s| s.report.iterations)
                .sum()
        };
        assert_eq!(ctls(&fast), 0, "σ_u {sigma}: the LS start meets the hand-off");
        assert!(ctls(&slow) >= 4, "σ_u {sigma}: the converged CTLS step iterates");
        // Measured ≤ 6.1e-7 σ over 15 such solves (this pair: 5e-10 and
        // 6.1e-7); the ML refinement's own tolerance is ~1e-8 σ per step,
        // and the two take different paths.
        let moved = largest_move(&fast, &slow);
        assert!(moved <= 2e-6, "σ_u {sigma}: moved {moved:.3e} σ");
    }
}
