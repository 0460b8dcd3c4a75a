//! The radar models' derivatives against finite differences: the paper's
//! pseudo-linear rows over random planar geometries, every bias model and
//! both DOA forms; the exact rows in the plane and in 3D for every
//! measurement combination; the bound against a finite-difference Fisher
//! matrix; noise-free recovery.

use ctls_core::{SolverOptions, Weighting, check_block_rows, check_separable_derivatives};
use nalgebra::{DMatrix, Vector3};
use proptest::prelude::*;

use super::linear as pseudo_linear;
use crate::case::Altitude;
use crate::case::Measured;
use crate::simulate::{AltitudeMode, ReferenceMode};
use crate::{Estimate, LocateOptions, Loss, cramer_rao_bound, locate};

use super::DoaForm;
use super::exact::Exact;
use super::frame::{Frame, PlanarState, PlanarUnknowns as Unknowns, TargetRange};
use super::pseudo_linear::PseudoLinear;
use crate::case::{AngleBias, BiasModel, Case, Point, RangeBias, State};
use crate::simulate::{RandomScenario, Scenario};

/// Richardson-extrapolated central differences (ctls-core's checker) are
/// accurate to ~1e-9 relative on smooth models; 1e-6 leaves margin for the
/// mixed scales here (metres² rows beside radian rows) while any wrong
/// term shows at O(1e-3) or more.
const TOL: f64 = 1e-6;
/// The checker tries this relative step and ten times either side and
/// keeps the best: the pseudo-linear rows are differences of terms in m²
/// (~1e9) that cancel to ~1e3, so the cost carries a relative rounding
/// error near 1e-10 and needs a larger step, while a target near a
/// transmitter makes the cost sharply curved and needs a smaller one.
const STEP: f64 = 1e-4;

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

/// A random case and a state away from its truth, so that residuals (and
/// the terms they multiply) are not zero.
fn off_truth(seed: u64, m: usize, p: usize, model: BiasModel) -> (Case, State) {
    let scenario = RandomScenario {
        transmitters: m,
        targets: p,
        biases: model,
        ..Default::default()
    };
    let sc = Scenario::random(&scenario, seed).expect("valid configuration");
    let obs = sc.observe(seed ^ 0x5eed).expect("valid");
    let mut state = sc.truth.clone();
    for (i, r) in state.positions.iter_mut().enumerate() {
        *r += Point::new(300.0 * (i as f64 + 1.0), -200.0, 0.0);
    }
    if model.azimuth != AngleBias::None {
        for b in state.azimuth_bias.iter_mut() {
            *b += 0.01;
        }
    }
    if model.range != RangeBias::None {
        for b in state.range_bias.iter_mut().flatten() {
            *b -= 150.0;
        }
    }
    (obs, state)
}

proptest! {
    #![proptest_config(proptest_config(96))]

    #[test]
    fn model_derivatives_match_finite_differences(
        seed in any::<u64>(), m in 3usize..7, p in 1usize..5, model in bias_model(),
        tan in any::<bool>(), eliminated in any::<bool>(), frobenius in any::<bool>(),
    ) {
        let (case, state) = off_truth(seed, m, p, model);
        let frame = &Frame::of(&case).expect("regular");
        let planar = PlanarState::of(&state, model);
        let w = if frobenius { Weighting::Frobenius } else { Weighting::MaximumLikelihood };
        let form = if tan { DoaForm::Tan } else { DoaForm::Robust };
        let unknowns = Unknowns::new(p, m, model, if eliminated { TargetRange::Norm } else { TargetRange::Auxiliary });
        let x = unknowns.pack(&planar, &frame.receiver);
        let pl = PseudoLinear::new(frame, unknowns, form, &x);
        let c = check_separable_derivatives(&pl, &x, w, STEP).expect("evaluable");
        prop_assert!(c.gradient_error < TOL, "pseudo-linear gradient {}", c.gradient_error);
        prop_assert!(c.hessian_error < TOL, "pseudo-linear Hessian {}", c.hessian_error);
        // The exact model's planar rows, with and without the spent angles.
        for ex in [Exact::new(&case), Exact::with_spent_rows(&case)] {
            let x = ex.unknowns.pack(&state, case.receiver());
            let c = check_separable_derivatives(&ex, &x, Weighting::MaximumLikelihood, STEP).expect("evaluable");
            prop_assert!(c.gradient_error < TOL, "exact gradient {}", c.gradient_error);
            prop_assert!(c.hessian_error < TOL, "exact Hessian {}", c.hessian_error);
        }
    }
}

