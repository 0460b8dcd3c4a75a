//! The command line on registration cases (`docs/cli.md`, "Biases in
//! practice", "Frames and angle conventions", "Outliers"): tracks and
//! references, geodetic frames and compass angles, the robust loss and the
//! residuals, and their input errors.

mod common;

use common::{assert_invalid, numbers, ok_json, run, with};
use ctls_radar::geodesy::{Enu, Geodetic};
use ctls_radar::io::{
    AngleUnit, AzimuthZero, GeodeticFrame, Presentation, RangeForm, case_json, present_case,
};
use ctls_radar::{ReferenceMode, Scenario};
use serde_json::Value;

/// A window of 3 scans of the 3D paper scene with one reference track, as
/// JSON in the case's own (local, rad, counter-clockwise) conventions.
fn window() -> (Scenario, String) {
    let s = Scenario::paper_3d()
        .tracks(3, 10.0, 5)
        .with_references(1, ReferenceMode::Exact);
    let case = s.observe(11).expect("valid");
    let ids: Vec<Option<String>> = (0..case.target_count()).map(|p| Some(format!("t{p}"))).collect();
    let text = serde_json::to_string(&case_json(&case, &ids, RangeForm::RangeSums)).expect("json");
    (s, text)
}

fn present(text: &str, p: &Presentation) -> String {
    let case = serde_json::from_str(text).expect("case");
    serde_json::to_string(&present_case(case, p).expect("presentable")).expect("json")
}

#[test]
fn tracks_share_their_biases_and_references_are_marked_and_echoed() {
    let (_, text) = window();
    let out = ok_json(&run(&["locate"], &text));
    let targets = out["targets"].as_array().expect("targets");
    assert_eq!(targets.len(), 24);
    for (p, t) in targets.iter().enumerate() {
        let track = format!("track{}", p % 8);
        assert_eq!(t["track"], Value::String(track), "{p}");
        assert_eq!(t["time"].as_f64(), Some((p / 8) as f64 * 10.0), "{p}");
        assert_eq!(t["reference"].as_bool(), (p % 8 == 0).then_some(true), "{p}");
        // Every scan of a track reports its one bias.
        assert_eq!(t["azimuth_bias"], targets[p % 8]["azimuth_bias"], "{p}");
    }
    // An exact reference's position is the given one, with zero variance.
    let given: Value = serde_json::from_str(&text).expect("json");
    assert_eq!(targets[0]["position"], given["targets"][0]["known_position"]);
    assert!(numbers(&targets[0]["covariance"][0]).iter().all(|&v| v == 0.0));
}

#[test]
fn a_geodetic_case_solved_equals_the_same_case_in_enu() {
    let (_, local) = window();
    let rx = Geodetic::new(48.137, 11.575, 519.0);
    let enu = Enu::at(&rx);
    // Covariances in a frame 30 km away: rotated, the positions unchanged.
    let origin = Enu::at(&Geodetic::new(48.4, 11.2, 0.0));
    let geo = present(
        &local,
        &Presentation {
            geodetic: Some(GeodeticFrame {
                solve: enu,
                output: origin,
            }),
            ..Presentation::default()
        },
    );
    let a = ok_json(&run(&["locate"], &local));
    let b = ok_json(&run(&["locate"], &geo));
    let mut worst: f64 = 0.0;
    for (p, (ta, tb)) in a["targets"]
        .as_array()
        .expect("targets")
        .iter()
        .zip(b["targets"].as_array().expect("targets"))
        .enumerate()
    {
        let ra = numbers(&ta["position"]);
        let ra = nalgebra::Vector3::new(ra[0], ra[1], ra[2]);
        let g = numbers(&tb["position"]);
        let rb = enu.from_geodetic(&Geodetic::new(g[0], g[1], g[2]));
        worst = worst.max((ra - rb).norm());
        // position_enu is the same point in the origin's frame.
        let e = numbers(&tb["position_enu"]);
        let back = origin.to_ecef(&nalgebra::Vector3::new(e[0], e[1], e[2]));
        assert!((back - enu.to_ecef(&ra)).norm() < 1e-6, "{p}");
        // The covariance rotated back into the receiver's frame.
        let rot = enu.rotation_to(&origin);
        let cb = nalgebra::Matrix3::from_fn(|i, j| tb["covariance"][i][j].as_f64().expect("number"));
        let ca = nalgebra::Matrix3::from_fn(|i, j| ta["covariance"][i][j].as_f64().expect("number"));
        let d = rot.transpose() * cb * rot - ca;
        assert!(d.amax() <= 1e-9 * ca.amax().max(1e-12), "{p}: {d:?}");
        assert_eq!(ta["azimuth_bias"].as_f64().map(|v| v.abs() < 1.0), Some(true));
    }
    assert!(worst < 1e-6, "geodetic and ENU positions differ by {worst:.3e} m");
    let (ba, bb) = (numbers(&a["range_bias"]), numbers(&b["range_bias"]));
    for (x, y) in ba.iter().zip(&bb) {
        assert!((x - y).abs() < 1e-6, "{x} vs {y}");
    }
}

