//! The Cramér–Rao bound checked independently (a finite-difference Fisher
//! matrix of the simulator's forward model), and the property of the notes'
//! §6: with one free azimuth bias per target the azimuths add nothing to
//! the position bound.

use ctls_core::faer::{Mat, Side};
use ctls_radar::{AngleBias, BiasModel, RandomScenario, RangeBias, Scenario, State, wrap_angle};
use proptest::prelude::*;

/// The parameter vector `[x₁, y₁, …, azimuth biases, range biases]` of
/// a planar state under `model` (a common bias once).
fn to_vec(s: &State, model: BiasModel) -> Vec<f64> {
    let mut v: Vec<f64> = s.positions.iter().flat_map(|p| [p.x, p.y]).collect();
    match model.azimuth {
        AngleBias::Common => v.push(s.azimuth_bias[0]),
        AngleBias::None => {}
        _ => v.extend(&s.azimuth_bias),
    }
    if model.range != RangeBias::None {
        v.extend(s.range_bias.iter().map(|b| b.unwrap_or(0.0)));
    }
    v
}

fn from_vec(v: &[f64], like: &State, model: BiasModel) -> State {
    let np = like.positions.len();
    let na = match model.azimuth {
        AngleBias::Common => 1,
        AngleBias::None => 0,
        _ => np,
    };
    let bias = |p: usize| match na {
        0 => 0.0,
        1 => v[2 * np],
        _ => v[2 * np + p],
    };
    State {
        positions: (0..np)
            .map(|p| ctls_radar::Point::new(v[2 * p], v[2 * p + 1], 0.0))
            .collect(),
        azimuth_bias: (0..np).map(bias).collect(),
        elevation_bias: vec![0.0; np],
        range_bias: (0..like.range_bias.len())
            .map(|m| Some(v.get(2 * np + na + m).copied().unwrap_or(0.0)))
            .collect(),
    }
}

/// Whitened measurements `[θ_p/σ_θ, u_mp/σ_u, …]` of a state.
fn measurements(sc: &Scenario, s: &State) -> Vec<f64> {
    let case = sc.noise_free().expect("valid").noise_free(s).expect("valid");
    case.targets()
        .iter()
        .flat_map(|t| {
            let s = t.sighting();
            s.azimuth
                .iter()
                .chain(s.bistatic_range.iter().flatten())
                .map(|m| m.value / m.std)
                .collect::<Vec<_>>()
        })
        .collect()
}

/// Position blocks of the inverse of a Fisher matrix JᵀJ built from
/// central differences of the forward model alone.
fn fd_bound(sc: &Scenario) -> Vec<[f64; 4]> {
    let model = sc.biases;
    let x = to_vec(&sc.truth, model);
    let l = x.len();
    let n = measurements(sc, &sc.truth).len();
    let mut jac = Mat::<f64>::zeros(n, l);
    for j in 0..l {
        let h = 1e-6 * x[j].abs().max(1e-3);
        let (mut xp, mut xm) = (x.clone(), x.clone());
        xp[j] += h;
        xm[j] -= h;
        let (fp, fm) = (
            measurements(sc, &from_vec(&xp, &sc.truth, model)),
            measurements(sc, &from_vec(&xm, &sc.truth, model)),
        );
        let np = sc.truth.positions.len();
        let mp = sc.transmitters.len() + 1;
        let sigma = sc.azimuth_std.expect("azimuths");
        for i in 0..n {
            let d = if i % mp == 0 && i / mp < np {
                // Azimuths: difference on the circle.
                wrap_angle((fp[i] - fm[i]) * sigma) / sigma
            } else {
                fp[i] - fm[i]
            };
            jac[(i, j)] = d / (2.0 * h);
        }
    }
    let fisher = jac.transpose() * &jac;
    let inv = fisher.llt(Side::Lower).expect("identifiable");
    use ctls_core::faer::linalg::solvers::DenseSolveCore;
    let c = inv.inverse();
    (0..sc.truth.positions.len())
        .map(|p| {
            [
                c[(2 * p, 2 * p)],
                c[(2 * p, 2 * p + 1)],
                c[(2 * p + 1, 2 * p)],
                c[(2 * p + 1, 2 * p + 1)],
            ]
        })
        .collect()
}

