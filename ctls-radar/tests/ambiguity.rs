//! The near-ambiguity rule: a target whose mirror image across the
//! sensors' line fits within Δcost 10.83 is not answered with confidence
//! (docs/radar.md §8).

use ctls_radar::{LocateOptions, MIRROR_COST_THRESHOLD, RadarError, Scenario, locate};

#[test]
fn near_collinear_transmitters_are_not_answered_with_confidence() {
    let scenario = Scenario::near_line(0.0);
    for seed in 1..=10 {
        let obs = scenario.observe(seed).expect("valid");
        match locate(&obs, &LocateOptions::default()) {
            Err(RadarError::Ambiguous { cost_increase, .. }) => {
                assert!(
                    (0.0..MIRROR_COST_THRESHOLD).contains(&cost_increase),
                    "{cost_increase}"
                );
            }
            other => panic!("seed {seed}: expected an ambiguity error, got {other:?}"),
        }
    }
}

#[test]
fn allowed_ambiguity_reports_both_images_and_a_covariance_that_spans_them() {
    let scenario = Scenario::near_line(0.0);
    let obs = scenario.observe(3).expect("valid");
    let mut options = LocateOptions::default();
    options.allow_ambiguous = true;
    let est = locate(&obs, &options).expect("answers under allow_ambiguous");
    // Every target is mirrored: with per-target azimuth biases only the
    // range sums place it, and they see both images alike.
    assert_eq!(est.ambiguities.len(), obs.target_count());
    let cov = est.covariance.as_ref().expect("covariance");
    for a in &est.ambiguities {
        let p = a.target;
        assert!((0.0..MIRROR_COST_THRESHOLD).contains(&a.cost_increase));
        let here = est.state.positions[p];
        let truth = scenario.truth.positions[p];
        // One of the two images is the truth (to the noise).
        let nearer = (here - truth).norm().min((a.alternative - truth).norm());
        assert!(
            nearer < 50.0,
            "target {p}: neither image is near the truth ({nearer} m)"
        );
        // The covariance holds at least the other image's share of the
        // spread, w·|d|² along d with w = 1/(1 + e^{Δ/2}).
        let d = a.alternative - here;
        let w = 1.0 / (1.0 + (0.5 * a.cost_increase).exp());
        let along = (d.transpose() * cov.position(p) * d)[(0, 0)] / d.norm_squared();
        assert!(
            along >= 0.999 * w * d.norm_squared(),
            "target {p}: variance along the images {along} m² < {} m²",
            w * d.norm_squared()
        );
        // Kilometres apart, so nothing like centimetres.
        assert!(d.norm() > 1_000.0 && along.sqrt() > 0.05 * d.norm());
    }
}

/// Illuminators a few hundred metres off the line: the images differ by
/// hundreds of metres in range sums measured to centimetres, so nothing is
/// flagged and the estimate reaches the bound.
#[test]
fn transmitters_off_the_line_are_solved_to_the_bound() {
    let scenario = Scenario::near_line(300.0);
    let crlb = scenario.crlb().expect("identifiable");
    let np = scenario.truth.positions.len();
    // Per run, the mean over targets of ‖e‖²/tr CRLB: 1 in expectation for
    // an efficient estimator. Its mean over 200 seeded runs is checked
    // within four standard errors estimated from the same runs (a false
    // alarm once in 16 000 if the runs were normal).
    let runs = 200;
    let ratios: Vec<f64> = (0..runs)
        .map(|seed| {
            let obs = scenario.observe(1_000 + seed).expect("valid");
            let est = locate(&obs, &LocateOptions::default()).expect("solved, not ambiguous");
            assert!(est.ambiguities.is_empty());
            (0..np)
                .map(|p| {
                    (est.state.positions[p] - scenario.truth.positions[p]).norm_squared()
                        / crlb.position(p).trace()
                })
                .sum::<f64>()
                / np as f64
        })
        .collect();
    let n = runs as f64;
    let mean = ratios.iter().sum::<f64>() / n;
    let se = (ratios.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / (n - 1.0) / n).sqrt();
    assert!((mean - 1.0).abs() < 4.0 * se, "mean ‖e‖²/tr CRLB = {mean} ± {se}");
}

/// The paper's scenario is far from any mirror degeneracy: no draw is
/// flagged.
#[test]
fn paper_cases_are_never_flagged() {
    let scenario = Scenario::paper();
    for seed in 0..100 {
        let obs = scenario.observe(seed).expect("valid");
        let est = locate(&obs, &LocateOptions::default()).expect("paper cases are solved");
        assert!(est.ambiguities.is_empty());
    }
}

