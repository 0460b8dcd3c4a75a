//! Noise-free measurements: every estimator recovers positions and biases
//! to near machine precision, for every bias model and both DOA forms,
//! with targets in all four quadrants and at azimuth exactly 0, ±π/2 and π.

use ctls_core::Weighting;
use ctls_radar::{
    AngleBias, BiasModel, DoaForm, LocateOptions, PipelineOptions, Point, RadarError, RangeBias, Refinement,
    Scenario, State, locate, ml_refine, paper_pipeline,
};

fn all_models() -> Vec<BiasModel> {
    let mut v = Vec::new();
    for azimuth in [AngleBias::PerTarget, AngleBias::Common, AngleBias::None] {
        for range in [RangeBias::PerTransmitter, RangeBias::None] {
            v.push(BiasModel::new(azimuth, range));
        }
    }
    v
}

/// Eight targets: four quadrants, and exactly on the four half-axes (the
/// receiver sits away from the origin, so "exactly" is relative to it).
fn scenario(with_poles: bool) -> Scenario {
    let rx = Point::new(1500.0, -700.0, 0.0);
    let rel = [
        (21_000.0, 14_000.0),
        (-17_500.0, 12_500.0),
        (-15_000.0, -19_000.0),
        (16_000.0, -13_500.0),
        (24_000.0, 0.0),  // azimuth 0
        (-20_000.0, 0.0), // azimuth π
        (0.0, 22_000.0),  // azimuth π/2
        (0.0, -18_500.0), // azimuth −π/2
    ];
    let n = if with_poles { 8 } else { 6 };
    let tx = [
        (-18_516.9, 21_921.5),
        (13_846.5, -18_487.3),
        (-14_871.7, 29_207.6),
        (-11_755.2, 734.5),
        (9_104.4, 14_486.4),
        (-29_145.7, -16_166.0),
        (25_300.0, 4_100.0),
    ];
    let truth = State {
        positions: rel[..n]
            .iter()
            .map(|&(x, y)| Point::new(x, y, 0.0) + rx)
            .collect(),
        azimuth_bias: [0.04, -0.03, 0.02, 0.025, -0.01, 0.015, 0.03, -0.02][..n].to_vec(),
        elevation_bias: vec![0.0; n],
        range_bias: [3000.0, 1000.0, 5000.0, -2000.0, 4000.0, 500.0, 2500.0]
            .into_iter()
            .map(Some)
            .collect(),
    };
    let mut sc = Scenario::planar(
        "quadrants".into(),
        rx,
        tx.iter().map(|&(x, y)| Point::new(x, y, 0.0) + rx).collect(),
        truth,
        (0.02, 0.03),
        BiasModel::PAPER,
    );
    sc.speed_of_light = 3e8;
    sc.monte_carlo_runs = 1;
    sc
}

/// Largest position error relative to the target's range, and largest
/// bias errors (range-bias error relative to the largest range sum).
fn errors(sc: &Scenario, est: &State) -> (f64, f64, f64) {
    let rx = sc.receiver;
    let pos = est
        .positions
        .iter()
        .zip(&sc.truth.positions)
        .map(|(e, t)| (e - t).norm() / (t - rx).norm())
        .fold(0.0, f64::max);
    let az = (0..sc.truth.positions.len())
        .map(|p| (est.azimuth_bias[p] - sc.effective_truth().azimuth_bias[p]).abs())
        .fold(0.0, f64::max);
    let scale = 1e5;
    let rg = est
        .range_bias
        .iter()
        .zip(&sc.effective_truth().range_bias)
        .map(|(a, b)| (a.unwrap_or(0.0) - b.unwrap_or(0.0)).abs() / scale)
        .fold(0.0, f64::max);
    (pos, az, rg)
}

/// With exact equations (the robust DOA form, the exact model) noise-free
/// data are fitted exactly, and what is left is the stopping rule (a last
/// scaled step below ~1e-8 standard deviations, far below 1e-9 of the
/// range), rounding, and one deliberate offset: the dependent LS divides
/// by the coordinates (eq. 22) and keeps each at least 1e-9 of the range
/// from zero, so a target exactly on an axis (this scenario has four)
/// comes back 1e-9 of its range off it. Hence twice that. The tan form is a first-order expansion in the
/// azimuth bias, so its minimum is not the truth; the posterior iteration
/// corrects the data until the azimuth-bias correction is below
/// ε₄ = 1e-7 rad, which leaves an error up to ε₄ in angle, ε₄ of the range
/// in position.
const TOL_EXACT: f64 = 2e-9;
const TOL_TAN: f64 = 1e-7;

