//! End-to-end tests of the `ctls-radar` binary against the contract
//! (`docs/cli.md`): simulate → locate, batch against single cases, and
//! bad inputs.

mod common;

use assert_cmd::Command;
use common::{assert_invalid, run};
use serde_json::Value;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ctls-radar"))
}

fn simulate(seed: u64, extra: &[&str]) -> String {
    let seed = seed.to_string();
    let mut args = vec!["simulate", "--scenario", "paper", "--seed", seed.as_str()];
    args.extend_from_slice(extra);
    let out = run(&args, "");
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf-8")
}

#[test]
fn simulate_then_locate_lands_within_the_reported_covariance() {
    let mut worst = 0.0f64;
    for seed in 1..=10u64 {
        let case = simulate(seed, &["--truth"]);
        let truth: Value = serde_json::from_str(&case).expect("json");
        let out = run(&["locate", "-"], &case);
        assert_eq!(
            out.status.code(),
            Some(0),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(out.stderr.is_empty());
        let res: Value = serde_json::from_slice(&out.stdout).expect("json");
        assert_eq!(res["diagnostics"]["converged"], Value::Bool(true));
        let targets = res["targets"].as_array().expect("targets");
        assert_eq!(targets.len(), 8);
        for (p, t) in targets.iter().enumerate() {
            assert_eq!(t["id"], Value::String(format!("t{}", p + 1)));
            let pos = &t["position"];
            let tr = &truth["truth"]["positions"][p];
            let e = [
                pos[0].as_f64().expect("x") - tr[0].as_f64().expect("x"),
                pos[1].as_f64().expect("y") - tr[1].as_f64().expect("y"),
            ];
            let c = &t["covariance"];
            let (a, b, d) = (
                c[0][0].as_f64().expect("c"),
                c[0][1].as_f64().expect("c"),
                c[1][1].as_f64().expect("c"),
            );
            let det = a * d - b * b;
            let m = (d * e[0] * e[0] - 2.0 * b * e[0] * e[1] + a * e[1] * e[1]) / det;
            worst = worst.max(m);
        }
        assert_eq!(res["range_bias"].as_array().expect("biases").len(), 10);
    }
    // eᵀC⁻¹e is χ²(2): over 80 target estimates the largest exceeds 25
    // (5σ in 2-D) with probability 80·e^(−12.5) ≈ 3e-4.
    eprintln!("largest whitened squared error over 80 targets: {worst:.2}");
    assert!(worst < 25.0);
}

#[test]
fn file_dash_and_stdin_agree() {
    let case = simulate(7, &[]);
    let path = std::env::temp_dir().join("ctls-radar-cli-case.json");
    std::fs::write(&path, &case).expect("write");
    let from_file = run(&["locate", path.to_str().expect("path")], "");
    let from_dash = run(&["locate", "-"], &case);
    let from_stdin = run(&["locate"], &case);
    assert_eq!(from_file.status.code(), Some(0));
    assert_eq!(from_file.stdout, from_dash.stdout);
    assert_eq!(from_file.stdout, from_stdin.stdout);
}

#[test]
fn batch_matches_single_cases_line_by_line() {
    let cases: Vec<String> = (1..=6).map(|s| simulate(s, &[]).trim().to_string()).collect();
    let mut lines = cases.clone();
    lines.insert(3, r#"{"transmitters": [[0, 0]]"#.to_string());
    let path = std::env::temp_dir().join("ctls-radar-cli-batch.jsonl");
    std::fs::write(&path, lines.join("\n") + "\n").expect("write");
    for jobs in ["1", "2"] {
        let out = run(
            &["locate", "--batch", path.to_str().expect("path"), "--jobs", jobs],
            "",
        );
        // One bad line: the worst exit code is 2, yet every good line is solved.
        assert_eq!(out.status.code(), Some(2));
        let text = String::from_utf8(out.stdout).expect("utf-8");
        let got: Vec<&str> = text.lines().collect();
        assert_eq!(got.len(), 7);
        for (i, line) in got.iter().enumerate() {
            if i == 3 {
                let v: Value = serde_json::from_str(line).expect("json");
                assert!(
                    v["error"]
                        .as_str()
                        .expect("error")
                        .contains("JSON ends too early")
                );
                continue;
            }
            let case = &cases[if i < 3 { i } else { i - 1 }];
            let single = run(&["locate", "-"], case);
            assert_eq!(String::from_utf8(single.stdout).expect("utf-8").trim(), *line);
        }
        let stderr = String::from_utf8(out.stderr).expect("utf-8");
        assert!(stderr.starts_with("line 4: "), "{stderr}");
    }
}

/// The batch is read and solved in chunks: order, line numbers and bad
/// lines (blank, not JSON, not UTF-8) must survive the chunk boundaries.
#[test]
fn long_batches_keep_order_and_line_numbers() {
    let cases: Vec<String> = (1..=3).map(|s| simulate(s, &[]).trim().to_string()).collect();
    let singles: Vec<String> = cases
        .iter()
        .map(|c| {
            let out = run(&["locate", "-"], c);
            String::from_utf8(out.stdout).expect("utf-8").trim().to_string()
        })
        .collect();
    let n = 600;
    let (bad_utf8, not_json) = (10, 520);
    let mut input: Vec<u8> = Vec::new();
    for i in 0..n {
        match i {
            _ if i == bad_utf8 => input.extend_from_slice(b"{\xff\xfe}"),
            _ if i == not_json => input.extend_from_slice(b"not json"),
            _ => input.extend_from_slice(cases[i % 3].as_bytes()),
        }
        input.extend_from_slice(if i % 2 == 0 { b"\n" } else { b"\r\n" });
    }
    let out = bin()
        .args(["locate", "--batch", "-", "--jobs", "2"])
        .write_stdin(input)
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(2));
    let text = String::from_utf8(out.stdout).expect("utf-8");
    let got: Vec<&str> = text.lines().collect();
    assert_eq!(got.len(), n);
    for (i, line) in got.iter().enumerate() {
        if i == bad_utf8 || i == not_json {
            let v: Value = serde_json::from_str(line).expect("json");
            assert!(v["error"].is_string(), "line {}: {line}", i + 1);
        } else {
            assert_eq!(*line, singles[i % 3], "line {}", i + 1);
        }
    }
    let stderr = String::from_utf8(out.stderr).expect("utf-8");
    let reported: Vec<&str> = stderr.lines().collect();
    assert_eq!(reported.len(), 2, "{stderr}");
    assert!(
        reported[0].starts_with("line 11: input: the line is not UTF-8"),
        "{stderr}"
    );
    assert!(reported[1].starts_with("line 521: "), "{stderr}");
}

#[test]
fn estimators_and_options_are_selectable() {
    let case = simulate(2, &["--ranges", "--truth"]);
    let truth: Value = serde_json::from_str(&case).expect("json");
    let truth_x = truth["truth"]["positions"][0][0].as_f64().expect("x");
    for args in [
        vec!["locate", "--estimator", "default"],
        vec!["locate", "--estimator", "pipeline"],
        vec!["locate", "--estimator", "ml"],
        vec!["locate", "--doa-form", "tan", "--weighting", "frobenius"],
        vec!["locate", "--refinement", "eliminate-range", "--no-fallback"],
        vec!["locate", "--paper"],
    ] {
        let out = run(&args, &case);
        assert_eq!(
            out.status.code(),
            Some(0),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: Value = serde_json::from_slice(&out.stdout).expect("json");
        let x = v["targets"][0]["position"][0].as_f64().expect("x");
        let sd = v["targets"][0]["covariance"][0][0].as_f64().expect("var").sqrt();
        // Each estimator lands within 5 of its own reported standard
        // deviations of the truth (σ ≈ 2 cm here; a 5σ miss of one of six
        // estimators has probability 3e-6, and the seed is fixed).
        assert!(
            (x - truth_x).abs() < 5.0 * sd,
            "{args:?}: {x} against {truth_x}, σ {sd}"
        );
    }
}

#[test]
fn a_result_that_did_not_converge_exits_1() {
    // At σ_τ = 10⁵ ns (30 km of range-sum noise) the pipeline alone does
    // not converge on this seed (nor on any of the first eight): the result
    // is still written, marked as not converged, and the exit code is 1.
    let case = simulate(1, &["--tdoa-std", "1e-4"]);
    let out = run(&["locate", "--estimator", "pipeline", "--no-fallback"], &case);
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).expect("a result is still written");
    assert_eq!(v["diagnostics"]["converged"], Value::Bool(false));
    assert_eq!(v["targets"].as_array().expect("targets").len(), 8);
}

const GOOD: &str = r#"{"receiver": [0, 0], "transmitters": [[12000, -3500], [-20000, 8000], [5000, 15000], [-8000, -12000]],
 "targets": [{"id": "t1", "azimuth": 0.7853981633974483, "bistatic_range": [53108.7, 70045.5, 44095.7, 70804.9]}],
 "noise": {"azimuth_std": 0.02, "bistatic_range_std": 5.0}, "bias_model": {"azimuth": "none", "range": "none"}}"#;