/// `ctls-radar ARGS` with `stdin` as its standard input.
fn cli(args: &[&str], stdin: &str) -> std::process::Output {
    use std::io::Write as _;
    use std::process::{Command, Stdio};
    let mut child = Command::new(env!("CARGO_BIN_EXE_ctls-radar"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawns");
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(stdin.as_bytes())
        .expect("writes");
    child.wait_with_output().expect("runs")
}

/// The command line: exit 2 with one line naming the target and the
/// mirror image; under `--allow-ambiguous`, `ambiguous` and `alternative`.
#[test]
fn the_command_line_refuses_or_flags_the_near_collinear_case() {
    let obs = Scenario::near_line(0.0).observe(7).expect("valid");
    let ids = vec![None; obs.target_count()];
    let case = ctls_radar::io::case_json(&obs, &ids, ctls_radar::io::RangeForm::RangeSums);
    let text = serde_json::to_string(&case).expect("serialises");
    let refused = cli(&["locate", "-"], &text);
    assert_eq!(refused.status.code(), Some(2));
    assert!(refused.stdout.is_empty());
    let message = String::from_utf8(refused.stderr).expect("utf-8");
    assert_eq!(message.lines().count(), 1, "{message}");
    assert!(
        message.starts_with("error: not identifiable: targets[0]: its mirror image across"),
        "{message}"
    );

    let flagged = cli(&["locate", "--allow-ambiguous", "-"], &text);
    assert_eq!(
        flagged.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&flagged.stderr)
    );
    let out: serde_json::Value = serde_json::from_slice(&flagged.stdout).expect("json");
    for t in out["targets"].as_array().expect("targets") {
        assert_eq!(t["ambiguous"], serde_json::Value::Bool(true));
        let increase = t["alternative"]["cost_increase"].as_f64().expect("cost_increase");
        assert!((0.0..MIRROR_COST_THRESHOLD).contains(&increase));
        let there = &t["alternative"]["position"];
        let d = [
            there[0].as_f64().expect("x") - t["position"][0].as_f64().expect("x"),
            there[1].as_f64().expect("y") - t["position"][1].as_f64().expect("y"),
        ];
        let c = &t["covariance"];
        let along = (0..2)
            .map(|i| {
                (0..2)
                    .map(|j| d[i] * c[i][j].as_f64().expect("c") * d[j])
                    .sum::<f64>()
            })
            .sum::<f64>()
            / (d[0] * d[0] + d[1] * d[1]);
        // Kilometres apart, and the covariance says so.
        assert!(along.sqrt() > 0.05 * d[0].hypot(d[1]), "{along}");
    }
    // A case that is not ambiguous is written as in version 1.
    let plain = Scenario::paper().observe(1).expect("valid");
    let ids = vec![None; plain.target_count()];
    let plain_text = serde_json::to_string(&ctls_radar::io::case_json(
        &plain,
        &ids,
        ctls_radar::io::RangeForm::RangeSums,
    ))
    .expect("serialises");
    let out = cli(&["locate", "--allow-ambiguous", "-"], &plain_text);
    assert_eq!(out.status.code(), Some(0));
    let written = String::from_utf8(out.stdout).expect("utf-8");
    assert!(!written.contains("ambiguous") && !written.contains("alternative"));
}

/// When the azimuth is not spent on a bias of its own — no azimuth bias,
/// or one common bias for four targets — it tells the images apart (they
/// are tens of degrees apart in bearing, σ_θ = 0.02 rad): the line is no
/// ambiguity then.
#[test]
fn azimuths_decide_when_their_bias_is_not_per_target() {
    use ctls_radar::{AngleBias, BiasModel, RangeBias};
    for azimuth in [AngleBias::None, AngleBias::Common] {
        let scenario =
            Scenario::near_line(0.0).with_bias_model(BiasModel::new(azimuth, RangeBias::PerTransmitter));
        for seed in 1..=10 {
            let obs = scenario.observe(seed).expect("valid");
            let est = locate(&obs, &LocateOptions::default())
                .unwrap_or_else(|e| panic!("{azimuth:?}, seed {seed}: {e}"));
            assert!(est.ambiguities.is_empty());
            for (p, r) in est.state.positions.iter().enumerate() {
                let error = (r - scenario.truth.positions[p]).norm();
                let sigma = est.covariance.as_ref().expect("covariance").position_rms(p);
                assert!(
                    error < 6.0 * sigma,
                    "{azimuth:?}, seed {seed}, target {p}: {error} m, σ {sigma} m"
                );
            }
        }
    }
}

/// Range sums to 30 km on the paper's scenario (σ_τ = 0.1 ms): a re-fit
/// from a target's reflection runs out millions of kilometres and still
/// fits. That is no mirror image but a position the measurements do not
/// bound, and the refusal says so.
#[test]
fn a_target_the_measurements_do_not_bound_is_refused_as_such() {
    let case = cli(&["simulate", "--seed", "1", "--tdoa-std", "1e-4"], "");
    assert_eq!(case.status.code(), Some(0));
    let out = cli(&["locate"], &String::from_utf8_lossy(&case.stdout));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.starts_with("error: not identifiable: targets[0]: its measurements do not bound its position"),
        "{stderr}"
    );
    assert!(!stderr.contains("mirror image"), "{stderr}");
}
