//! Fuzzing of the input path where coverage-guided fuzzing cannot run (it
//! needs a nightly toolchain; `fuzz/` holds the cargo-fuzz targets for
//! that): arbitrary bytes and mutations of valid simulated cases through
//! the case parser, `locate` on whatever parses, and the command line's
//! batch reader. Whatever the input: a typed error or a finite result,
//! never a panic, never a hang.

use std::io::Write as _;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};

use ctls_radar::io as json;
use ctls_radar::{AltitudeMode, LocateOptions, Scenario, locate};
use proptest::prelude::*;
use proptest::strategy::ValueTree;

/// `cases` cases from a seed fixed in code (`PROPTEST_RNG_SEED` overrides).
fn proptest_config(cases: u32) -> proptest::test_runner::Config {
    let mut config = proptest::test_runner::Config::with_cases(cases);
    if config.rng_seed == proptest::test_runner::RngSeed::Random {
        config.rng_seed = proptest::test_runner::RngSeed::Fixed(20_261_213);
    }
    config
}

/// The simulator's cases (range sums and delays; the paper's and version-2
/// ones: 3D with elevations, missing range sums, exact altitudes, coplanar
/// sensors, per-illuminator noise) as the mutations' seeds.
fn seed_corpus() -> Vec<String> {
    let sc = Scenario::paper();
    let v2 = [
        Scenario::paper_3d().with_missing_rate(0.3),
        Scenario::paper_3d()
            .with_heights(None, AltitudeMode::Exact)
            .with_noise_spread(3.0),
        Scenario::paper_3d()
            .with_coplanar_sensors()
            .with_heights(None, AltitudeMode::Absent),
        Scenario::paper().with_missing_rate(0.2),
    ];
    let detections = v2.into_iter().enumerate().flat_map(|(k, s)| {
        let case = s.observe(k as u64 + 1).expect("valid");
        let ids: Vec<Option<String>> = (0..case.target_count()).map(|p| Some(format!("t{p}"))).collect();
        [
            json::RangeForm::RangeSums,
            json::RangeForm::Delays { speed_of_light: 3e8 },
        ]
        .map(|form| serde_json::to_string(&json::case_json(&case, &ids, form)).expect("json"))
    });
    (1..=4u64)
        .flat_map(|seed| {
            let obs = sc.observe(seed).expect("valid");
            let ids: Vec<Option<String>> = (0..obs.target_count()).map(|p| Some(format!("t{p}"))).collect();
            [
                json::RangeForm::RangeSums,
                json::RangeForm::Delays {
                    speed_of_light: sc.speed_of_light,
                },
            ]
            .map(|form| serde_json::to_string(&json::case_json(&obs, &ids, form)).expect("json"))
        })
        .chain(detections)
        .collect()
}

/// A case written as JSON reads back as the same doubles: the parser
/// rounds every number correctly, as the writer's shortest form assumes
/// (serde_json's default parser misrounds about one in ten of the
/// simulator's numbers by one ulp).
#[test]
fn written_cases_read_back_bit_for_bit() {
    let sc = Scenario::paper();
    for seed in 1..=50 {
        let obs = sc.observe(seed).expect("valid");
        let ids: Vec<Option<String>> = (0..obs.target_count()).map(|_| None).collect();
        let text =
            serde_json::to_string(&json::case_json(&obs, &ids, json::RangeForm::RangeSums)).expect("json");
        let read = json::parse(&text).expect("parses").case;
        let bits = |o: &ctls_radar::Case| -> Vec<u64> {
            o.targets()
                .iter()
                .flat_map(|t| {
                    let s = t.sighting();
                    s.azimuth
                        .into_iter()
                        .chain(s.bistatic_range.iter().flatten().copied())
                })
                .map(|m| m.value.to_bits())
                .collect()
        };
        assert_eq!(bits(&read), bits(&obs), "seed {seed}");
        assert_eq!(read, obs, "seed {seed}");
    }
}