#[test]
fn every_estimator_recovers_noise_free_truth() {
    let mut worst = [(0.0f64, 0.0f64, 0.0f64); 2];
    let mut cases = 0;
    for model in all_models() {
        for form in [DoaForm::Robust, DoaForm::Tan] {
            for weighting in [Weighting::MaximumLikelihood, Weighting::Frobenius] {
                for refinement in [Refinement::DependentLs, Refinement::EliminateRange] {
                    // The tan form cannot represent targets due north/south.
                    let sc = scenario(form == DoaForm::Robust).with_bias_model(model);
                    let obs = sc.noise_free().expect("valid");
                    let options = {
                        let mut o = PipelineOptions::default();
                        o.doa_form = form;
                        o.weighting = weighting;
                        o.refinement = refinement;
                        o
                    };
                    let est = paper_pipeline(&obs, &options)
                        .unwrap_or_else(|e| panic!("{model:?} {form:?} {weighting:?} {refinement:?}: {e}"));
                    assert!(
                        est.report.converged,
                        "{model:?} {form:?} {weighting:?} {refinement:?}"
                    );
                    let e = errors(&sc, &est.state);
                    let (tol, k) = if form == DoaForm::Tan {
                        (TOL_TAN, 1)
                    } else {
                        (TOL_EXACT, 0)
                    };
                    assert!(
                        e.0 < tol && e.1 < tol && e.2 < tol,
                        "{model:?} {form:?} {weighting:?} {refinement:?}: {e:?}"
                    );
                    let w = &mut worst[k];
                    *w = (w.0.max(e.0), w.1.max(e.1), w.2.max(e.2));
                    cases += 1;
                }
            }
        }
        let sc = scenario(true).with_bias_model(model);
        let obs = sc.noise_free().expect("valid");
        for est in [
            locate(&obs, &LocateOptions::default()).expect("solvable"),
            ml_refine(&obs, &sc.truth, &Default::default()).expect("solvable"),
        ] {
            assert!(est.report.converged, "{model:?}");
            let e = errors(&sc, &est.state);
            assert!(
                e.0 < TOL_EXACT && e.1 < TOL_EXACT && e.2 < TOL_EXACT,
                "{model:?}: {e:?}"
            );
            let w = &mut worst[0];
            *w = (w.0.max(e.0), w.1.max(e.1), w.2.max(e.2));
            cases += 1;
        }
    }
    eprintln!(
        "noise-free recovery over {cases} estimator runs, worst errors (position of range, azimuth \
         bias rad, range bias × 100 km): exact equations {:.1e} {:.1e} {:.1e}, tan form {:.1e} {:.1e} \
         {:.1e}",
        worst[0].0, worst[0].1, worst[0].2, worst[1].0, worst[1].1, worst[1].2
    );
}

#[test]
fn tan_form_refuses_targets_due_north_or_south() {
    let options = {
        let mut o = PipelineOptions::default();
        o.doa_form = DoaForm::Tan;
        o
    };
    // Without azimuth bias the measured azimuths of targets 6 and 7 are
    // exactly ±π/2: the tan form cannot even be written down.
    let model = BiasModel::new(AngleBias::None, RangeBias::PerTransmitter);
    let obs = scenario(true).with_bias_model(model).noise_free().expect("valid");
    match paper_pipeline(&obs, &options) {
        Err(RadarError::TanSingularity { target, .. }) => assert_eq!(target, 6),
        other => panic!("expected a tan singularity, got {other:?}"),
    }
    // With biases the measured azimuths are 0.03 rad off the pole, where
    // tan's first-order expansion in the bias is worthless (sec²θ ≈ 1100):
    // the paper's method fails there, and must say so.
    let obs = scenario(true).noise_free().expect("valid");
    match paper_pipeline(&obs, &options) {
        Ok(est) => assert!(
            !est.report.converged,
            "a tan-form result near the pole claims convergence"
        ),
        Err(e) => eprintln!("tan form near the pole: {e}"),
    }
    // The robust form has no such trouble (the other test).
}

#[test]
fn azimuths_on_any_branch_give_the_same_answer() {
    let sc = scenario(true);
    let obs = sc.noise_free().expect("valid");
    let base = locate(&obs, &LocateOptions::default()).expect("solvable");
    let mut shifted_targets = obs.targets().to_vec();
    for (p, t) in shifted_targets.iter_mut().enumerate() {
        if let Some(a) = &mut t.sightings[0].azimuth {
            a.value += std::f64::consts::TAU * (p as f64 - 3.0);
        }
    }
    let shifted = ctls_radar::Case::new(
        obs.dimension(),
        obs.receivers().to_vec(),
        obs.transmitters().to_vec(),
        shifted_targets,
        obs.biases(),
    )
    .expect("valid");
    let est = locate(&shifted, &LocateOptions::default()).expect("solvable");
    for (a, b) in est.state.positions.iter().zip(&base.state.positions) {
        assert!((a - b).norm() < 1e-6);
    }
}