proptest! {
    #![proptest_config(proptest_config(96))]

    /// Each model states its rows a target at a time exactly as it states
    /// them one at a time (the solver's two paths then give the same bits),
    /// for every bias model, both DOA forms, with and without the auxiliary
    /// range and the azimuth rows.
    #[test]
    fn block_rows_match_single_rows(
        seed in any::<u64>(), m in 3usize..7, p in 1usize..5, model in bias_model(),
        tan in any::<bool>(), eliminated in any::<bool>(), drop_azimuth_rows in any::<bool>(),
    ) {
        let (case, state) = off_truth(seed, m, p, model);
        let frame = &Frame::of(&case).expect("regular");
        let planar = PlanarState::of(&state, model);
        let form = if tan { DoaForm::Tan } else { DoaForm::Robust };
        let unknowns = |aux| if drop_azimuth_rows && model.azimuth == AngleBias::PerTarget {
            Unknowns::without_azimuth_rows(p, m, model, aux)
        } else {
            Unknowns::new(p, m, model, aux)
        };
        let u = unknowns(if eliminated { TargetRange::Norm } else { TargetRange::Auxiliary });
        let x = u.pack(&planar.restricted_to(u.model), &frame.receiver);
        let pl = PseudoLinear::new(frame, u, form, &x);
        let c = check_block_rows(&pl, &x).expect("valid statement");
        prop_assert!(c.worst_equation.is_none(), "pseudo-linear: {c:?}");
        let ex = if drop_azimuth_rows { Exact::new(&case) } else { Exact::with_spent_rows(&case) };
        let x = ex.unknowns.pack(&state, case.receiver());
        let c = check_block_rows(&ex, &x).expect("valid statement");
        prop_assert!(c.worst_equation.is_none(), "exact: {c:?}");
    }
}

/// At the truth with noise-free data every pseudo-linear and exact residual
/// vanishes (the equations are exact, the robust DOA form in particular).
#[test]
fn residuals_vanish_at_the_truth() {
    use ctls_core::{Order, RowRecords};
    let sc = Scenario::paper();
    let case = sc.noise_free().expect("valid");
    let frame = &Frame::of(&case).expect("regular");
    let truth = PlanarState::of(&sc.truth, BiasModel::PAPER);
    for range in [TargetRange::Auxiliary, TargetRange::Norm] {
        let u = Unknowns::new(8, 10, BiasModel::PAPER, range);
        let x = u.pack(&truth, &frame.receiver);
        let mut rows = RowRecords::default();
        let pl = PseudoLinear::new(frame, u.clone(), DoaForm::Robust, &x);
        rows.record(&pl, &x, Order::Value).expect("states its rows");
        assert_eq!(rows.len(), 8 * 11);
        for i in 0..rows.len() {
            // Rows are in m² (~1e9): relative to that scale.
            let r = rows.get(i).residual;
            assert!(r.abs() < 1e-12 * 1e10, "row {i}: {r}");
        }
        if range == TargetRange::Norm {
            let ex = Exact::with_spent_rows(&case);
            let x = ex.unknowns.pack(&sc.truth, case.receiver());
            rows.record(&ex, &x, Order::Value).expect("states its rows");
            assert_eq!(rows.len(), 8 * 11);
            for i in 0..rows.len() {
                let r = rows.get(i).residual;
                assert!(r.abs() < 1e-9, "row {i}: {r}");
            }
        }
    }
}

/// The property tests' configuration: `cases` cases from a fixed seed, so
/// that `cargo test` explores the same cases on every machine; set
/// `PROPTEST_RNG_SEED` to explore others.
fn proptest_config(cases: u32) -> proptest::test_runner::Config {
    let mut config = proptest::test_runner::Config::with_cases(cases);
    if config.rng_seed == proptest::test_runner::RngSeed::Random {
        config.rng_seed = proptest::test_runner::RngSeed::Fixed(20_261_213);
    }
    config
}

// The exact model in 3D (and in the plane), the bound, recovery.

const ANGLES: [AngleBias; 3] = [AngleBias::PerTarget, AngleBias::Common, AngleBias::None];

/// Every measurement combination of the 3D scenario: (elevation σ,
/// altitude).
fn combinations() -> Vec<(Option<f64>, AltitudeMode)> {
    let mut v = Vec::new();
    for el in [Some(0.02), None] {
        for alt in [
            AltitudeMode::Absent,
            AltitudeMode::Exact,
            AltitudeMode::Measured(30.0),
        ] {
            v.push((el, alt));
        }
    }
    v
}