#[test]
fn a_compass_case_in_degrees_equals_its_radian_twin() {
    let (_, local) = window();
    let mut p = Presentation::default();
    p.angles.unit = AngleUnit::Deg;
    p.angles.azimuth = AzimuthZero::CwFromNorth;
    let compass = present(&local, &p);
    assert!(compass.contains("cw_from_north"));
    let a = ok_json(&run(&["locate"], &local));
    let b = ok_json(&run(&["locate"], &compass));
    for (ta, tb) in a["targets"]
        .as_array()
        .expect("targets")
        .iter()
        .zip(b["targets"].as_array().expect("targets"))
    {
        for (x, y) in numbers(&ta["position"]).iter().zip(numbers(&tb["position"])) {
            assert!((x - y).abs() < 1e-6, "{x} vs {y}");
        }
        // measured = true + bias in each convention: the compass turns the
        // other way, so the bias changes sign; degrees scale it.
        let (ba, bb) = (
            ta["azimuth_bias"].as_f64().expect("bias"),
            tb["azimuth_bias"].as_f64().expect("bias"),
        );
        assert!((bb + ba.to_degrees()).abs() < 1e-9, "{ba} rad vs {bb} deg");
    }
    let (sa, sb) = (
        numbers(&a["diagnostics"]["azimuth_bias_std"]),
        numbers(&b["diagnostics"]["azimuth_bias_std"]),
    );
    for (x, y) in sa.iter().zip(&sb) {
        assert!((y - x.to_degrees()).abs() < 1e-9 * y.abs().max(1.0), "{x} vs {y}");
    }
}

#[test]
fn residuals_are_written_per_measurement_with_nulls_where_missing() {
    let s = Scenario::paper_3d().with_missing_rate(0.3);
    let case = s.observe(3).expect("valid");
    let text = serde_json::to_string(&case_json(&case, &[], RangeForm::RangeSums)).expect("json");
    let out = ok_json(&run(&["locate", "--residuals"], &text));
    let mut sum = 0.0;
    let mut n = 0;
    for (p, t) in out["targets"].as_array().expect("targets").iter().enumerate() {
        let r = &t["residuals"];
        for (m, v) in r["bistatic_range"].as_array().expect("array").iter().enumerate() {
            assert_eq!(v.is_null(), s.missing[p][m], "target {p} range {m}");
            if let Some(v) = v.as_f64() {
                sum += v * v;
                n += 1;
            }
        }
        assert!(r["altitude"].is_null());
        // An azimuth spent on its own bias is fitted exactly.
        assert!(r["azimuth"].as_f64().expect("azimuth").abs() < 1e-6);
        let e = r["elevation"].as_f64().expect("elevation");
        sum += e * e;
        n += 1;
    }
    // Whitened: the squares sum to the reported cost.
    let cost = out["diagnostics"]["cost"].as_f64().expect("cost");
    assert!((sum - cost).abs() < 1e-6 * cost, "{sum} vs {cost} over {n} rows");
}

