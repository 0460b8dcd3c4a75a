//! Property-based fuzzing of random and degenerate geometries and
//! measurements: whatever the input, every estimator returns a finite
//! result or a typed error — never a panic, never a NaN.

use ctls_core::Weighting;
use ctls_radar::{
    AngleBias, BiasModel, Case, CtlsEstimate, DoaForm, Estimate, InitialGuess, LocateOptions,
    PipelineOptions, Point, RadarError, RandomScenario, RangeBias, Refinement, Scenario, State,
    cramer_rao_bound, exact_cost, initial_guess, locate, ml_refine, paper_pipeline,
};
use proptest::prelude::*;

fn coordinate() -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => -40_000.0f64..40_000.0,
        1 => Just(0.0),
        1 => -1e-6f64..1e-6,
        1 => prop_oneof![Just(1e9), Just(-1e9), Just(3.0e4)],
    ]
}

fn point() -> impl Strategy<Value = Point> {
    (coordinate(), coordinate()).prop_map(|(x, y)| Point::new(x, y, 0.0))
}

#[derive(Debug, Clone)]
enum Layout {
    Random,
    /// Every transmitter on one line through the receiver.
    Collinear,
    /// Transmitters stacked on one site (and one on the receiver).
    Stacked,
}

fn bias_model() -> impl Strategy<Value = BiasModel> {
    (
        prop_oneof![
            Just(AngleBias::PerTarget),
            Just(AngleBias::Common),
            Just(AngleBias::None)
        ],
        prop_oneof![Just(RangeBias::PerTransmitter), Just(RangeBias::None)],
    )
        .prop_map(|(azimuth, range)| BiasModel::new(azimuth, range))
}

prop_compose! {
    fn case()(m in 1usize..6, p in 1usize..5, rx in point(), layout in prop_oneof![
                  4 => Just(Layout::Random), 1 => Just(Layout::Collinear), 1 => Just(Layout::Stacked)],
              tx in proptest::collection::vec(point(), 6), targets in proptest::collection::vec(point(), 5),
              noise_exp in (-9.0f64..3.0, -4.0f64..4.0), junk in any::<bool>(), junk_values in proptest::collection::vec(
                  prop_oneof![-1e6f64..1e6, Just(0.0), Just(-5.0), Just(1e15)], 30),
              model in bias_model(), az_bias in -0.1f64..0.1, rg_bias in -3000.0f64..3000.0)
        -> (Case, State)
    {
        let transmitters: Vec<Point> = match layout {
            Layout::Random => tx[..m].to_vec(),
            Layout::Collinear => (0..m).map(|i| rx + (tx[0] - rx) * (0.3 + i as f64)).collect(),
            Layout::Stacked => (0..m).map(|i| if i == 0 { rx } else { tx[0] }).collect(),
        };
        let np = p;
        let truth = State {
            positions: targets[..p].to_vec(),
            azimuth_bias: vec![if model.azimuth == AngleBias::None { 0.0 } else { az_bias }; np],
            elevation_bias: vec![0.0; np],
            range_bias: vec![Some(if model.range == RangeBias::None { 0.0 } else { rg_bias }); m],
        };
        let noise = (10f64.powf(noise_exp.0 / 3.0), 10f64.powf(noise_exp.1));
        let planar = |v: &Point| [v.x, v.y];
        let bistatic = |r: &Point, q: &Point| (r - q).norm() + (r - rx).norm();
        let (azimuths, ranges): (Vec<f64>, Vec<Vec<f64>>) = (0..p)
            .map(|i| {
                let r = truth.positions[i];
                if junk {
                    (junk_values[i * 6], (0..m).map(|j| junk_values[i * 6 + j + 1]).collect())
                } else {
                    let d = r - rx;
                    (
                        d.y.atan2(d.x) + truth.azimuth_bias[i],
                        (0..m).map(|j| bistatic(&r, &transmitters[j]) + truth.range_bias_of(j)).collect(),
                    )
                }
            })
            .unzip();
        let tx: Vec<[f64; 2]> = transmitters.iter().map(planar).collect();
        let case = Case::planar(planar(&rx), &tx, &azimuths, &ranges, noise, model)
            .expect("finite, positive input is valid");
        (case, truth)
    }
}