fn scenarios() -> Vec<(String, Scenario)> {
    let mut out = Vec::new();
    for (el, alt) in combinations() {
        for az in ANGLES {
            for elb in ANGLES {
                if el.is_none() && elb != AngleBias::None {
                    continue;
                }
                for range in [RangeBias::PerTransmitter, RangeBias::None] {
                    let biases = BiasModel {
                        azimuth: az,
                        elevation: elb,
                        range,
                    };
                    let s = Scenario::paper_3d().with_heights(el, alt).with_biases(biases);
                    out.push((format!("el {el:?} alt {alt:?} {biases:?}"), s));
                }
            }
        }
    }
    // The plane: every azimuth model, with and without range biases, a
    // reference with a prior (the planar rows of the exact model).
    for az in ANGLES {
        for range in [RangeBias::PerTransmitter, RangeBias::None] {
            let biases = BiasModel::new(az, range);
            let s = Scenario::paper()
                .with_biases(biases)
                .with_references(1, ReferenceMode::Prior(25.0));
            out.push((format!("2D {biases:?}"), s));
        }
    }
    out
}

/// A point near the truth (so every row is away from its singularities).
fn near_truth(s: &Scenario, model: &Exact<'_>) -> Vec<f64> {
    let mut t = s.effective_truth();
    for (k, r) in t.positions.iter_mut().enumerate() {
        r.x += 37.0 * (k as f64 + 1.0);
        r.y -= 23.0;
        r.z += 11.0;
    }
    for b in t.azimuth_bias.iter_mut().chain(&mut t.elevation_bias) {
        *b += 0.003;
    }
    for b in t.range_bias.iter_mut().flatten() {
        *b += 5.0;
    }
    model.unknowns.pack(&t, model.case().receiver())
}

#[test]
fn rows_agree_with_finite_differences_and_blocks_with_rows() {
    for (name, s) in scenarios().into_iter().step_by(3) {
        let s = s.with_missing_rate(0.2);
        let case = s.observe(3).expect("valid");
        for model in [Exact::new(&case), Exact::with_spent_rows(&case)] {
            let x = near_truth(&s, &model);
            let check =
                check_separable_derivatives(&model, &x, Weighting::MaximumLikelihood, 1e-4).expect("finite");
            // Richardson-extrapolated central differences agree to ~1e-8 on
            // a cost of this size; a wrong term is off by O(1).
            assert!(
                check.gradient_error < 1e-6,
                "{name}: gradient {:.2e}",
                check.gradient_error
            );
            assert!(
                check.hessian_error < 1e-5,
                "{name}: Hessian {:.2e}",
                check.hessian_error
            );
            let blocks = check_block_rows(&model, &x).expect("blocks");
            assert!(blocks.worst_equation.is_none(), "{name}: {blocks:?}");
        }
    }
}

/// The residuals of every present row at `x`.
fn residuals(model: &Exact<'_>, x: &[f64]) -> Vec<f64> {
    let u = &model.unknowns;
    let mut out = Vec::new();
    for p in 0..u.targets() {
        let r = u.position(p, x);
        for s in model.target_rows(p) {
            let b = model.bias_of(p, s.kind).map_or(0.0, |i| x[i]);
            out.push(model.terms(s, &r, b).residual / s.variance.sqrt());
        }
    }
    out
}

#[test]
fn bound_is_the_inverse_of_a_finite_difference_fisher_matrix() {
    for (name, s) in scenarios().into_iter().step_by(5) {
        let s = s.with_missing_rate(0.3);
        let Ok(crlb) = s.crlb() else {
            continue;
        };
        let case = s.noise_free().expect("valid");
        let model = Exact::new(&case);
        let x = model.unknowns.pack(&s.effective_truth(), case.receiver());
        let n = x.len();
        let r0 = residuals(&model, &x);
        let mut jac = DMatrix::<f64>::zeros(r0.len(), n);
        for j in 0..n {
            let h = 1e-5 * x[j].abs().max(1e-2);
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[j] += h;
            xm[j] -= h;
            let (rp, rm) = (residuals(&model, &xp), residuals(&model, &xm));
            for i in 0..r0.len() {
                jac[(i, j)] = (rp[i] - rm[i]) / (2.0 * h);
            }
        }
        let fisher = jac.transpose() * &jac;
        let inv = fisher
            .try_inverse()
            .expect("the bound exists, so the Fisher matrix is regular");
        let bound = crlb.core().to_dense();
        for i in 0..n {
            let (a, b) = (bound[(i, i)], inv[(i, i)]);
            assert!(
                (a - b).abs() <= 1e-4 * b.abs(),
                "{name}: variance {i}: {a:e} vs {b:e}"
            );
        }
    }
}

