//! The command line on version-2 cases (`docs/cli.md`, "Version 2"): 3D,
//! elevations and altitudes, missing and individually weighted
//! measurements, the mirror rules, and every new input error.

mod common;

use common::{assert_invalid, numbers, ok_json, run, with};
use ctls_radar::io::{RangeForm, case_json};
use ctls_radar::{AltitudeMode, Scenario};
use serde_json::Value;

/// One target at (20 km, 20 km, 5 km), four transmitters on masts, noise
/// free to the rounding of the decimals, no biases.
const GOOD3: &str = r#"{"receiver": [0, 0, 0],
 "transmitters": [[12000, -3500, 100], [-20000, 8000, 300], [5000, 15000, 50], [-8000, -12000, 200]],
 "targets": [{"id": "t1", "azimuth": 0.7853981633974483, "elevation": 0.17496904566568885,
              "bistatic_range": [54026.2, 70747.7, 45290.9, 71513.5]}],
 "noise": {"azimuth_std": 0.02, "elevation_std": 0.02, "bistatic_range_std": 5.0},
 "bias_model": {"azimuth": "none", "range": "none"}}"#;

/// The same target in 2D (z dropped from every position).
const GOOD2: &str = r#"{"receiver": [0, 0],
 "transmitters": [[12000, -3500], [-20000, 8000], [5000, 15000], [-8000, -12000]],
 "targets": [{"id": "t1", "azimuth": 0.7853981633974483, "azimuth_std": 0.01,
              "bistatic_range": [53108.7, 70045.5, 44095.7, 70804.9]}],
 "noise": {"azimuth_std": 0.02, "bistatic_range_std": 5.0},
 "bias_model": {"azimuth": "none", "range": "none"}}"#;