#[test]
fn crlb_matches_a_finite_difference_fisher_matrix() {
    let mut worst = 0.0f64;
    for model in [
        BiasModel::PAPER,
        BiasModel::new(AngleBias::Common, RangeBias::PerTransmitter),
        BiasModel::new(AngleBias::None, RangeBias::None),
    ] {
        let sc = Scenario::paper().with_bias_model(model);
        let crlb = sc.crlb().expect("identifiable");
        for (p, fd) in fd_bound(&sc).iter().enumerate() {
            let a = crlb.position(p);
            let scale = a.trace();
            let err = [
                a[(0, 0)] - fd[0],
                a[(0, 1)] - fd[1],
                a[(1, 0)] - fd[2],
                a[(1, 1)] - fd[3],
            ]
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()))
                / scale;
            worst = worst.max(err);
        }
    }
    eprintln!("CRLB vs finite-difference Fisher: worst relative difference {worst:.2e}");
    // Central differences with h = 1e-6 relative: truncation ~1e-12 and
    // rounding ~1e-10 in the Jacobian, amplified by the inverse of the
    // information matrix; measured 1.1e-9. 1e-6 keeps three orders of
    // margin, while a wrong term in the analytic Jacobian shows at O(1).
    assert!(worst < 1e-6);
}

#[test]
fn azimuth_helps_only_without_per_target_biases() {
    let rms = |c: &ctls_radar::Covariance| ((0..8).map(|p| c.position(p).trace()).sum::<f64>() / 8.0).sqrt();
    // At the paper's noise the azimuth (0.02 rad ≈ 500 m at 25 km) is worth
    // nothing beside range sums good to 3 cm; at a balanced noise
    // (σ_u = 30 m, σ_θ = 1 mrad ≈ 25 m) it is worth a lot — unless each
    // target has its own azimuth bias.
    for (label, sc) in [
        ("paper noise", Scenario::paper()),
        ("balanced noise", Scenario::paper().with_noise(1e-3, 30.0)),
    ] {
        let tdoa = sc.tdoa_only_crlb().expect("identifiable");
        let mut rows = Vec::new();
        for az in [AngleBias::PerTarget, AngleBias::Common, AngleBias::None] {
            let model = BiasModel::new(az, RangeBias::PerTransmitter);
            let s = sc.with_bias_model(model);
            let c = s.crlb().expect("identifiable");
            rows.push(rms(&c) / rms(&tdoa));
            if az == AngleBias::PerTarget {
                for p in 0..8 {
                    let (a, b) = (c.position(p), tdoa.position(p));
                    assert!((a - b).norm() <= 1e-8 * b.norm(), "target {p}");
                }
            }
        }
        eprintln!(
            "{label}: position √CRLB relative to TDOA-only ({:.4} m): per-target {:.6}, common {:.6}, none {:.6}",
            rms(&tdoa),
            rows[0],
            rows[1],
            rows[2]
        );
        if label == "balanced noise" {
            assert!(rows[1] < 0.9 && rows[2] <= rows[1], "{rows:?}");
        }
    }
}

proptest! {
    #![proptest_config(ctls_tests::proptest_config(48))]

    /// The §6 property on random geometries: the Schur complement of the
    /// per-target azimuth biases cancels the azimuth information exactly.
    #[test]
    fn per_target_azimuth_bias_cancels_azimuth_information(seed in any::<u64>(), m in 3usize..9, p in 2usize..7,
                                                            range_free in any::<bool>()) {
        let range = if range_free { RangeBias::PerTransmitter } else { RangeBias::None };
        let model = BiasModel::new(AngleBias::PerTarget, range);
        let sc = Scenario::random(&RandomScenario { transmitters: m, targets: p, biases: model,
                                                    ..Default::default() }, seed).expect("valid configuration");
        let (Ok(full), Ok(tdoa)) = (sc.crlb(), sc.tdoa_only_crlb()) else {
            // Too few transmitters for the range biases: both are refused.
            return Ok(());
        };
        for i in 0..p {
            let (a, b) = (full.position(i), tdoa.position(i));
            prop_assert!((a - b).norm() <= 1e-7 * b.norm(), "target {i}: {a} vs {b}");
        }
    }
}