fn assert_finite(est: &Estimate) {
    assert!(est.state.is_finite(), "non-finite state {:?}", est.state);
    assert!(est.report.cost.is_finite(), "non-finite cost");
    if let Ok(c) = &est.covariance {
        for p in 0..est.state.positions.len() {
            let m = c.position(p);
            assert!(m.iter().all(|v| !v.is_nan()), "NaN covariance for target {p}");
        }
    }
}

proptest! {
    #![proptest_config(ctls_tests::proptest_config(192))]

    #[test]
    fn estimators_never_panic_or_return_nan((obs, truth) in case()) {
        if let Ok(est) = locate(&obs, &LocateOptions::default()) {
            assert_finite(&est);
        }
        for options in [
            PipelineOptions::default(),
            PipelineOptions::paper(),
            {
                let mut o = PipelineOptions::default();
                o.refinement = Refinement::EliminateRange;
                o.weighting = Weighting::Frobenius;
                o.doa_form = DoaForm::Robust;
                o.max_posterior_iterations = 3;
                o
            },
        ] {
            if let Ok(est) = paper_pipeline(&obs, &options) {
                assert_finite(&est);
            }
        }
        let guess = initial_guess(&obs, InitialGuess::AzimuthRay).expect("a regular case");
        prop_assert!(guess.is_finite());
        if let Ok(est) = ml_refine(&obs, &guess, &Default::default()) {
            prop_assert!(est.state.is_finite());
        }
        if let Ok(c) = cramer_rao_bound(&obs, &truth) {
            for p in 0..truth.positions.len() {
                prop_assert!(c.position(p).iter().all(|v| !v.is_nan()));
            }
        }
    }
}

#[test]
fn invalid_inputs_are_typed_errors_naming_the_field() {
    let tx = [[1e4, 0.0]; 3];
    let noise = (0.01, 1.0);
    let case = |tx: &[[f64; 2]], az: Vec<f64>, u: Vec<Vec<f64>>, noise: (f64, f64)| {
        Case::planar([0.0, 0.0], tx, &az, &u, noise, BiasModel::PAPER)
    };
    let cases: Vec<(Result<Case, ctls_radar::RadarError>, &str)> = vec![
        (
            case(&tx, vec![f64::NAN], vec![vec![1.0; 3]], noise),
            "targets[0].azimuth",
        ),
        (
            case(&tx, vec![0.1], vec![vec![1.0; 2]], noise),
            "targets[0].bistatic_range",
        ),
        (
            case(&tx, vec![0.1], vec![vec![1.0, f64::INFINITY, 1.0]], noise),
            "targets[0].bistatic_range[1]",
        ),
        (case(&tx, vec![], vec![], noise), "targets"),
        (case(&[], vec![0.1], vec![vec![]], noise), "transmitters"),
        (
            case(&tx, vec![0.1], vec![vec![1.0; 3]], (0.0, 1.0)),
            "targets[0].azimuth_std",
        ),
        (
            case(&tx, vec![0.1], vec![vec![1.0; 3]], (0.01, -1.0)),
            "targets[0].bistatic_range_std[0]",
        ),
    ];
    for (r, field) in cases {
        let e = r.expect_err("invalid");
        assert!(e.to_string().starts_with(field), "{e} should name {field}");
    }
}