#[test]
fn noise_free_cases_are_recovered_for_every_bias_model_and_combination() {
    let options = tight();
    let mut solved = 0;
    for (name, s) in scenarios() {
        for rate in [0.0, 0.3] {
            let s = s.clone().with_missing_rate(rate);
            let case = s.noise_free().expect("valid");
            let est = match locate(&case, &options) {
                Ok(e) => e,
                Err(e) => panic!("{name} missing {rate}: {e}"),
            };
            assert_recovered(&format!("{name} missing {rate}"), &s, &case, &est);
            solved += 1;
        }
    }
    assert!(solved > 100, "{solved}");
}

#[test]
fn planar_noise_free_cases_without_azimuths_are_recovered() {
    let base = Scenario::paper();
    for az in [Some(0.02), None] {
        for rate in [0.0, 0.3] {
            let mut s = base.clone().with_missing_rate(rate);
            s.azimuth_std = az;
            let case = s.noise_free().expect("valid");
            let est = locate(&case, &LocateOptions::default()).expect("solvable");
            for (p, r) in s.truth.positions.iter().enumerate() {
                let d = (est.state.positions[p] - r).norm();
                assert!(
                    d <= 1e-9 * r.norm(),
                    "az {az:?} rate {rate}: target {p} off by {d:.3e}"
                );
            }
        }
    }
}

/// The estimator leaves out the angles spent on biases of their own and
/// recovers those biases from the positions: against the full model from
/// the same point, the same minimum, covariance and bias deviations.
#[test]
fn leaving_out_spent_angles_changes_nothing() {
    let biases = BiasModel {
        azimuth: AngleBias::PerTarget,
        elevation: AngleBias::PerTarget,
        range: RangeBias::PerTransmitter,
    };
    for (rate, sigma) in [(0.0, 0.03), (0.3, 3.0), (0.2, 300.0)] {
        let mut s = Scenario::paper_3d().with_biases(biases).with_missing_rate(rate);
        for v in &mut s.range_std {
            *v = sigma;
        }
        for seed in 1..=3 {
            let case = s.observe(seed).expect("valid");
            let est = locate(&case, &LocateOptions::default()).expect("solvable");
            let reduced = est.covariance.as_ref().expect("identifiable");
            let full = Exact::with_spent_rows(&case);
            let x0 = full.unknowns.pack(&est.state, case.receiver());
            let mut o = SolverOptions::default();
            o.perturbation = false;
            let sol = ctls_core::CtlsSolver::new(o)
                .expect("options")
                .solve_separable(&full, &x0)
                .expect("solves");
            assert!(
                (sol.cost - est.report.cost).abs() <= 1e-6 * (1.0 + sol.cost),
                "{} vs {}",
                sol.cost,
                est.report.cost
            );
            let fc = sol.covariance.as_ref().expect("identifiable");
            let state = full.unknowns.unpack(&sol.x, case.receiver());
            for p in 0..case.target_count() {
                let sd = reduced.position_rms(p);
                let d = (state.positions[p] - est.state.positions[p]).norm();
                assert!(
                    d <= 1e-5 * sd,
                    "rate {rate} σ {sigma} seed {seed} target {p}: moved {d:.2e} of σ {sd:.2e}"
                );
                let idx: Vec<usize> = full.unknowns.position_indices(p).collect();
                for (a, &i) in idx.iter().enumerate() {
                    for (b, &j) in idx.iter().enumerate() {
                        let (r, f) = (reduced.position(p)[(a, b)], fc.get(i, j));
                        assert!(
                            (r - f).abs() <= 1e-7 * reduced.position(p).trace(),
                            "position covariance {p}"
                        );
                    }
                }
                for (k, std) in [
                    (full.unknowns.azimuth_bias(p), reduced.azimuth_bias_std(p)),
                    (full.unknowns.elevation_bias(p), reduced.elevation_bias_std(p)),
                ] {
                    let i = k.expect("own bias");
                    assert!(
                        (fc.std_dev(i) - std).abs() <= 1e-7 * std,
                        "bias std {p}: {} vs {std}",
                        fc.std_dev(i)
                    );
                    let diff = sol.x[i]
                        - if i == full.unknowns.azimuth_bias(p).unwrap_or(usize::MAX) {
                            est.state.azimuth_bias[p]
                        } else {
                            est.state.elevation_bias[p]
                        };
                    assert!(diff.abs() <= 1e-5 * std, "bias {p}: {diff:.2e}");
                }
            }
        }
    }
}

