//! Seeded Monte Carlo of the detections estimator on 3D scenes: with
//! elevations, with exact altitudes, and with 30 % of the range sums
//! missing. The RMSE must meet the Cramér–Rao bound and the reported
//! covariance must describe the spread of the estimates.
//!
//! Tolerances. The error pooled over targets is dominated by a few
//! poorly determined directions, so its statistics spread more than the
//! number of coordinates suggests: over 12 disjoint blocks of 400 seeds
//! the standard deviation of RMSE/√CRLB was 3.5 % (elevation), 1.5 %
//! (exact altitude) and 2.7 % (missing), and of the covariance ratio
//! 7.0 %, 3.0 % and 5.5 %. With 4000 runs these shrink by √10, to at
//! most 1.1 % and 2.2 %: ±5 % and ±10 % are then ≥ 4.5 standard
//! deviations, so a failure means a defect, not bad luck.

use ctls_radar::{AltitudeMode, LocateOptions, Scenario, locate};

const RUNS: u64 = 4000;

struct Outcome {
    /// RMSE over runs and targets / √(mean trace of the bound).
    rmse_ratio: f64,
    /// Mean reported position covariance trace / Monte Carlo trace.
    covariance_ratio: f64,
}

fn run(s: &Scenario, first_seed: u64) -> Outcome {
    let crlb = s.crlb().expect("identifiable");
    let truth = s.effective_truth();
    let np = truth.positions.len();
    let bound: f64 = (0..np).map(|p| crlb.position(p).trace()).sum();
    let (mut sq, mut reported) = (0.0, 0.0);
    let mut errors = vec![Vec::new(); np];
    for seed in first_seed..first_seed + RUNS {
        let case = s.observe(seed).expect("valid");
        let est = locate(&case, &LocateOptions::default()).expect("solvable");
        assert!(est.report.converged, "seed {seed}");
        let cov = est.covariance.as_ref().expect("identifiable");
        for p in 0..np {
            let e = est.state.positions[p] - truth.positions[p];
            sq += e.norm_squared();
            errors[p].push(e);
            reported += cov.position(p).trace();
        }
    }
    let n = RUNS as f64;
    // Monte Carlo covariance trace about the sample mean.
    let mc: f64 = errors
        .iter()
        .map(|v| {
            let mean = v.iter().fold(nalgebra::Vector3::zeros(), |a, e| a + e) / n;
            v.iter().map(|e| (e - mean).norm_squared()).sum::<f64>() / (n - 1.0)
        })
        .sum();
    Outcome {
        rmse_ratio: (sq / n / bound).sqrt(),
        covariance_ratio: reported / n / mc,
    }
}

fn check(name: &str, s: &Scenario) {
    let o = run(s, 1);
    eprintln!(
        "{name}: RMSE/√CRLB {:.4}, reported/MC covariance {:.4}",
        o.rmse_ratio, o.covariance_ratio
    );
    assert!(
        (o.rmse_ratio - 1.0).abs() < 0.05,
        "{name}: RMSE/√CRLB {:.4}",
        o.rmse_ratio
    );
    assert!(
        (o.covariance_ratio - 1.0).abs() < 0.10,
        "{name}: reported/MC covariance {:.4}",
        o.covariance_ratio
    );
}

#[test]
fn three_dimensional_scene_with_elevations_meets_the_bound() {
    check("3D, elevation", &Scenario::paper_3d());
}

#[test]
fn three_dimensional_scene_with_exact_altitudes_meets_the_bound() {
    let s = Scenario::paper_3d().with_heights(None, AltitudeMode::Exact);
    check("3D, exact altitude", &s);
}

#[test]
fn three_dimensional_scene_with_missing_range_sums_meets_the_bound() {
    let s = Scenario::paper_3d().with_missing_rate(0.3);
    let missing: usize = s.missing.iter().flatten().filter(|&&m| m).count();
    let total = s.missing.iter().map(Vec::len).sum::<usize>();
    // The fixed pattern has 30 % ± a few of its 80 entries missing.
    assert!((18..=30).contains(&missing), "{missing} of {total}");
    check("3D, elevation, 30 % missing", &s);
}