#[test]
fn identifiability_is_checked_before_solving() {
    use ctls_radar::{RadarError, Scenario};
    let sc = Scenario::paper();
    // Every transmitter on the x axis through the receiver: with free
    // per-target azimuth biases, mirror images across it are
    // indistinguishable.
    let mut line = sc.clone();
    for (i, q) in line.transmitters.iter_mut().enumerate() {
        *q = Point::new(-25_000.0 + 5_000.0 * i as f64 + 100.0, 0.0, 0.0);
    }
    let obs = line.noise_free().expect("valid");
    assert!(matches!(
        locate(&obs, &LocateOptions::default()),
        Err(RadarError::DegenerateGeometry { .. })
    ));
    // Without azimuth bias the azimuths break the mirror symmetry: solvable.
    let none = BiasModel::new(AngleBias::None, RangeBias::PerTransmitter);
    let line_none = line.with_bias_model(none);
    let obs = line_none.noise_free().expect("valid");
    let est = locate(&obs, &LocateOptions::default()).expect("solvable");
    for (a, b) in est.state.positions.iter().zip(&line_none.truth.positions) {
        assert!((a - b).norm() < 1e-6 * b.norm(), "{a} vs {b}");
    }
    // Too few measurements: 2 transmitters, per-transmitter and per-target
    // biases — 3P measurements for 3P + 2 unknowns.
    let mut few = sc.clone();
    few.transmitters.truncate(2);
    few.truth.range_bias.truncate(2);
    few.range_std.truncate(2);
    few.missing.iter_mut().for_each(|m| m.truncate(2));
    let obs = few.noise_free().expect("valid");
    assert!(matches!(
        locate(&obs, &LocateOptions::default()),
        Err(RadarError::TooFewMeasurements { .. })
    ));
}

#[test]
fn what_the_exact_model_can_solve_is_solved() {
    use ctls_radar::Scenario;
    // M = 3, P = 3 under the paper's bias model: 12 measurements for 12
    // unknowns in the exact model, but 12 equations for 15 unknowns in the
    // pseudo-linear system: the paper's rule refuses it, the exact model
    // does not.
    let sc = Scenario::paper();
    let mut small = sc.clone();
    small.transmitters.truncate(3);
    small.truth.range_bias.truncate(3);
    small.range_std.truncate(3);
    small.truth.positions.truncate(3);
    small.truth.azimuth_bias.truncate(3);
    small.truth.elevation_bias.truncate(3);
    small.missing.truncate(3);
    small.missing.iter_mut().for_each(|m| m.truncate(3));
    small.tracks.truncate(3);
    small.times.truncate(3);
    small.references.truncate(3);
    let obs = small.noise_free().expect("valid");
    // The pseudo-linear system's rule, (M + 1)P ≥ 3P + #biases, refuses it.
    let m = obs.transmitter_count();
    let p = obs.target_count();
    assert!((m + 1) * p < 3 * p + p + m);
    let est = locate(&obs, &LocateOptions::default()).expect("solvable by the exact model");
    for (a, b) in est.state.positions.iter().zip(&small.truth.positions) {
        assert!((a - b).norm() < 1e-6 * b.norm(), "{a} vs {b}");
    }
    // A transmitter next to the receiver and two illuminators at one site.
    let mut odd = sc.clone();
    odd.transmitters[0] = Point::new(3.0, -2.0, 0.0);
    odd.transmitters[1] = odd.transmitters[2];
    let obs = odd.noise_free().expect("valid");
    let est = locate(&obs, &LocateOptions::default()).expect("solvable");
    for (a, b) in est.state.positions.iter().zip(&odd.truth.positions) {
        assert!((a - b).norm() < 1e-6 * b.norm(), "{a} vs {b}");
    }
}

#[test]
fn nearly_collinear_transmitters_are_still_solved() {
    use ctls_radar::Scenario;
    // All transmitters within ±150 m of a line through the receiver: the
    // pseudo-linear system is badly conditioned, the mirror ambiguity
    // almost exact. The azimuth-ray start and the exact model still find
    // the truth from noise-free data.
    let mut sc = Scenario::paper();
    for (i, q) in sc.transmitters.iter_mut().enumerate() {
        let t = -25_000.0 + 5_300.0 * i as f64;
        *q = Point::new(t, 0.3 * t + if i % 2 == 0 { 150.0 } else { -120.0 }, 0.0);
    }
    let obs = sc.noise_free().expect("valid");
    assert!(!ctls_radar::transmitters_collinear_with_receiver(&obs));
    let est = locate(&obs, &LocateOptions::default()).expect("solvable");
    for (a, b) in est.state.positions.iter().zip(&sc.truth.positions) {
        assert!((a - b).norm() < 1e-6 * b.norm(), "{a} vs {b}");
    }
    let crlb = sc.crlb().expect("identifiable");
    eprintln!(
        "nearly collinear: reciprocal condition of the Fisher information {:.1e}, worst √CRLB {:.1} m",
        crlb.reciprocal_condition(),
        (0..8).map(|p| crlb.position_rms(p)).fold(0.0, f64::max)
    );
}