/// The CTLS rows' derivatives (residual and noise coefficient, through
/// the cost's gradient and Hessian) against finite differences, in 3D
/// with and without elevations and altitudes, and with range sums
/// missing.
#[test]
fn ctls_rows_agree_with_finite_differences() {
    for s in [
        Scenario::paper_3d(),
        Scenario::paper_3d().with_heights(None, AltitudeMode::Measured(30.0)),
        Scenario::paper_3d()
            .with_heights(None, AltitudeMode::Absent)
            .with_missing_rate(0.3),
        Scenario::paper(),
    ] {
        let case = s.observe(5).expect("valid");
        let model = Exact::new(&case);
        let truth = s.effective_truth();
        let first: Vec<nalgebra::Vector3<f64>> =
            truth.positions.iter().map(|r| r - case.receiver()).collect();
        let system = pseudo_linear::system(&model, &first).expect("enough rows");
        // A point near the truth: positions, R = ‖r‖ + 30 m, δ + 5 m.
        let mut x = vec![0.0; system.layout.len()];
        for (p, r) in first.iter().enumerate() {
            let b = system.block_start[p];
            x[b] = r.x + 40.0;
            x[b + 1] = r.y - 20.0;
            if system.free_z(p) {
                x[b + 2] = r.z + 15.0;
            }
            x[system.range_index(p)] = r.norm() + 30.0;
        }
        for (m, d) in system.delta.iter().enumerate() {
            if let Some(i) = d {
                x[*i] = truth.range_bias[m].unwrap_or(0.0) + 5.0;
            }
        }
        let ctls = pseudo_linear::Ctls(system);
        let check =
            check_separable_derivatives(&ctls, &x, Weighting::MaximumLikelihood, 1e-4).expect("finite");
        assert!(
            check.gradient_error < 1e-6,
            "gradient {:.2e}",
            check.gradient_error
        );
        assert!(check.hessian_error < 1e-5, "Hessian {:.2e}", check.hessian_error);
    }
}

/// Positions and biases of `est` against the truth of `s` (noise free).
fn assert_recovered(name: &str, s: &Scenario, case: &Case, est: &Estimate) {
    let truth = s.effective_truth();
    for (p, r) in truth.positions.iter().enumerate() {
        let d = (est.state.positions[p] - r).norm();
        assert!(
            d <= 1e-9 * (r - case.receiver()).norm(),
            "{name}: target {p} off by {d:.3e}"
        );
        assert!(
            (est.state.azimuth_bias[p] - truth.azimuth_bias[p]).abs() < 1e-9,
            "{name}: az {p}"
        );
        assert!(
            (est.state.elevation_bias[p] - truth.elevation_bias[p]).abs() < 1e-9,
            "{name}: el {p}"
        );
    }
    for (m, b) in truth.range_bias.iter().enumerate() {
        match (b, est.state.range_bias[m]) {
            (Some(b), Some(e)) => assert!((b - e).abs() < 1e-6, "{name}: range bias {m}: {e} vs {b}"),
            (None, None) => {}
            other => panic!("{name}: range bias {m}: {other:?}"),
        }
    }
}

fn tight() -> LocateOptions {
    let mut o = LocateOptions::default();
    o.pipeline.solver.gradient_tolerance = 1e-12;
    o
}

#[test]
fn noise_free_track_windows_and_references_are_recovered() {
    let base = Scenario::paper_3d().with_biases(BiasModel {
        azimuth: AngleBias::PerTarget,
        elevation: AngleBias::PerTarget,
        range: RangeBias::PerTransmitter,
    });
    let mut cases = vec![
        ("5 scans", base.tracks(5, 10.0, 3)),
        ("1 scan of tracks", base.tracks(1, 10.0, 3)),
        (
            "2 exact references",
            base.clone().with_references(2, ReferenceMode::Exact),
        ),
        (
            "3 prior references",
            base.clone().with_references(3, ReferenceMode::Prior(20.0)),
        ),
        (
            "5 scans, 1 exact reference track",
            base.tracks(5, 10.0, 3).with_references(1, ReferenceMode::Exact),
        ),
        ("planar, 2 exact references", {
            Scenario::paper().with_references(2, ReferenceMode::Exact)
        }),
    ];
    for (name, s) in &mut cases {
        for rate in [0.0, 0.3] {
            let s = s.clone().with_missing_rate(rate);
            let case = s.noise_free().expect("valid");
            let est = locate(&case, &tight()).unwrap_or_else(|e| panic!("{name} {rate}: {e}"));
            assert!(est.report.converged, "{name} {rate}");
            assert_recovered(&format!("{name} missing {rate}"), &s, &case, &est);
        }
    }
}