#[test]
fn simulate_writes_every_registration_feature_and_locate_reads_it() {
    let out = run(
        &[
            "simulate",
            "--scenario",
            "paper",
            "--dim",
            "3",
            "--scans",
            "4",
            "--references",
            "2",
            "--reference-std",
            "15",
            "--ghost-rate",
            "0.05",
            "--geodetic",
            "48.1,11.6,520",
            "--degrees",
            "--compass",
            "--truth",
        ],
        "",
    );
    let case = ok_json(&out);
    assert_eq!(case["frame"]["type"], "geodetic");
    assert_eq!(case["angles"]["unit"], "deg");
    assert_eq!(case["targets"].as_array().expect("targets").len(), 32);
    assert_eq!(case["targets"][9]["track"], "track1");
    assert!(case["targets"][1]["known_position_std"].as_f64() == Some(15.0));
    assert_eq!(case["truth"]["positions"][0].as_array().map(Vec::len), Some(3));
    let text = serde_json::to_string(&case).expect("json");
    for loss in ["huber", "cauchy"] {
        let solved = ok_json(&run(&["locate", "--loss", loss], &text));
        assert_eq!(solved["targets"][0]["reference"], true);
    }
}

const GOOD: &str = r#"{"receiver": [0, 0, 0],
 "transmitters": [[12000, -3500, 100], [-20000, 8000, 300], [5000, 15000, 50], [-8000, -12000, 200]],
 "targets": [{"id": "t1", "track": "a", "time": 0, "azimuth": 0.7853981633974483, "elevation": 0.17496904566568885,
              "bistatic_range": [54026.2, 70747.7, 45290.9, 71513.5]},
             {"id": "r1", "track": "b", "known_position": [10000, 0, 3000], "azimuth": 0.0,
              "bistatic_range": [16000, 43000, 25000, 30000]}],
 "noise": {"azimuth_std": 0.02, "elevation_std": 0.02, "bistatic_range_std": 5.0},
 "bias_model": {"azimuth": "per_track", "range": "none"}}"#;

const GEO: &str = r#"{"frame": {"type": "geodetic"}, "receiver": [48.1, 11.6, 500],
 "transmitters": [[48.2, 11.7, 600], [48.0, 11.5, 700], [48.15, 11.4, 550], [48.05, 11.8, 650]],
 "targets": [{"azimuth": 0.8, "elevation": 0.2, "bistatic_range": [30000, 31000, 32000, 33000]}],
 "noise": {"azimuth_std": 0.02, "elevation_std": 0.02, "bistatic_range_std": 5.0},
 "bias_model": {"azimuth": "none", "range": "none"}}"#;

/// An exact altitude under a geodetic frame is a height above the
/// ellipsoid: the target stays on that surface, and its covariance lies
/// in the surface's tangent plane (none along the normal).
#[test]
fn an_exact_altitude_on_the_ellipsoid_holds_the_target_at_that_height() {
    let out = ok_json(&run(
        &["locate"],
        &with(
            GEO,
            r#""azimuth": 0.8, "#,
            r#""azimuth": 0.8, "altitude": 9000, "#,
        ),
    ));
    let t = &out["targets"][0];
    let g = numbers(&t["position"]);
    assert!((g[2] - 9000.0).abs() < 1e-6, "height {}", g[2]);
    let enu = Enu::at(&Geodetic::new(48.1, 11.6, 500.0));
    let r = enu.from_geodetic(&Geodetic::new(g[0], g[1], g[2]));
    let normal = enu.height(&r).1;
    let c = nalgebra::Matrix3::from_fn(|i, j| t["covariance"][i][j].as_f64().expect("number"));
    let across = normal.dot(&(c * normal));
    assert!(
        across.abs() < 1e-9 * c.trace(),
        "variance across the surface {across:.3e}"
    );
    assert!(c.trace() > 0.0);
}