/// A state of any length: positions, azimuth and range biases of random
/// counts and values (finite or not).
fn any_state() -> impl Strategy<Value = State> {
    let value = prop_oneof![8 => -1e4f64..1e4, 1 => Just(f64::NAN), 1 => Just(f64::INFINITY)];
    (
        prop::collection::vec(
            (value.clone(), value.clone()).prop_map(|(x, y)| Point::new(x, y, 0.0)),
            0..12,
        ),
        prop::collection::vec(value.clone(), 0..12),
        prop::collection::vec(value.clone(), 0..12),
        prop::collection::vec(value.prop_map(Some), 0..14),
    )
        .prop_map(|(positions, azimuth_bias, elevation_bias, range_bias)| State {
            positions,
            azimuth_bias,
            elevation_bias,
            range_bias,
        })
}

proptest! {
    #![proptest_config(ctls_tests::proptest_config(256))]

    /// Every public entry point that takes a state checks it against the
    /// case: a state of the wrong shape is a typed error naming the field
    /// (or, for the cost, ∞), never a panic.
    #[test]
    fn states_of_any_shape_are_checked((obs, _truth) in case(), state in any_state()) {
        let fits = state.positions.len() == obs.target_count()
            && state.azimuth_bias.len() == obs.target_count()
            && state.elevation_bias.len() == obs.target_count()
            && state.range_bias.len() == obs.transmitter_count()
            && state.is_finite();
        let refined = ml_refine(&obs, &state, &Default::default());
        prop_assert!(fits || matches!(refined, Err(RadarError::InvalidInput { .. })), "{refined:?}");
        if let Ok(est) = &refined {
            prop_assert!(est.state.is_finite());
        }
        let start = CtlsEstimate::from_state(&obs, &state, DoaForm::Robust, Weighting::MaximumLikelihood);
        prop_assert_eq!(start.is_ok(), fits);
        let cost = exact_cost(&obs, &state);
        prop_assert!(fits || cost == f64::INFINITY);
        prop_assert!(!cost.is_nan());
        prop_assert_eq!(state.check(&obs).is_ok(), fits);
    }

    /// Random scenarios: an invalid configuration is a typed error; a valid
    /// one gives a scenario whose truth fits it.
    #[test]
    fn random_scenarios_check_their_configuration(
        area in prop_oneof![Just(-1.0), Just(0.0), Just(f64::NAN), 1.0f64..1e6],
        range_bias_max in prop_oneof![Just(-1.0), Just(f64::INFINITY), 0.0f64..1e4],
        azimuth_bias_max in prop_oneof![Just(-0.1), 0.0f64..0.1],
        transmitters in 1usize..40, targets in 1usize..20, seed in any::<u64>(),
    ) {
        let config = RandomScenario {
            transmitters,
            targets,
            area,
            range_bias_max,
            azimuth_bias_max,
            ..Default::default()
        };
        let valid = area.is_finite() && area > 0.0 && range_bias_max.is_finite() && range_bias_max >= 0.0
            && azimuth_bias_max >= 0.0;
        match Scenario::random(&config, seed) {
            Ok(sc) => {
                prop_assert!(valid);
                prop_assert_eq!(sc.truth.positions.len(), targets);
                prop_assert!(sc.observe(seed).is_ok());
            }
            Err(e) => prop_assert!(!valid, "{e}"),
        }
    }
}

/// So many transmitters that no target can keep its distance from all of
/// them: an error after a bounded number of draws, not an endless loop.
#[test]
fn a_scenario_without_room_for_targets_is_an_error() {
    let config = RandomScenario {
        transmitters: 100_000,
        ..Default::default()
    };
    let err = Scenario::random(&config, 1).expect_err("no room");
    assert!(err.to_string().contains("no room for 8 targets"), "{err}");
}