#[test]
fn exact_references_remove_their_positions_from_the_unknowns_and_tighten_the_bound() {
    let base = Scenario::paper_3d();
    let plain = base.noise_free().expect("valid");
    let (n0, l0) = {
        let c = crate::measurement_counts(&plain);
        (c.measurements, c.unknowns)
    };
    let refs = base.clone().with_references(2, ReferenceMode::Exact);
    let case = refs.noise_free().expect("valid");
    let (n1, l1) = {
        let c = crate::measurement_counts(&case);
        (c.measurements, c.unknowns)
    };
    // Two targets × 3 coordinates gone; their elevations (no bias to
    // inform) leave with them, their range sums stay.
    assert_eq!(l0 - l1, 6, "unknowns {l0} -> {l1}");
    assert_eq!(n0 - n1, 2, "measurements {n0} -> {n1}");
    let (c0, c1) = (base.crlb().expect("bound"), refs.crlb().expect("bound"));
    for m in 0..plain.transmitter_count() {
        let (a, b) = (
            c0.range_bias_std(m).expect("bias"),
            c1.range_bias_std(m).expect("bias"),
        );
        assert!(b < a, "range bias {m}: {b} !< {a}");
    }
    for p in 0..2 {
        assert_eq!(c1.position(p), nalgebra::Matrix3::zeros(), "reference {p}");
    }
    for p in 2..plain.target_count() {
        assert!(
            c1.position_rms(p) <= c0.position_rms(p) * (1.0 + 1e-12),
            "target {p}"
        );
    }
}

#[test]
fn references_make_identifiable_what_was_not() {
    // 3D, no elevations, azimuths spent on their own biases, three
    // targets and four illuminators with range biases: 12 range sums for
    // 9 + 4 unknowns. An exact reference takes 3 of them away.
    let mut s = Scenario::paper_3d().with_heights(None, AltitudeMode::Absent);
    let (np, nm) = (3, 4);
    s.transmitters.truncate(nm);
    s.truth.range_bias.truncate(nm);
    s.range_std.truncate(nm);
    s.truth.positions.truncate(np);
    s.truth.azimuth_bias.truncate(np);
    s.truth.elevation_bias.truncate(np);
    s.missing = vec![vec![false; nm]; np];
    s.tracks.truncate(np);
    s.times.truncate(np);
    s.references.truncate(np);
    let case = s.noise_free().expect("valid");
    let err = locate(&case, &LocateOptions::default()).expect_err("not identifiable");
    assert!(err.to_string().contains("measurements"), "{err}");
    let s = s.with_references(1, ReferenceMode::Exact);
    let case = s.noise_free().expect("valid");
    let est = locate(&case, &tight()).expect("identifiable with a reference");
    assert_recovered("one reference", &s, &case, &est);
}

/// The 3D scene with altitudes measured as heights above the ellipsoid:
/// its frame ENU at a receiver at 48° N, the truth's heights the measured
/// values.
fn on_the_ellipsoid() -> (Scenario, Case) {
    use crate::geodesy::{Enu, Geodetic};
    let s = Scenario::paper_3d().with_heights(Some(0.02), AltitudeMode::Measured(30.0));
    let enu = Enu::at(&Geodetic::new(48.1, 11.6, 520.0));
    let plane = s.noise_free().expect("valid");
    let case = plane
        .with_ellipsoid_heights(enu)
        .expect("measured altitudes")
        .noise_free(&s.effective_truth())
        .expect("valid");
    (s, case)
}

#[test]
fn altitudes_on_the_ellipsoid_agree_with_finite_differences_and_are_recovered() {
    let (s, case) = on_the_ellipsoid();
    // The heights exceed the receiver's 520 m + z by the curvature (the
    // ellipsoid falls away below the tangent plane), tens of metres here.
    let truth = s.effective_truth();
    let rise = (0..case.target_count())
        .map(|p| case.height_of(&truth.positions[p]) - 520.0 - truth.positions[p].z)
        .fold(0.0, f64::max);
    assert!(rise > 10.0, "{rise}");
    assert_derivatives_and_recovery("on the ellipsoid", &s, &case);
}

/// The model's rows agree with finite differences near the truth, and the
/// noise-free `case` is recovered.
fn assert_derivatives_and_recovery(name: &str, s: &Scenario, case: &Case) {
    let model = Exact::new(case);
    let x = near_truth(s, &model);
    let check = check_separable_derivatives(&model, &x, Weighting::MaximumLikelihood, 1e-4).expect("finite");
    assert!(
        check.gradient_error < 1e-6,
        "{name}: gradient {:.2e}",
        check.gradient_error
    );
    assert!(
        check.hessian_error < 1e-5,
        "{name}: Hessian {:.2e}",
        check.hessian_error
    );
    let est = locate(case, &tight()).expect("solvable");
    assert_recovered(name, s, case, &est);
}