#[test]
fn good_cases_solve() {
    let res = ok_json(&run(&["locate"], GOOD3));
    let p = numbers(&res["targets"][0]["position"]);
    assert_eq!(p.len(), 3);
    for (a, b) in p.iter().zip([20000.0, 20000.0, 5000.0]) {
        // Rounded to 0.1 m, σ 5 m: the estimate is within metres.
        assert!((a - b).abs() < 5.0, "{p:?}");
    }
    let cov = res["targets"][0]["covariance"].as_array().expect("3×3");
    assert_eq!(cov.len(), 3);
    assert_eq!(res["diagnostics"]["warnings"], Value::Array(vec![]));
    let res = ok_json(&run(&["locate"], GOOD2));
    assert_eq!(numbers(&res["targets"][0]["position"]).len(), 2);
    // A missing range sum, an absent azimuth: still solved.
    let case = with(GOOD3, "70747.7", "null");
    let case = with(&case, r#""azimuth": 0.7853981633974483, "#, "");
    let res = ok_json(&run(&["locate"], &case));
    let p = numbers(&res["targets"][0]["position"]);
    assert!(
        (p[0] - 20000.0).abs() < 50.0 && (p[2] - 5000.0).abs() < 200.0,
        "{p:?}"
    );
    // An exact altitude: z is the given one, its variance 0.
    let case = with(
        GOOD3,
        r#""elevation": 0.17496904566568885"#,
        r#""altitude": 5000"#,
    );
    let res = ok_json(&run(&["locate"], &case));
    let t = &res["targets"][0];
    // Exactly the given height, and exactly no variance along z.
    assert_eq!(t["position"][2], serde_json::json!(5000.0));
    assert_eq!(t["covariance"][2], serde_json::json!([0.0, 0.0, 0.0]));
}

#[test]
fn simulated_3d_cases_land_within_the_reported_covariance() {
    for (seed, extra) in [
        (1u64, vec![]),
        (2, vec!["--missing-rate", "0.3", "--noise-spread", "3"]),
        (3, vec!["--no-elevation", "--altitude", "exact"]),
        (
            4,
            vec!["--no-elevation", "--altitude", "measured", "--altitude-std", "20"],
        ),
        (5, vec!["--missing-rate", "0.2", "--ranges"]),
    ] {
        let seed_text = seed.to_string();
        let mut args = vec![
            "simulate",
            "--scenario",
            "paper",
            "--dim",
            "3",
            "--truth",
            "--seed",
            &seed_text,
        ];
        args.extend(&extra);
        let out = run(&args, "");
        assert_eq!(
            out.status.code(),
            Some(0),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let case = String::from_utf8(out.stdout).expect("utf-8");
        let truth: Value = serde_json::from_str(&case).expect("json");
        let res = ok_json(&run(&["locate"], &case));
        assert_eq!(res["diagnostics"]["converged"], Value::Bool(true));
        for (p, t) in res["targets"].as_array().expect("targets").iter().enumerate() {
            let (est, tr) = (numbers(&t["position"]), numbers(&truth["truth"]["positions"][p]));
            let var: f64 = (0..3)
                .map(|k| t["covariance"][k][k].as_f64().expect("variance"))
                .sum();
            let e2: f64 = est.iter().zip(&tr).map(|(a, b)| (a - b) * (a - b)).sum();
            // 3D χ² at 99.99 % is 21.1; the trace bounds the quadratic form
            // from above only loosely, so allow 25 traces.
            assert!(
                e2 <= 25.0 * var + 1e-9,
                "{extra:?} target {p}: error² {e2:.3e}, trace {var:.3e}"
            );
        }
    }
}

#[test]
fn coplanar_sensors_without_elevation_give_the_above_plane_image_with_a_warning() {
    let s = Scenario::paper_3d()
        .with_coplanar_sensors()
        .with_heights(None, AltitudeMode::Absent);
    let case = s.observe(11).expect("valid");
    let ids = vec![None; case.target_count()];
    let text = serde_json::to_string(&case_json(&case, &ids, RangeForm::RangeSums)).expect("writes");
    let res = ok_json(&run(&["locate"], &text));
    let warnings = res["diagnostics"]["warnings"].as_array().expect("warnings");
    assert_eq!(warnings.len(), case.target_count(), "{warnings:?}");
    for (p, t) in res["targets"].as_array().expect("targets").iter().enumerate() {
        let z = numbers(&t["position"])[2];
        assert!(z > 0.0, "target {p} below the plane: {z}");
        assert!((z - s.truth.positions[p].z).abs() < 100.0, "target {p}: z {z}");
        assert!(
            warnings[p]
                .as_str()
                .expect("text")
                .starts_with(&format!("targets[{p}]: its image below"))
        );
        assert!(t.get("ambiguous").is_none());
    }
    let res = ok_json(&run(&["locate", "--allow-ambiguous"], &text));
    for t in res["targets"].as_array().expect("targets") {
        assert_eq!(t["ambiguous"], Value::Bool(true));
        let alt = numbers(&t["alternative"]["position"]);
        assert!(alt[2] < 0.0, "{alt:?}");
        assert!(t["alternative"]["cost_increase"].as_f64().expect("number") >= 0.0);
    }
}

#[test]
fn near_collinear_transmitters_are_refused_or_flagged_on_the_general_path_too() {
    // The ambiguity scenario with one target's azimuth σ of its own: the
    // case takes the detections estimator.
    let sc = Scenario::near_line(0.0);
    let mut s = sc.clone();
    s.range_std[0] *= 2.0;
    let case = s.observe(3).expect("valid");
    let ids = vec![None; case.target_count()];
    let text = serde_json::to_string(&case_json(&case, &ids, RangeForm::RangeSums)).expect("writes");
    let out = run(&["locate"], &text);
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("not identifiable: targets["), "{stderr}");
    assert!(stderr.contains("mirror image"), "{stderr}");
    let res = ok_json(&run(&["locate", "--allow-ambiguous"], &text));
    let flagged = res["targets"]
        .as_array()
        .expect("targets")
        .iter()
        .filter(|t| t["ambiguous"] == Value::Bool(true))
        .count();
    assert!(flagged >= 1);
    // A few hundred metres off the line: solved, nothing flagged.
    let mut s = Scenario::near_line(300.0).clone();
    s.range_std[0] *= 2.0;
    let case = s.observe(3).expect("valid");
    let text = serde_json::to_string(&case_json(&case, &ids, RangeForm::RangeSums)).expect("writes");
    let res = ok_json(&run(&["locate"], &text));
    assert!(
        res["targets"]
            .as_array()
            .expect("t")
            .iter()
            .all(|t| t.get("ambiguous").is_none())
    );
}

#[test]
fn a_transmitter_never_detected_has_no_range_bias() {
    let case = with(
        GOOD3,
        "[54026.2, 70747.7, 45290.9, 71513.5]",
        "[54026.2, null, 45290.9, 71513.5]",
    );
    let case = with(&case, r#""range": "none""#, r#""range": "per_transmitter""#);
    // Two targets so that the three remaining biases are determined.
    let case = with(
        &case,
        "]}],",
        r#"]}, {"azimuth": 2.0, "elevation": 0.3, "bistatic_range": [40000, null, 38000, 30000]},
            {"azimuth": -2.5, "elevation": 0.2, "bistatic_range": [50000, null, 55000, 36000]}],"#,
    );
    let res = ok_json(&run(&["locate"], &case));
    assert_eq!(res["range_bias"][1], Value::Null);
    assert_eq!(res["diagnostics"]["range_bias_std"][1], Value::Null);
    assert!(res["range_bias"][0].is_f64());
    let w = res["diagnostics"]["warnings"].as_array().expect("warnings");
    assert!(
        w.iter().any(|w| w
            .as_str()
            .expect("text")
            .starts_with("transmitters[1] has no range sum")),
        "{w:?}"
    );
}

#[test]
fn batches_mix_version_1_and_version_2_lines() {
    let v1 = with(GOOD2, r#", "azimuth_std": 0.01"#, "");
    let input = format!(
        "{}\n{}\n{}\n",
        v1.replace('\n', " "),
        GOOD3.replace('\n', " "),
        "{}"
    );
    let out = run(&["locate", "--batch", "-"], &input);
    assert_eq!(out.status.code(), Some(2));
    let lines: Vec<Value> = String::from_utf8(out.stdout)
        .expect("utf-8")
        .lines()
        .map(|l| serde_json::from_str(l).expect("json"))
        .collect();
    assert_eq!(lines.len(), 3);
    assert_eq!(numbers(&lines[0]["targets"][0]["position"]).len(), 2);
    assert_eq!(numbers(&lines[1]["targets"][0]["position"]).len(), 3);
    assert!(lines[2]["error"].is_string());
}

#[test]
fn new_bad_inputs_exit_2_with_one_line_naming_the_field() {
    let no_std = with(GOOD3, r#", "bistatic_range_std": 5.0"#, "");
    let cases: Vec<(String, &str)> = vec![
        (
            with(GOOD3, "[5000, 15000, 50]", "[5000, 15000]"),
            "transmitters[2]: expected [x, y, z] like the receiver, got 2 values",
        ),
        (
            with(GOOD3, "[0, 0, 0]", "[0, 0, 0, 0]"),
            "receiver: expected [x, y] or [x, y, z], got 4 values",
        ),
        (
            with(
                &with(GOOD3, r#""receiver": [0, 0, 0],"#, ""),
                "[-20000, 8000, 300]",
                "[-20000, 8000]",
            ),
            "transmitters[1]: expected [x, y, z] like transmitters[0], got 2 values",
        ),
        (
            with(
                GOOD2,
                r#""azimuth_std": 0.01"#,
                r#""elevation": 0.1, "elevation_std": 0.01"#,
            ),
            "targets[0].elevation: an elevation needs a 3D case",
        ),
        (
            with(GOOD2, r#""azimuth_std": 0.01"#, r#""altitude": 100"#),
            "targets[0].altitude: an altitude needs a 3D case",
        ),
        (
            with(
                GOOD3,
                r#""elevation": 0.17496904566568885"#,
                r#""altitude_std": 10"#,
            ),
            "targets[0].altitude_std: given without an altitude",
        ),
        (
            with(
                GOOD3,
                r#""elevation": 0.17496904566568885"#,
                r#""altitude": 5000, "altitude_std": 0"#,
            ),
            "targets[0].altitude_std: must be a positive",
        ),
        (
            with(
                GOOD3,
                r#""elevation": 0.17496904566568885"#,
                r#""altitude": "high""#,
            ),
            "targets[0].altitude: invalid type",
        ),
        (
            with(GOOD3, "0.17496904566568885", "2.0"),
            "targets[0].elevation: must lie in [−π/2, π/2]",
        ),
        (
            with(GOOD3, r#""elevation_std": 0.02, "#, ""),
            "noise.elevation_std: is required: targets[0] has an elevation",
        ),
        (
            with(
                GOOD3,
                r#""elevation": 0.17496904566568885"#,
                r#""elevation_std": 0.01"#,
            ),
            "targets[0].elevation_std: given without an elevation",
        ),
        (
            with(
                GOOD3,
                r#""azimuth": 0.7853981633974483"#,
                r#""azimuth_std": 0.01"#,
            ),
            "targets[0].azimuth_std: given without an azimuth",
        ),
        (
            with(GOOD2, r#""azimuth_std": 0.01"#, r#""azimuth_std": -1"#),
            "targets[0].azimuth_std: must be a positive",
        ),
        (
            with(GOOD3, r#""elevation_std": 0.02"#, r#""elevation_std": 0"#),
            "noise.elevation_std: must be a positive",
        ),
        (
            with(GOOD3, ", 71513.5]", ", null, 71513.5, null]"),
            "targets[0].bistatic_range: expected 4 values (one per transmitter, null where missing), got 6",
        ),
        (
            with(
                GOOD3,
                r#""bistatic_range": ["#,
                r#""bistatic_range_std": [1, 2], "bistatic_range": ["#,
            ),
            "targets[0].bistatic_range_std: expected 4 values",
        ),
        (
            with(
                GOOD3,
                r#""bistatic_range": ["#,
                r#""bistatic_range_std": [1, 0, null, 1], "bistatic_range": ["#,
            ),
            "targets[0].bistatic_range_std[1]: must be a positive",
        ),
        (
            with(
                GOOD3,
                r#""bistatic_range": ["#,
                r#""tdoa_std": [-1e-9, null, null, null], "bistatic_range": ["#,
            ),
            "targets[0].tdoa_std[0]: must be a positive",
        ),
        (
            with(
                GOOD3,
                r#""bistatic_range": ["#,
                r#""tdoa_std": [1e-9, null, null, null], "bistatic_range_std": [1, null, null, null], "bistatic_range": ["#,
            ),
            "targets[0]: give bistatic_range_std or tdoa_std, not both",
        ),
        (
            with(
                &no_std,
                r#""bistatic_range": ["#,
                r#""bistatic_range_std": [1, 1, null, 1], "bistatic_range": ["#,
            ),
            "noise: bistatic_range_std or tdoa_std is required: targets[0]'s range sum 2",
        ),
        (
            with(
                GOOD2,
                r#""range": "none""#,
                r#""range": "none", "elevation": "per_target""#,
            ),
            "bias_model.elevation: a 2D case has no elevations",
        ),
        (
            with(
                GOOD3,
                r#""range": "none""#,
                r#""range": "none", "elevation": "per-target""#,
            ),
            "bias_model.elevation: unknown variant",
        ),
        (
            with(
                &with(
                    GOOD3,
                    "[54026.2, 70747.7, 45290.9, 71513.5]",
                    "[null, null, null, null]",
                ),
                r#""azimuth": 0.7853981633974483, "#,
                "",
            ),
            "not identifiable: targets[0]: 1 measurement(s) bear on its 3 position unknowns (0 of 4 range sums, \
             no azimuth, an elevation, no altitude)",
        ),
        (
            with(
                &with(
                    GOOD2,
                    "[53108.7, 70045.5, 44095.7, 70804.9]",
                    "[53108.7, null, null, null]",
                ),
                r#""azimuth": "none""#,
                r#""azimuth": "per_target""#,
            ),
            "not identifiable: targets[0]: 1 measurement(s) bear on its 2 position unknowns (1 of 4 range sums, \
             an azimuth spent on its own bias)",
        ),
        (
            with(
                &with(GOOD2, r#""range": "none""#, r#""range": "per_transmitter""#),
                "70045.5",
                "null",
            ),
            "not identifiable: 4 measurements for 5 unknowns",
        ),
        (
            with(
                GOOD3,
                r#""bistatic_range": [54026.2, 70747.7"#,
                r#""tdoa": [1e-5, 1e999"#,
            ),
            "targets[0].tdoa[1]: number out of range",
        ),
        (
            with(GOOD3, "70747.7", r#""far""#),
            "targets[0].bistatic_range[1]: invalid type",
        ),
        (
            with(
                GOOD3,
                r#""elevation": 0.17496904566568885"#,
                r#""elevation": 0.1, "elevation_std": "0.1""#,
            ),
            "targets[0].elevation_std: invalid type",
        ),
        (
            with(
                GOOD3,
                r#""elevation": 0.17496904566568885"#,
                r#""altitude": 1e999"#,
            ),
            "targets[0].altitude: number out of range",
        ),
        (
            with(GOOD3, "100]", "1e999]"),
            "transmitters[0][2]: number out of range",
        ),
    ];
    assert!(cases.len() >= 25, "{}", cases.len());
    for (input, expected) in &cases {
        assert_invalid(input, expected);
    }
    // The paper's pipeline cannot take a version-2 case, and says why.
    let out = run(&["locate", "--estimator", "pipeline"], GOOD3);
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("the paper's pipeline needs a 2D case") && stderr.contains("3D positions"),
        "{stderr}"
    );
    // simulate's new arguments are checked too.
    for args in [
        vec!["simulate", "--scenario", "paper", "--dim", "4"],
        vec!["simulate", "--scenario", "paper", "--missing-rate", "1.5"],
        vec!["simulate", "--scenario", "paper", "--altitude", "exact"],
        vec![
            "simulate",
            "--scenario",
            "paper",
            "--dim",
            "3",
            "--altitude-std",
            "-3",
            "--altitude",
            "measured",
        ],
        vec!["simulate", "--scenario", "paper", "--noise-spread", "0.5"],
    ] {
        let out = run(&args, "");
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(out.stdout.is_empty());
    }
}
