//! The radar models' derivatives against finite differences, over random
//! geometries, every bias model and both DOA forms.

use ctls_core::{Weighting, check_block_rows, check_separable_derivatives};
use proptest::prelude::*;

use super::DoaForm;
use super::exact::Exact;
use super::pseudo_linear::PseudoLinear;
use crate::geometry::{AzimuthBias, BiasModel, RangeBias};
use crate::simulate::{RandomScenario, Scenario};
use crate::state::{RadarState, TargetRange, Unknowns};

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
            Just(AzimuthBias::PerTarget),
            Just(AzimuthBias::Common),
            Just(AzimuthBias::None)
        ],
        prop_oneof![Just(RangeBias::PerTransmitter), Just(RangeBias::None)],
    )
        .prop_map(|(azimuth, range)| BiasModel { azimuth, range })
}

/// A random case and a state away from its truth, so that residuals (and
/// the terms they multiply) are not zero.
fn off_truth(seed: u64, m: usize, p: usize, model: BiasModel) -> (crate::geometry::Observations, RadarState) {
    let scenario = RandomScenario {
        transmitters: m,
        targets: p,
        bias_model: model,
        ..Default::default()
    };
    let sc = Scenario::random(&scenario, seed).expect("valid configuration");
    let obs = sc.observe(seed ^ 0x5eed).expect("valid");
    let mut state = sc.truth.clone();
    for (i, r) in state.positions.iter_mut().enumerate() {
        *r += crate::geometry::Point::new(300.0 * (i as f64 + 1.0), -200.0);
    }
    for b in state.azimuth_bias.iter_mut() {
        *b += 0.01;
    }
    for b in state.range_bias.iter_mut() {
        *b -= 150.0;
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
        let (obs, state) = off_truth(seed, m, p, model);
        let frame = obs.frame();
        let w = if frobenius { Weighting::Frobenius } else { Weighting::MaximumLikelihood };
        let form = if tan { DoaForm::Tan } else { DoaForm::Robust };
        let unknowns = Unknowns::new(p, m, model, if eliminated { TargetRange::Norm } else { TargetRange::Auxiliary });
        let x = unknowns.pack(&state, &frame.receiver);
        let pl = PseudoLinear::new(frame, unknowns, form, &x);
        let c = check_separable_derivatives(&pl, &x, w, STEP).expect("evaluable");
        prop_assert!(c.gradient_error < TOL, "pseudo-linear gradient {}", c.gradient_error);
        prop_assert!(c.hessian_error < TOL, "pseudo-linear Hessian {}", c.hessian_error);
        let unknowns = Unknowns::new(p, m, model, TargetRange::Norm);
        let x = unknowns.pack(&state, &frame.receiver);
        let ex = Exact::new(frame, unknowns);
        let c = check_separable_derivatives(&ex, &x, Weighting::MaximumLikelihood, STEP).expect("evaluable");
        prop_assert!(c.gradient_error < TOL, "exact gradient {}", c.gradient_error);
        prop_assert!(c.hessian_error < TOL, "exact Hessian {}", c.hessian_error);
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
        let (obs, state) = off_truth(seed, m, p, model);
        let frame = obs.frame();
        let form = if tan { DoaForm::Tan } else { DoaForm::Robust };
        let unknowns = |aux| if drop_azimuth_rows && model.azimuth == AzimuthBias::PerTarget {
            Unknowns::without_azimuth_rows(p, m, model, aux)
        } else {
            Unknowns::new(p, m, model, aux)
        };
        let u = unknowns(if eliminated { TargetRange::Norm } else { TargetRange::Auxiliary });
        let x = u.pack(&state.restricted_to(u.model), &frame.receiver);
        let pl = PseudoLinear::new(frame, u, form, &x);
        let c = check_block_rows(&pl, &x).expect("valid statement");
        prop_assert!(c.worst_equation.is_none(), "pseudo-linear: {c:?}");
        let u = unknowns(TargetRange::Norm);
        let x = u.pack(&state.restricted_to(u.model), &frame.receiver);
        let ex = Exact::new(frame, u);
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
    let obs = sc.noise_free().expect("valid");
    let frame = obs.frame();
    for range in [TargetRange::Auxiliary, TargetRange::Norm] {
        let u = Unknowns::new(8, 10, BiasModel::PAPER, range);
        let x = u.pack(&sc.truth, &frame.receiver);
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
            let ex = Exact::new(frame, u);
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