/// One edit of a case's text.
#[derive(Debug, Clone)]
enum Mutation {
    /// Replace byte `at` (mod length) by `byte`.
    Byte { at: usize, byte: u8 },
    /// Delete `len` bytes from `at`.
    Delete { at: usize, len: usize },
    /// Insert a token at `at`.
    Insert { at: usize, token: &'static str },
    /// Replace the `k`-th number by a token.
    Number { k: usize, token: &'static str },
}

/// Numbers a case's numbers are replaced by: the edges of the doubles and
/// of the geometry.
const NUMBERS: &[&str] = &[
    "0",
    "-0",
    "1e308",
    "-1e308",
    "1e-320",
    "-1",
    "3.3e8",
    "123456.789",
    "1e5",
    "2e-9",
    "-40000",
    "0.0001",
];

const TOKENS: &[&str] = &[
    "0",
    "-0",
    "1e308",
    "-1e308",
    "1e-320",
    "NaN",
    "null",
    "[]",
    "{}",
    "\"\"",
    "[[0,0]]",
    ",",
    ":",
    "]",
    "}",
    "\"per_target\"",
    "9999999999999999999999",
    "-1",
    "3.3e8",
];

fn mutation() -> impl Strategy<Value = Mutation> {
    // Mostly edits that keep the JSON (and often the case) valid, so that
    // the fuzzing reaches the solver and not only the parser's error paths.
    prop_oneof![
        1 => (any::<usize>(), any::<u8>()).prop_map(|(at, byte)| Mutation::Byte { at, byte }),
        1 => (any::<usize>(), 1usize..40).prop_map(|(at, len)| Mutation::Delete { at, len }),
        1 => (any::<usize>(), prop::sample::select(TOKENS)).prop_map(|(at, token)| Mutation::Insert { at, token }),
        1 => (0usize..200, prop::sample::select(TOKENS)).prop_map(|(k, token)| Mutation::Number { k, token }),
        8 => (0usize..200, prop::sample::select(NUMBERS)).prop_map(|(k, token)| Mutation::Number { k, token }),
    ]
}

fn apply(text: &str, m: &Mutation) -> Vec<u8> {
    let mut b = text.as_bytes().to_vec();
    let n = b.len().max(1);
    match *m {
        Mutation::Byte { at, byte } => b[at % n] = byte,
        Mutation::Delete { at, len } => {
            let at = at % n;
            b.drain(at..(at + len).min(b.len()));
        }
        Mutation::Insert { at, token } => {
            let at = at % n;
            b.splice(at..at, token.bytes());
        }
        Mutation::Number { k, token } => {
            // The k-th maximal run of number characters.
            let mut runs = Vec::new();
            let mut start = None;
            for (i, c) in b.iter().enumerate() {
                let numeric = c.is_ascii_digit() || matches!(c, b'.' | b'-' | b'e' | b'E' | b'+');
                match (numeric, start) {
                    (true, None) => start = Some(i),
                    (false, Some(s)) => {
                        runs.push(s..i);
                        start = None;
                    }
                    _ => {}
                }
            }
            if let Some(r) = runs.get(k % runs.len().max(1)).cloned() {
                b.splice(r, token.bytes());
            }
        }
    }
    b
}

/// How many fuzzed inputs parsed and how many were solved.
static PARSED: AtomicUsize = AtomicUsize::new(0);
static SOLVED: AtomicUsize = AtomicUsize::new(0);

/// Parses and, if the case parses, solves: an error or finite numbers.
fn check(bytes: &[u8]) -> Result<(), TestCaseError> {
    let Ok(text) = std::str::from_utf8(bytes) else {
        return Ok(());
    };
    let written = match json::parse(text) {
        Ok(parsed) => {
            PARSED.fetch_add(1, Ordering::Relaxed);
            let case = &parsed.case;
            prop_assert_eq!(parsed.ids.len(), case.target_count());
            match locate(case, &LocateOptions::default()) {
                Ok(est) => {
                    prop_assert!(est.state.check(case).is_ok(), "{text}");
                    let out = json::result_json(case, &parsed.ids, &est, &parsed.presentation, true);
                    Some(serde_json::to_string(&out).expect("writes"))
                }
                Err(_) => None,
            }
        }
        Err(_) => None,
    };
    if let Some(written) = written {
        SOLVED.fetch_add(1, Ordering::Relaxed);
        // The result writes and reads back as JSON.
        prop_assert!(serde_json::from_str::<serde_json::Value>(&written).is_ok());
    }
    Ok(())
}

proptest! {
    #![proptest_config(proptest_config(512))]

    /// Arbitrary bytes, mostly not JSON at all.
    #[test]
    fn arbitrary_bytes_are_rejected_or_solved(bytes in prop::collection::vec(any::<u8>(), 0..400)) {
        check(&bytes)?;
    }

    /// Valid cases with one to four edits: mostly still JSON, often still
    /// a case, sometimes a strange one.
    #[test]
    fn mutated_cases_are_rejected_or_solved(
        which in 0usize..16, edits in prop::collection::vec(mutation(), 1..5),
    ) {
        let corpus = seed_corpus();
        let mut text = corpus[which % corpus.len()].clone().into_bytes();
        for m in &edits {
            text = apply(&String::from_utf8_lossy(&text), m);
        }
        check(&text)?;
    }
}

/// The mutations reach the solver: of 512 mutated cases a good share still
/// parse and are solved (measured 336 and 224). Below a quarter parsing or
/// a tenth solved the fuzzing would mostly exercise the parser's error
/// paths, and the test fails. It runs the mutation property itself so as
/// not to depend on the order of the tests.
#[test]
fn mutations_reach_the_solver() {
    let before = (PARSED.load(Ordering::Relaxed), SOLVED.load(Ordering::Relaxed));
    let corpus = seed_corpus();
    let mut runner = proptest::test_runner::TestRunner::new(proptest_config(512));
    runner
        .run(
            &(0usize..16, prop::collection::vec(mutation(), 1..5)),
            |(which, edits)| {
                let mut text = corpus[which % corpus.len()].clone().into_bytes();
                for m in &edits {
                    text = apply(&String::from_utf8_lossy(&text), m);
                }
                check(&text)
            },
        )
        .expect("no failure");
    let parsed = PARSED.load(Ordering::Relaxed) - before.0;
    let solved = SOLVED.load(Ordering::Relaxed) - before.1;
    eprintln!("of 512 mutated cases {parsed} parsed and {solved} were solved");
    assert!(
        parsed * 4 >= 512 && solved * 10 >= 512,
        "{parsed} parsed, {solved} solved"
    );
}

/// The batch reader: a stream of mutated and random lines, CRLF and
/// non-UTF-8 among them, through `locate --batch` as a process. Every line
/// gets exactly one output line, the exit code is 0, 1 or 2, and the
/// process ends.
#[test]
fn the_batch_reader_answers_every_line() {
    let corpus = seed_corpus();
    let mut runner = proptest::test_runner::TestRunner::new(proptest_config(1));
    let lines = prop::collection::vec((0usize..16, prop::collection::vec(mutation(), 0..3)), 120);
    let tree = lines.new_tree(&mut runner).expect("strategy");
    let mut input = Vec::new();
    for (k, (which, edits)) in tree.current().into_iter().enumerate() {
        let mut text = corpus[which % corpus.len()].clone().into_bytes();
        for m in &edits {
            text = apply(&String::from_utf8_lossy(&text), m);
        }
        // Mutations may insert line breaks; a batch line has none.
        text.retain(|&b| b != b'\n');
        if k % 17 == 3 {
            text.extend_from_slice(b"\r");
        }
        if k % 29 == 5 {
            text = vec![0xff, 0xfe, b'{'];
        }
        input.extend_from_slice(&text);
        input.push(b'\n');
    }
    let mut child = Command::new(env!("CARGO_BIN_EXE_ctls-radar"))
        .args(["locate", "--batch", "-"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("runs");
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(&input)
        .expect("writes");
    let out = child.wait_with_output().expect("ends");
    assert!(matches!(out.status.code(), Some(0..=2)), "{:?}", out.status);
    let stdout = String::from_utf8(out.stdout).expect("utf-8 output");
    assert_eq!(stdout.lines().count(), 120, "one output line per input line");
    for line in stdout.lines() {
        assert!(serde_json::from_str::<serde_json::Value>(line).is_ok(), "{line}");
    }
}
