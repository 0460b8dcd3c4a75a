//! The work the default estimator skips must not change its answer: the
//! second posterior pass that an equivariant pipeline provably repeats,
//! and the last CTLS iterations that the ML refinement redoes.

use ctls_radar::{
    AzimuthBias, BiasModel, LocateOptions, NoiseLevels, PipelineOptions, RangeBias, Scenario, Stage, locate,
    paper_pipeline,
};

/// Paper noise and 10⁴ times it (σ_u = 300 m), every bias model with
/// biases to estimate.
fn cases() -> Vec<ctls_radar::Observations> {
    let paper = Scenario::paper();
    let mut out = Vec::new();
    for sigma in [0.03, 300.0] {
        for azimuth in [AzimuthBias::PerTarget, AzimuthBias::Common] {
            let sc = paper
                .with_noise(NoiseLevels {
                    azimuth_std: 0.02,
                    bistatic_range_std: sigma,
                })
                .with_bias_model(BiasModel {
                    azimuth,
                    range: RangeBias::PerTransmitter,
                });
            out.extend((1..=10).map(|seed| sc.observe(seed).expect("valid scenario")));
        }
    }
    out
}

#[test]
fn verifying_pass_returns_rounding_corrections() {
    let verify = PipelineOptions {
        skip_idempotent_passes: false,
        ..PipelineOptions::default()
    };
    for (k, obs) in cases().iter().enumerate() {
        let short = paper_pipeline(obs, &PipelineOptions::default()).expect("solvable");
        let full = paper_pipeline(obs, &verify).expect("solvable");
        assert!(short.report.converged && full.report.converged, "case {k}");
        assert_eq!(short.report.passes, 1, "case {k}");
        // The theorem: the second pass changes nothing but rounding. It
        // is the only pass that could, so one more would be a bug.
        assert_eq!(full.report.passes, 2, "case {k}");
        let ctls_iterations: usize = full
            .report
            .stages
            .iter()
            .filter(|s| s.stage == Stage::Ctls && s.pass == 1)
            .map(|s| s.report.iterations)
            .sum();
        assert_eq!(ctls_iterations, 0, "case {k}: the warm start is the new minimum");
        for (a, b) in short.state.positions.iter().zip(&full.state.positions) {
            // Rounding in coordinates of ~2e4 m.
            assert!((a - b).norm() <= 1e-9 * b.norm(), "case {k}: {a} vs {b}");
        }
        for (a, b) in short.state.range_bias.iter().zip(&full.state.range_bias) {
            assert!((a - b).abs() <= 1e-8, "case {k}: range bias {a} vs {b}");
        }
        for (a, b) in short.state.azimuth_bias.iter().zip(&full.state.azimuth_bias) {
            assert!((a - b).abs() <= 1e-12, "case {k}: azimuth bias {a} vs {b}");
        }
    }
}

#[test]
fn the_tan_form_still_iterates() {
    let tan = PipelineOptions {
        doa_form: ctls_radar::DoaForm::Tan,
        ..PipelineOptions::default()
    };
    let obs = Scenario::paper().observe(3).expect("valid scenario");
    let est = paper_pipeline(&obs, &tan).expect("solvable");
    assert!(est.report.converged);
    // First order in Δθ: the correction changes the equations.
    assert!(est.report.passes >= 3, "passes {}", est.report.passes);
}

#[test]
fn handoff_tolerance_moves_the_estimate_by_a_negligible_fraction_of_its_spread() {
    let tight = LocateOptions {
        handoff_tolerance: None,
        ..LocateOptions::default()
    };
    let mut saved = 0i64;
    for (k, obs) in cases().iter().enumerate() {
        let fast = locate(obs, &LocateOptions::default()).expect("solvable");
        let slow = locate(obs, &tight).expect("solvable");
        assert!(fast.report.converged && slow.report.converged, "case {k}");
        saved += slow.report.iterations as i64 - fast.report.iterations as i64;
        let cov = slow.covariance.as_ref().expect("identifiable");
        for (p, (a, b)) in fast.state.positions.iter().zip(&slow.state.positions).enumerate() {
            // Both are ML minima to the ML's own tolerance (a last step of
            // ~1e-8 σ); 1e-6 σ leaves room for the path taken.
            assert!(
                (a - b).norm() <= 1e-6 * cov.position_rms(p),
                "case {k} target {p}: moved {:.3e} m, σ = {:.3e} m",
                (a - b).norm(),
                cov.position_rms(p)
            );
        }
    }
    assert!(saved > 0, "the looser hand-off saved no iteration");
}
