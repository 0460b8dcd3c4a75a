//! The golden test: the bytes `ctls-radar locate --batch` writes for
//! seeded cases, checked against hashes kept in `tests/golden/`.
//!
//! Every statement in the project that a change leaves results
//! "bit-identical" rests on this test. The cases are simulated by the
//! binary itself (`simulate`), so the chain simulate → parse → solve →
//! write is covered; each output line is hashed (64-bit FNV-1a, enough to
//! see any change, not a checksum against tampering) so that a failure
//! names the case that moved. A change that is *meant* to move results
//! regenerates them with `CTLS_GOLDEN_BLESS=1 cargo test --release -p
//! ctls-radar --test golden`, says why in its commit, and shows with
//! `ctls-bench rounding --base <previous build>` that every case it moves
//! beyond 1e-9 relative is one that a one-ulp nudge of its inputs moves
//! as far (docs/results.md, "Rounding").

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ctls-radar"))
}

fn golden_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden")
}

/// 64-bit FNV-1a.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

fn run(args: &[&str], stdin: Option<&[u8]>) -> Vec<u8> {
    use std::io::Write as _;
    let mut cmd = bin();
    cmd.args(args)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
    let mut child = cmd.spawn().expect("spawns");
    {
        let mut input = child.stdin.take().expect("stdin");
        if let Some(bytes) = stdin {
            input.write_all(bytes).expect("writes");
        }
    }
    let out = child.wait_with_output().expect("runs");
    // 0: every case converged; 1: some did not; 2: some case was refused
    // (its line says why). Each is a result, hashed too.
    assert!(
        matches!(out.status.code(), Some(0..=2)) && !out.stdout.is_empty(),
        "ctls-radar {args:?}: {:?}: {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    out.stdout
}

/// The simulated cases of `seeds`, as one JSON Lines input.
fn simulate(scenario_args: &[&str], seeds: std::ops::RangeInclusive<u64>) -> Vec<u8> {
    let mut lines = Vec::new();
    for seed in seeds {
        let seed = seed.to_string();
        let mut args = vec!["simulate"];
        args.extend_from_slice(scenario_args);
        args.extend_from_slice(&["--seed", &seed]);
        let case = run(&args, None);
        lines.extend_from_slice(case.trim_ascii_end());
        lines.push(b'\n');
    }
    lines
}

/// One hash per output line, as text: `<hash> <what>`.
fn hashes(label: &str, output: &[u8]) -> String {
    let mut text = String::new();
    for (i, line) in output
        .split(|&b| b == b'\n')
        .filter(|l| !l.is_empty())
        .enumerate()
    {
        writeln!(text, "{:016x} {label} {}", fnv1a(line), i + 1).expect("writes");
    }
    text
}

fn check(name: &str, actual: &str) {
    let path = golden_dir().join(name);
    if std::env::var_os("CTLS_GOLDEN_BLESS").is_some() {
        std::fs::create_dir_all(golden_dir()).expect("creates tests/golden");
        std::fs::write(&path, actual).expect("writes the golden file");
        return;
    }
    let expected = std::fs::read_to_string(&path).expect("reads the golden file");
    let moved: Vec<&str> = expected
        .lines()
        .zip(actual.lines())
        .filter(|(e, a)| e != a)
        .map(|(e, _)| e)
        .collect();
    assert_eq!(
        expected.lines().count(),
        actual.lines().count(),
        "{name}: number of output lines changed"
    );
    assert!(
        moved.is_empty(),
        "{name}: {} of {} outputs changed, first: {:?}",
        moved.len(),
        expected.lines().count(),
        &moved[..moved.len().min(5)]
    );
}

/// 200 paper cases through every estimator of the command line.
#[test]
fn paper_cases_are_bit_identical() {
    let input = simulate(&["--scenario", "paper"], 1..=200);
    let mut all = hashes("input", &input);
    for (label, extra) in [
        ("default", &[][..]),
        ("pipeline", &["--estimator", "pipeline"][..]),
        ("ml", &["--estimator", "ml"][..]),
        ("paper", &["--paper"][..]),
        (
            "eliminate-range",
            &["--estimator", "pipeline", "--refinement", "eliminate-range"][..],
        ),
    ] {
        let mut args = vec!["locate", "--batch", "--jobs", "2"];
        args.extend_from_slice(extra);
        args.push("-");
        all.push_str(&hashes(label, &run(&args, Some(&input))));
    }
    check("paper.txt", &all);
}

/// Harder cases: high noise (where the pipeline's stages and fallbacks
/// are exercised) and a large random scenario (P = 1000, the Schur path
/// at scale).
#[test]
fn hard_and_large_cases_are_bit_identical() {
    let noisy = simulate(&["--scenario", "paper", "--tdoa-std", "1e-5"], 1..=50);
    let mut all = hashes("noisy-input", &noisy);
    all.push_str(&hashes(
        "noisy-default",
        &run(&["locate", "--batch", "--jobs", "2", "-"], Some(&noisy)),
    ));
    all.push_str(&hashes(
        "noisy-pipeline",
        &run(
            &["locate", "--batch", "--estimator", "pipeline", "-"],
            Some(&noisy),
        ),
    ));
    let random = simulate(
        &["--scenario", "random", "--transmitters", "6", "--targets", "12"],
        1..=30,
    );
    all.push_str(&hashes("random-input", &random));
    all.push_str(&hashes(
        "random-default",
        &run(&["locate", "--batch", "-"], Some(&random)),
    ));
    let large = simulate(&["--scenario", "random", "--targets", "1000"], 7..=7);
    all.push_str(&hashes("large-input", &large));
    all.push_str(&hashes("large-default", &run(&["locate", "-"], Some(&large))));
    all.push_str(&hashes(
        "large-pipeline",
        &run(&["locate", "--estimator", "pipeline", "-"], Some(&large)),
    ));
    check("hard.txt", &all);
}

/// Version-2 cases: 3D with and without elevations (ground sites, whose
/// mirror images are warned about), missing and individually weighted
/// range sums, a geodetic frame with compass degrees and residuals,
/// tracks with references (2D priors, 3D exact altitudes), and ghosts
/// under the robust losses.
#[test]
fn general_cases_are_bit_identical() {
    /// A family: its name, `simulate` options, seeds and `locate` options.
    type Set = (
        &'static str,
        &'static [&'static str],
        std::ops::RangeInclusive<u64>,
        &'static [&'static [&'static str]],
    );
    const SETS: &[Set] = &[
        ("3d", &["--dim", "3"], 1..=20, &[&[]]),
        (
            "3d-ground",
            &["--dim", "3", "--coplanar", "--no-elevation"],
            1..=10,
            &[&[], &["--allow-ambiguous"]],
        ),
        (
            "missing",
            &["--missing-rate", "0.2", "--noise-spread", "3"],
            1..=20,
            &[&[]],
        ),
        (
            "geodetic",
            &[
                "--dim",
                "3",
                "--geodetic",
                "52.2,21.0,110",
                "--degrees",
                "--compass",
            ],
            1..=10,
            &[&["--residuals"]],
        ),
        (
            "tracks",
            &["--scans", "4", "--references", "2", "--reference-std", "20"],
            1..=5,
            &[&[]],
        ),
        (
            "tracks-3d",
            &[
                "--dim",
                "3",
                "--altitude",
                "exact",
                "--scans",
                "3",
                "--references",
                "1",
            ],
            1..=5,
            &[&[]],
        ),
        (
            "ghosts",
            &["--ghost-rate", "0.05"],
            1..=10,
            &[&["--loss", "huber"], &["--loss", "cauchy", "--residuals"]],
        ),
    ];
    let mut all = String::new();
    for (name, scenario, seeds, options) in SETS {
        let mut args = vec!["--scenario", "paper"];
        args.extend_from_slice(scenario);
        let input = simulate(&args, seeds.clone());
        all.push_str(&hashes(&format!("{name}-input"), &input));
        for (k, extra) in options.iter().enumerate() {
            let mut args = vec!["locate", "--batch", "--jobs", "2"];
            args.extend_from_slice(extra);
            args.push("-");
            all.push_str(&hashes(&format!("{name}-{k}"), &run(&args, Some(&input))));
        }
    }
    check("general.txt", &all);
}