/// The 3D scene with exact altitudes on the ellipsoid (heights above it,
/// in the frame of `on_the_ellipsoid`): noise-free, and with the plane
/// scene's noise of `seed` added to its angles and range sums.
fn exact_on_the_ellipsoid(seed: u64) -> (Scenario, Case, Case) {
    use crate::geodesy::{Enu, Geodetic};
    let s = Scenario::paper_3d().with_heights(Some(0.02), AltitudeMode::Exact);
    let enu = Enu::at(&Geodetic::new(48.1, 11.6, 520.0));
    let plane = s.noise_free().expect("valid");
    let exact = plane
        .clone()
        .with_ellipsoid_heights(enu)
        .expect("3D")
        .noise_free(&s.effective_truth())
        .expect("valid");
    let noisy_plane = s.observe(seed).expect("valid");
    let targets = exact
        .targets()
        .iter()
        .zip(noisy_plane.targets().iter().zip(plane.targets()))
        .map(|(t, (n, c))| {
            let mut t = t.clone();
            let shift = |m: &mut Option<Measured>, n: &Option<Measured>, c: &Option<Measured>| {
                if let (Some(m), Some(n), Some(c)) = (m.as_mut(), n, c) {
                    m.value += n.value - c.value;
                }
            };
            let (n, c) = (n.sighting(), c.sighting());
            let s = &mut t.sightings[0];
            shift(&mut s.azimuth, &n.azimuth, &c.azimuth);
            shift(&mut s.elevation, &n.elevation, &c.elevation);
            for (m, (n, c)) in s
                .bistatic_range
                .iter_mut()
                .zip(n.bistatic_range.iter().zip(&c.bistatic_range))
            {
                shift(m, n, c);
            }
            t
        })
        .collect();
    let noisy = Case::new(
        exact.dimension(),
        exact.receivers().to_vec(),
        exact.transmitters().to_vec(),
        targets,
        exact.biases(),
    )
    .expect("valid")
    .with_ellipsoid_heights(enu)
    .expect("3D");
    (s, exact, noisy)
}

#[test]
fn exact_altitudes_on_the_ellipsoid_hold_targets_on_their_surface() {
    let (s, case, _) = exact_on_the_ellipsoid(1);
    let model = Exact::new(&case);
    let u = &model.unknowns;
    let enu = *case.surface().expect("geodetic");
    let rx = *case.receiver();
    for p in 0..case.target_count() {
        assert!(u.on_surface(p) && u.position_count(p) == 2, "target {p}");
        let Some(Altitude::Exact(a)) = case.targets()[p].altitude else {
            panic!("target {p} has no exact altitude");
        };
        // ζ lies on the surface, and its slopes and curvatures are those
        // of finite differences (steps of 10 m on a surface curving over
        // 6400 km: truncation below 1e-12).
        let (x, y) = (40_000.0 - 9_000.0 * p as f64, 25_000.0 + 4_000.0 * p as f64);
        let at = u.surface_at(p, x, y).expect("on a surface");
        let h = enu.height(&(rx + Vector3::new(x, y, at.z))).0;
        assert!((h - a).abs() < 1e-6, "target {p}: height {h} against {a}");
        let zeta = |dx: f64, dy: f64| u.surface_at(p, x + dx, y + dy).expect("on a surface");
        let d = 10.0;
        let slope = [
            (zeta(d, 0.0).z - zeta(-d, 0.0).z) / (2.0 * d),
            (zeta(0.0, d).z - zeta(0.0, -d).z) / (2.0 * d),
        ];
        let curvature = [
            (zeta(d, 0.0).grad[0] - zeta(-d, 0.0).grad[0]) / (2.0 * d),
            (zeta(0.0, d).grad[1] - zeta(0.0, -d).grad[1]) / (2.0 * d),
            (zeta(0.0, d).grad[0] - zeta(0.0, -d).grad[0]) / (2.0 * d),
        ];
        for k in 0..2 {
            assert!((slope[k] - at.grad[k]).abs() < 1e-9, "target {p}: slope {k}");
        }
        for k in 0..3 {
            assert!(
                (curvature[k] - at.hess[k]).abs() < 1e-12,
                "target {p}: curvature {k}: {} against {}",
                curvature[k],
                at.hess[k]
            );
        }
        // The surface falls away from the receiver's tangent plane.
        assert!(at.z < a - 520.0, "target {p}");
    }
    assert_derivatives_and_recovery("exact on the ellipsoid", &s, &case);
}