#[test]
fn the_reference_case_is_good() {
    let out = run(&["locate"], GOOD);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Replaces the first occurrence of `from` in the good case.
fn good_with(from: &str, to: &str) -> String {
    assert!(GOOD.contains(from), "{from}");
    GOOD.replacen(from, to, 1)
}

#[test]
fn bad_inputs_exit_2_with_one_line_naming_the_cause() {
    let paper = simulate(1, &[]);
    let collinear = {
        let v: Value = serde_json::from_str(&paper).expect("json");
        let mut v = v;
        for (i, q) in v["transmitters"]
            .as_array_mut()
            .expect("tx")
            .iter_mut()
            .enumerate()
        {
            *q = serde_json::json!([1000.0 + 3000.0 * i as f64, 0.0]);
        }
        v.to_string()
    };
    let too_few = {
        let mut v: Value = serde_json::from_str(&paper).expect("json");
        v["transmitters"].as_array_mut().expect("tx").truncate(2);
        for t in v["targets"].as_array_mut().expect("targets") {
            t["tdoa"].as_array_mut().expect("tdoa").truncate(2);
        }
        v.to_string()
    };
    let cases: Vec<(String, &str)> = vec![
        ("".into(), "JSON ends too early"),
        ("not json".into(), "expected"),
        (GOOD[..60].into(), "JSON ends too early"),
        (
            "[]".into(),
            "input: invalid type: sequence, expected a JSON object",
        ),
        ("42".into(), "input: invalid type"),
        (format!("{GOOD} x"), "trailing characters"),
        (
            good_with(
                r#""transmitters": [[12000, -3500], [-20000, 8000], [5000, 15000], [-8000, -12000]],"#,
                "",
            ),
            "missing field `transmitters`",
        ),
        (
            good_with(
                r#""noise": {"azimuth_std": 0.02, "bistatic_range_std": 5.0}, "#,
                "",
            ),
            "missing field `noise`",
        ),
        (
            good_with(r#""azimuth_std": 0.02, "#, ""),
            "noise.azimuth_std: is required: targets[0] has an azimuth without its own azimuth_std",
        ),
        (
            good_with(r#", "bistatic_range_std": 5.0"#, ""),
            "noise: bistatic_range_std or tdoa_std is required",
        ),
        (
            good_with(
                r#""bistatic_range_std": 5.0"#,
                r#""bistatic_range_std": 5.0, "tdoa_std": 1e-9"#,
            ),
            "noise: give bistatic_range_std or tdoa_std, not both",
        ),
        (
            good_with("[12000, -3500]", "[12000, -3500, 7]"),
            "transmitters[0]: expected [x, y] like the receiver, got 3 values",
        ),
        (
            good_with(
                "[[12000, -3500], [-20000, 8000], [5000, 15000], [-8000, -12000]]",
                "[]",
            ),
            "transmitters: at least one transmitter",
        ),
        (
            good_with(r#""transmitters": "#, r#""transmitters": "many", "x": "#),
            "transmitters: invalid type",
        ),
        (
            good_with(r#", "bistatic_range": [53108.7, 70045.5, 44095.7, 70804.9]"#, ""),
            "targets[0]: bistatic_range or tdoa is required",
        ),
        (
            good_with(
                r#""bistatic_range": [53108.7"#,
                r#""tdoa": [1e-5, 1e-5, 1e-5, 1e-5], "bistatic_range": [53108.7"#,
            ),
            "targets[0]: give bistatic_range or tdoa, not both",
        ),
        (
            good_with(", 70804.9]", "]"),
            "targets[0].bistatic_range: expected 4 values",
        ),
        (
            good_with(
                r#""bistatic_range": [53108.7, 70045.5, 44095.7, 70804.9]"#,
                r#""tdoa": [1e-5, 2e-5]"#,
            ),
            "targets[0].tdoa: expected 4 values",
        ),
        (
            good_with("0.7853981633974483", r#""0.785""#),
            "targets[0].azimuth: invalid type",
        ),
        (good_with("0.7853981633974483", "NaN"), "targets[0].azimuth"),
        (good_with("53108.7", "Infinity"), "targets[0].bistatic_range"),
        (good_with("53108.7", "1e999"), "targets[0].bistatic_range"),
        (
            good_with(r#""id": "t1""#, r#""id": 17"#),
            "targets[0].id: invalid type",
        ),
        (
            good_with(r#""azimuth_std": 0.02"#, r#""azimuth_std": 0"#),
            "noise.azimuth_std: must be a positive",
        ),
        (
            good_with(r#""bistatic_range_std": 5.0"#, r#""bistatic_range_std": -5.0"#),
            "noise.bistatic_range_std: must be a positive",
        ),
        (
            good_with(r#""bistatic_range_std": 5.0"#, r#""tdoa_std": -1e-9"#),
            "noise.tdoa_std: must be a positive",
        ),
        (
            good_with(r#""azimuth": "none""#, r#""azimuth": "per-target""#),
            "bias_model.azimuth: unknown variant",
        ),
        (
            good_with(r#""range": "none""#, r#""range": "per_receiver""#),
            "bias_model.range: unknown variant",
        ),
        (
            good_with(r#""noise""#, r#""speed_of_light": 0, "noise""#),
            "speed_of_light: must be a positive",
        ),
        (
            good_with("[0, 0]", "[0]"),
            "receiver: expected [x, y] or [x, y, z], got 1 values",
        ),
        (
            good_with(r#""bias_model": {"#, r#""bias_model": ["none"], "b": {"#),
            "bias_model: invalid type: sequence, expected a JSON object",
        ),
        (
            good_with(r#""targets": [{"id""#, r#""targets": [], "z": [{"id""#),
            "targets: at least one target",
        ),
        (
            good_with(r#""noise": {"#, r#""noise": [1], "n": {"#),
            "noise: invalid type: sequence, expected a JSON object",
        ),
        (too_few, "not identifiable: 24 measurements for 26 unknowns"),
        (collinear, "not identifiable: every transmitter lies on one line"),
    ];
    assert!(cases.len() >= 25);
    for (input, expected) in &cases {
        assert_invalid(input, expected);
    }
}

#[test]
fn simulate_rejects_bad_arguments() {
    for args in [
        vec!["simulate", "--scenario", "paper", "--azimuth-std", "-1"],
        vec!["simulate", "--scenario", "paper", "--tdoa-std", "0"],
        vec!["simulate", "--scenario", "nowhere"],
        vec!["simulate", "--scenario", "random", "--targets", "0"],
    ] {
        let out = run(&args, "");
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(out.stdout.is_empty());
    }
    // Reproducible from its seed.
    assert_eq!(simulate(5, &[]), simulate(5, &[]));
    assert_ne!(simulate(5, &[]), simulate(6, &[]));
}

#[test]
fn crlb_of_a_simulated_case_is_the_scenarios_bound() {
    // The paper scenario's bound from the library, against the one the
    // command computes from the written case and its truth: the case
    // carries its noise levels and bias model, the truth its positions.
    let bound = ctls_radar::Scenario::paper().crlb().expect("bound");
    let case = simulate(4, &["--truth"]);
    let out = run(&["crlb", "-"], &case);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let res: Value = serde_json::from_slice(&out.stdout).expect("json");
    let targets = res["targets"].as_array().expect("targets");
    assert_eq!(targets.len(), 8);
    for (p, t) in targets.iter().enumerate() {
        let rms = t["position_rms"].as_f64().expect("rms");
        assert!(
            (rms / bound.position_rms(p) - 1.0).abs() < 1e-6,
            "target {p}: {rms} against {}",
            bound.position_rms(p)
        );
    }
    for (m, s) in res["range_bias_std"].as_array().expect("stds").iter().enumerate() {
        let s = s.as_f64().expect("std");
        assert!(
            (s / bound.range_bias_std(m).expect("an unknown") - 1.0).abs() < 1e-6,
            "range bias {m}"
        );
    }
    // Without its truth the case has no bound.
    let plain = simulate(4, &[]);
    let out = run(&["crlb", "-"], &plain);
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.starts_with("error: truth:"), "{stderr}");
}