#[test]
fn registration_bad_inputs_exit_2_with_one_line_naming_the_field() {
    // The base cases are good, and so is a measured height on the
    // ellipsoid.
    ok_json(&run(&["locate"], GOOD));
    ok_json(&run(&["locate"], GEO));
    ok_json(&run(
        &["locate"],
        &with(
            GEO,
            r#""azimuth": 0.8, "#,
            r#""azimuth": 0.8, "altitude": 9000, "altitude_std": 30, "#,
        ),
    ));
    let cases: Vec<(String, &str)> = vec![
        (
            with(GOOD, r#""track": "a", "#, ""),
            "targets[0].track: is required: the bias model is per_track",
        ),
        (
            with(
                GOOD,
                r#""range": "none""#,
                r#""range": "none", "elevation": "per_track""#,
            )
            .replacen(r#""track": "b", "#, "", 1),
            "targets[1].track: is required",
        ),
        (
            with(GOOD, r#""track": "a""#, r#""track": 5"#),
            "targets[0].track: invalid type",
        ),
        (
            with(GOOD, r#""time": 0"#, r#""time": "noon""#),
            "targets[0].time: invalid type",
        ),
        (
            with(GOOD, r#""time": 0"#, r#""time": 1e999"#),
            "targets[0].time: number out of range",
        ),
        (
            with(GOOD, r#""per_track""#, r#""per-track""#),
            "bias_model.azimuth: unknown variant",
        ),
        (
            with(GOOD, "[10000, 0, 3000]", "[10000, 0]"),
            "targets[1].known_position: expected [x, y, z] like the receiver, got 2 values",
        ),
        (
            with(GOOD, "[10000, 0, 3000]", "[10000, 0, 3000, 1]"),
            "targets[1].known_position: expected [x, y, z] like the receiver, got 4 values",
        ),
        (
            with(GOOD, "[10000, 0, 3000]", "[10000, 1e999, 3000]"),
            "targets[1].known_position[1]: number out of range",
        ),
        (
            with(
                GOOD,
                r#""known_position": [10000, 0, 3000]"#,
                r#""known_position_std": 10"#,
            ),
            "targets[1].known_position_std: given without a known_position",
        ),
        (
            with(
                GOOD,
                r#""known_position": [10000, 0, 3000]"#,
                r#""known_position": [10000, 0, 3000], "known_position_std": 0"#,
            ),
            "targets[1].known_position_std: must be a positive",
        ),
        (
            with(GEO, "[48.1, 11.6, 500]", "[91, 11.6, 500]"),
            "receiver: latitude must lie in [−90, 90] degrees, got 91",
        ),
        (
            with(GEO, "[48.1, 11.6, 500]", "[48.1, 400, 500]"),
            "receiver: longitude must lie in [−360, 360] degrees",
        ),
        (
            with(GEO, "[48.2, 11.7, 600]", "[48.2, 11.7]"),
            "transmitters[0]: expected [latitude_deg, longitude_deg, height_m] under a geodetic frame, got 2 values",
        ),
        (
            with(GEO, "[48.0, 11.5, 700]", "[-95, 11.5, 700]"),
            "transmitters[1]: latitude must lie in [−90, 90]",
        ),
        (
            with(GEO, r#""receiver": [48.1, 11.6, 500],"#, ""),
            "receiver: is required under a geodetic frame",
        ),
        (
            with(
                GEO,
                r#"{"type": "geodetic"}"#,
                r#"{"type": "geodetic", "origin": [100, 0, 0]}"#,
            ),
            "frame.origin: latitude must lie in [−90, 90]",
        ),
        (
            with(GEO, r#"{"type": "geodetic"}"#, r#"{"type": "ecef"}"#),
            "frame.type: unknown variant `ecef`",
        ),
        (
            with(
                GEO,
                r#"{"type": "geodetic"}"#,
                r#"{"type": "geodetic", "origin": [48, 11]}"#,
            ),
            "frame.origin: expected [latitude_deg, longitude_deg, height_m] under a geodetic frame, got 2 values",
        ),
        (
            with(GOOD, r#""receiver""#, r#""angles": {"unit": "grad"}, "receiver""#),
            "angles.unit: unknown variant `grad`",
        ),
        (
            with(
                GOOD,
                r#""receiver""#,
                r#""angles": {"azimuth": "cw_from_east"}, "receiver""#,
            ),
            "angles.azimuth: unknown variant `cw_from_east`",
        ),
        (
            with(GOOD, r#""receiver""#, r#""angles": {"units": "deg"}, "receiver""#),
            "angles.units: unknown field; did you mean \"unit\"?",
        ),
        (
            with(GOOD, r#""receiver""#, r#""angles": {"unit": "deg"}, "receiver""#).replacen(
                "0.17496904566568885",
                "120",
                1,
            ),
            "targets[0].elevation: must lie in [−π/2, π/2]",
        ),
    ];
    assert!(cases.len() >= 20, "{}", cases.len());
    for (input, expected) in &cases {
        assert_invalid(input, expected);
    }
    for (args, expected) in [
        (
            vec!["locate", "--loss-scale", "2"],
            "--loss-scale: needs --loss huber or cauchy",
        ),
        (
            vec!["locate", "--loss", "huber", "--loss-scale=-1"],
            "--loss-scale: must be a positive",
        ),
        (
            vec!["locate", "--loss", "tukey"],
            "error: --loss: 'tukey' is not one of linear, huber, cauchy\n",
        ),
        (
            vec!["locate", "--loss", "huber", "--loss-scale", "-1"],
            "error: --loss-scale: must be a positive number, got -1\n",
        ),
        (
            vec!["simulate", "--scenario", "paper", "--scans", "0"],
            "--scans must be at least 1",
        ),
        (
            vec!["simulate", "--scenario", "paper", "--ghost-rate", "2"],
            "--ghost-rate must lie in [0, 1)",
        ),
        (
            vec![
                "simulate",
                "--scenario",
                "paper",
                "--references",
                "1",
                "--reference-std",
                "0",
            ],
            "--reference-std",
        ),
        (
            vec!["simulate", "--scenario", "paper", "--geodetic", "48,11,500"],
            "--geodetic needs --dim 3",
        ),
        (
            vec![
                "simulate",
                "--scenario",
                "paper",
                "--dim",
                "3",
                "--geodetic",
                "95,11,500",
            ],
            "--geodetic: LAT,LON,H",
        ),
    ] {
        let out = run(&args, GOOD);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(expected), "{args:?}: {stderr}");
        // One line, and nothing on standard output.
        assert_eq!(stderr.lines().count(), 1, "{args:?}: {stderr}");
        assert!(out.stdout.is_empty(), "{args:?}");
    }
}

#[test]
fn an_unknown_field_is_named_with_the_key_it_resembles_and_left_out() {
    // `angels` for `angles` (the case in radians either way) and a
    // misspelt per-target σ: each named, and the case solved without them
    // exactly as without the keys.
    let misspelt = with(GOOD, r#""receiver""#, r#""angels": {"unit": "deg"}, "receiver""#).replacen(
        r#""id": "t1","#,
        r#""id": "t1", "azimuth_sd": 0.01,"#,
        1,
    );
    let out = ok_json(&run(&["locate"], &misspelt));
    let clean = ok_json(&run(&["locate"], GOOD));
    let warnings = out["diagnostics"]["warnings"].as_array().expect("warnings");
    let text: Vec<&str> = warnings.iter().filter_map(Value::as_str).collect();
    assert!(
        text.contains(&"angels: unknown field; did you mean \"angles\"?"),
        "{text:?}"
    );
    assert!(
        text.contains(&"targets[0].azimuth_sd: unknown field; did you mean \"azimuth_std\"?"),
        "{text:?}"
    );
    assert_eq!(out["targets"], clean["targets"]);
    // A batch warns on the line that has the key, and only there.
    let batch = format!("{}\n{}\n", GOOD.replace('\n', " "), misspelt.replace('\n', " "));
    let out = run(&["locate", "--batch"], &batch);
    let lines: Vec<Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("a result line"))
        .collect();
    let has = |v: &Value| {
        v["diagnostics"]["warnings"].as_array().is_some_and(|w| {
            w.iter()
                .any(|s| s.as_str().is_some_and(|s| s.starts_with("angels:")))
        })
    };
    assert_eq!((has(&lines[0]), has(&lines[1])), (false, true));
}