/// An exact altitude is the limit of a measured one whose σ_h goes to
/// zero: on noisy data the two estimates, their covariances and their
/// bounds agree to the order of `σ_h²/σ_p²` (here σ_h = 1 µm against a
/// position σ_p of about 1 cm: 1e-8, bound 5e-8) and the estimates to the
/// solves' own convergence (about 1e-9 m, bound 1e-8 m).
#[test]
fn exact_altitudes_on_the_ellipsoid_are_the_limit_of_stiff_measured_ones() {
    for seed in 1..=3 {
        let (s, _, exact) = exact_on_the_ellipsoid(seed);
        let stiff = Case::new(
            exact.dimension(),
            exact.receivers().to_vec(),
            exact.transmitters().to_vec(),
            exact
                .targets()
                .iter()
                .map(|t| {
                    let mut t = t.clone();
                    if let Some(Altitude::Exact(a)) = t.altitude {
                        t.altitude = Some(Altitude::Measured(Measured::new(a, 1e-6)));
                    }
                    t
                })
                .collect(),
            exact.biases(),
        )
        .expect("valid")
        .with_ellipsoid_heights(*exact.surface().expect("geodetic"))
        .expect("3D");
        let a = locate(&exact, &tight()).expect("solvable");
        let b = locate(&stiff, &tight()).expect("solvable");
        let (ca, cb) = (
            a.covariance.expect("covariance"),
            b.covariance.expect("covariance"),
        );
        for p in 0..exact.target_count() {
            let d = (a.state.positions[p] - b.state.positions[p]).norm();
            assert!(d < 1e-8, "seed {seed}, target {p}: {d:.2e} m apart");
            let (pa, pb) = (ca.position(p), cb.position(p));
            let rel = (pa - pb).amax() / pb.amax();
            assert!(rel < 5e-8, "seed {seed}, target {p}: covariances {rel:.2e} apart");
        }
        let truth = s.effective_truth();
        let (ba, bb) = (
            cramer_rao_bound(&exact, &truth).expect("bound"),
            cramer_rao_bound(&stiff, &truth).expect("bound"),
        );
        for p in 0..exact.target_count() {
            let rel = (ba.position(p) - bb.position(p)).amax() / bb.position(p).amax();
            assert!(rel < 5e-8, "seed {seed}, target {p}: bounds {rel:.2e} apart");
        }
    }
}

/// Under a robust loss a mirror image's cost increase is one of `Σ ρ`,
/// the cost the estimate minimises, not of the IRLS's last weighted LS.
/// With the transmitters on a line through the receiver and no shared
/// bias, each target's image is its own: the increase is that target's
/// `Σ ρ` at the image less at the estimate.
#[test]
fn robust_mirror_cost_increases_are_increases_of_the_robust_cost() {
    let mut scenario = crate::Scenario::near_line(0.0);
    scenario.truth.range_bias.fill(Some(0.0));
    let plain = scenario.observe(3).expect("valid");
    let mut targets = plain.targets().to_vec();
    // A ghost of 30σ on one range sum, which Huber weights down by 1/20 at
    // the estimate: the weighted LS and Σρ then tell different costs.
    let ghost = targets[1].sightings[0].bistatic_range[2]
        .as_mut()
        .expect("present");
    ghost.value += 30.0 * ghost.std;
    let case = Case::new(
        plain.dimension(),
        plain.receivers().to_vec(),
        plain.transmitters().to_vec(),
        targets,
        BiasModel {
            azimuth: AngleBias::PerTarget,
            elevation: AngleBias::None,
            range: RangeBias::None,
        },
    )
    .expect("valid");
    let loss = Loss::Huber(1.5);
    let options = LocateOptions {
        loss,
        allow_ambiguous: true,
        ..LocateOptions::default()
    };
    let est = locate(&case, &options).expect("solvable");
    assert_eq!(
        est.ambiguities.len(),
        case.target_count(),
        "every target mirrored"
    );
    let model = Exact::new(&case);
    let rx = *case.receiver();
    let x = model.unknowns.pack(&est.state, &rx);
    let mut weighted = model.clone();
    weighted.reweigh(&model, &pseudo_linear::robust_weights(&model, &x, loss));
    for a in &est.ambiguities {
        let p = a.target;
        let (here, there) = (model.unknowns.position(p, &x), a.alternative - rx);
        let robust =
            model.target_robust_cost(p, &there, &x, loss) - model.target_robust_cost(p, &here, &x, loss);
        assert!(
            (a.cost_increase - robust).abs() <= 1e-9 * (1.0 + robust.abs()),
            "target {p}: reported {} against Σρ {robust}",
            a.cost_increase
        );
        // The ghost's target: the weighted LS at the same two positions
        // tells another increase (8.85 against 8.18 here).
        if p == 1 {
            let wls = weighted.target_cost(p, &there, &x) - weighted.target_cost(p, &here, &x);
            assert!((wls - robust).abs() > 0.1, "Σρ {robust}, weighted LS {wls}");
        }
    }
}
