//! Seeded Monte Carlo of registration: biases shared over a window of
//! scans of moving tracks, reference targets of known position, and the
//! robust loss against multipath ghosts.
//!
//! Tolerances. Each ratio pools many unknowns, but a few poorly determined
//! directions dominate the pooled error, so it spreads more than their
//! number suggests: over 8 disjoint blocks of 150 seeds (`block_spread`)
//! the standard deviation of RMSE/√CRLB was at most 3.0 % (positions) and
//! 4.2 % (biases), so with 1200 runs at most 1.5 %; ±5 % is then 3.4
//! standard deviations of the widest of the 12 ratios checked, a failure
//! a defect rather than bad luck. The ghost test's bounds are far from
//! what was measured (runs off: Huber 17 %, Cauchy 0.3 %, plain 98 %).

use ctls_radar::{Covariance, LocateOptions, Loss, ReferenceMode, Scenario, State, locate};

const RUNS: u64 = 1200;

/// Pooled RMSE over √(pooled bound) for positions, range biases and
/// azimuth biases.
#[derive(Debug, Clone, Copy)]
struct Ratios {
    positions: f64,
    range_biases: f64,
    azimuth_biases: f64,
}

fn squares(est: &State, truth: &State) -> [f64; 3] {
    let pos = est
        .positions
        .iter()
        .zip(&truth.positions)
        .map(|(a, b)| (a - b).norm_squared())
        .sum();
    let range = est
        .range_bias
        .iter()
        .zip(&truth.range_bias)
        .map(|(a, b)| (a.unwrap_or(0.0) - b.unwrap_or(0.0)).powi(2))
        .sum();
    let az = est
        .azimuth_bias
        .iter()
        .zip(&truth.azimuth_bias)
        .map(|(a, b)| (a - b).powi(2))
        .sum();
    [pos, range, az]
}

fn bound(c: &Covariance, truth: &State) -> [f64; 3] {
    let np = truth.positions.len();
    [
        (0..np).map(|p| c.position(p).trace()).sum(),
        (0..truth.range_bias.len())
            .filter_map(|m| c.range_bias_std(m))
            .map(|s| s * s)
            .sum(),
        (0..np).map(|p| c.azimuth_bias_std(p).powi(2)).sum(),
    ]
}

fn run(s: &Scenario, options: &LocateOptions, bound_of: &Scenario) -> Ratios {
    run_seeds(s, options, bound_of, 1..=RUNS)
}

fn run_seeds(
    s: &Scenario,
    options: &LocateOptions,
    bound_of: &Scenario,
    seeds: std::ops::RangeInclusive<u64>,
) -> Ratios {
    let crlb = bound_of.crlb().expect("identifiable");
    let truth = s.effective_truth();
    let b = bound(&crlb, &truth);
    let mut sq = [0.0; 3];
    let n = seeds.clone().count() as f64;
    for seed in seeds {
        let case = s.observe(seed).expect("valid");
        let est = locate(&case, options).expect("solvable");
        assert!(est.report.converged, "seed {seed}");
        for (a, e) in sq.iter_mut().zip(squares(&est.state, &truth)) {
            *a += e;
        }
    }
    let ratio = |k: usize| (sq[k] / n / b[k]).sqrt();
    Ratios {
        positions: ratio(0),
        range_biases: ratio(1),
        azimuth_biases: ratio(2),
    }
}

fn check(name: &str, s: &Scenario) {
    let r = run(s, &LocateOptions::default(), s);
    eprintln!("{name}: {r:?}");
    for (what, v) in [
        ("positions", r.positions),
        ("range biases", r.range_biases),
        ("azimuth biases", r.azimuth_biases),
    ] {
        assert!((v - 1.0).abs() < 0.05, "{name}: {what} RMSE/√CRLB {v:.4}");
    }
}

#[test]
fn a_window_of_five_scans_of_tracks_meets_the_bound() {
    check("5 scans × 8 tracks", &Scenario::paper_3d().tracks(5, 10.0, 3));
}

#[test]
fn exact_references_meet_the_bound() {
    let s = Scenario::paper_3d().with_references(2, ReferenceMode::Exact);
    check("2 exact references", &s);
}

#[test]
fn reported_references_meet_the_bound() {
    let s = Scenario::paper_3d().with_references(3, ReferenceMode::Prior(30.0));
    check("3 references, σ 30 m", &s);
}

#[test]
fn a_window_with_a_reference_track_meets_the_bound() {
    let s = Scenario::paper_3d()
        .tracks(5, 10.0, 3)
        .with_references(1, ReferenceMode::Exact);
    check("5 scans, 1 exact reference track", &s);
}

/// Runs of a ghost scenario whose pooled position error exceeds 100× the
/// ghost-free bound, and the RMSE ratio over all runs.
fn ghost_runs(s: &Scenario, options: &LocateOptions, clean: &Scenario, runs: u64) -> (u64, f64) {
    let crlb = clean.crlb().expect("identifiable");
    let truth = clean.effective_truth();
    let bound = self::bound(&crlb, &truth)[0];
    let (mut bad, mut sq) = (0, 0.0);
    for seed in 1..=runs {
        let case = s.observe(seed).expect("valid");
        let est = locate(&case, options).expect("solvable");
        let e = squares(&est.state, &truth)[0];
        bad += u64::from(e > 100.0 * bound);
        sq += e;
    }
    (bad, (sq / runs as f64 / bound).sqrt())
}

#[test]
fn robust_losses_meet_the_bound_without_ghosts_and_resist_them() {
    let clean = Scenario::paper_3d();
    let ghosts = clean.clone().with_ghosts(0.05);
    for loss in [Loss::Huber(1.5), Loss::Cauchy(2.4)] {
        let mut o = LocateOptions::default();
        o.loss = loss;
        // Without ghosts the robust loss is the plain one.
        let r = run(&clean, &o, &clean);
        eprintln!("{loss:?}, no ghosts: {r:?}");
        assert!((r.positions - 1.0).abs() < 0.05, "{loss:?}: {r:?}");
        // With 5 % ghosts of 300–3000 m (10⁴–10⁵ σ) the plain loss fails in
        // nearly every run; Huber's in one in six (its own minimum is
        // elsewhere), Cauchy's in one in 300 — which still dominates its
        // RMSE (the shortfall docs/radar.md §10 states).
        let runs = 300;
        let (bad, ratio) = ghost_runs(&ghosts, &o, &clean, runs);
        let (plain_bad, plain_ratio) = ghost_runs(&ghosts, &LocateOptions::default(), &clean, runs);
        eprintln!(
            "{loss:?}, 5 % ghosts: {bad}/{runs} runs off, RMSE/√CRLB {ratio:.1}; plain {plain_bad}/{runs}, {plain_ratio:.1}"
        );
        assert!(plain_bad > runs * 9 / 10, "plain: {plain_bad}");
        let allowed = if matches!(loss, Loss::Cauchy(_)) {
            runs / 50
        } else {
            runs / 4
        };
        assert!(bad < allowed, "{loss:?}: {bad} of {runs} off");
        assert!(
            ratio < plain_ratio / 3.0,
            "{loss:?}: {ratio} vs plain {plain_ratio}"
        );
    }
}

/// The spread the tolerances are set from: the ratios over 8 disjoint
/// blocks of 150 seeds, which must stay below what the tolerances assume
/// (run with `--ignored --nocapture`).
#[test]
#[ignore = "measures the block spread the tolerances rest on"]
fn block_spread() {
    let scenarios = [
        ("5 scans", Scenario::paper_3d().tracks(5, 10.0, 3)),
        (
            "2 exact",
            Scenario::paper_3d().with_references(2, ReferenceMode::Exact),
        ),
        (
            "3 prior",
            Scenario::paper_3d().with_references(3, ReferenceMode::Prior(30.0)),
        ),
        (
            "5 scans + ref",
            Scenario::paper_3d()
                .tracks(5, 10.0, 3)
                .with_references(1, ReferenceMode::Exact),
        ),
    ];
    for (name, s) in &scenarios {
        let blocks: Vec<Ratios> = (0..8)
            .map(|b| run_seeds(s, &LocateOptions::default(), s, 150 * b + 1..=150 * (b + 1)))
            .collect();
        let sd = |f: &dyn Fn(&Ratios) -> f64| {
            let v: Vec<f64> = blocks.iter().map(f).collect();
            let m = v.iter().sum::<f64>() / 8.0;
            (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / 7.0).sqrt()
        };
        let sds = [
            sd(&|r| r.positions),
            sd(&|r| r.range_biases),
            sd(&|r| r.azimuth_biases),
        ];
        eprintln!(
            "{name}: block sd positions {:.4}, range {:.4}, azimuth {:.4}",
            sds[0], sds[1], sds[2]
        );
        // The premise of the ±5 % at 1200 runs: a block's spread below
        // 4.5 %, so the full run's below 1.6 % and ±5 % beyond 3σ.
        assert!(sds.iter().all(|&v| v < 0.045), "{name}: {sds:?}");
    }
}

#[test]
fn cauchy_loss_meets_the_ghost_free_bound_with_five_percent_ghosts_at_10_ns() {
    // σ_τ = 10 ns (3 m): ghosts of 300–3000 m are 10²–10³ σ.
    let mut clean = Scenario::paper_3d();
    clean.range_std.iter_mut().for_each(|s| *s = 3.0);
    let ghosts = clean.clone().with_ghosts(0.05);
    let runs = 300;
    let mut out = Vec::new();
    for loss in [Loss::Linear, Loss::Huber(1.5), Loss::Cauchy(2.4)] {
        let mut o = LocateOptions::default();
        o.loss = loss;
        let (bad, ratio) = ghost_runs(&ghosts, &o, &clean, runs);
        eprintln!("10 ns, 5 % ghosts, {loss:?}: {bad}/{runs} runs off, RMSE/√CRLB {ratio:.3}");
        out.push((bad, ratio));
    }
    // The plain loss is far off; Cauchy's within 1.2× of the ghost-free
    // bound (the study's 200 draws gave 1.07, and its ghost-free RMSE
    // spreads by ~3 % over 300 runs).
    assert!(out[0].1 > 100.0, "plain {:?}", out[0]);
    assert!(out[2].1 < 1.2, "Cauchy {:?}", out[2]);
}

#[test]
fn cauchy_loss_meets_the_bound_with_ghosts_in_the_planar_paper_case() {
    // The paper's 2D scenario (σ_τ = 0.1 ns, 3 cm): ghosts of 300–3000 m
    // are 10⁴–10⁵ σ, and a target can have three of its ten range sums
    // ghosted. Its height is known, which the robust per-target restarts
    // (minimal sets of three range sums, Huber on the linear equations)
    // take as one more linear row; without them one target in about 800
    // ended kilometres off, at a minimum of the robust cost in another
    // basin. 200 draws × 8 targets: the ghost-free RMSE/√CRLB spreads by
    // about 3 % at this size, so 1.2 leaves room for what the ghosts cost.
    let clean = ctls_radar::Scenario::paper();
    let ghosts = clean.clone().with_ghosts(0.05);
    let mut o = LocateOptions::default();
    o.loss = Loss::Cauchy(2.4);
    let runs = 200;
    let (bad, ratio) = ghost_runs(&ghosts, &o, &clean, runs);
    eprintln!("paper 2D, 5 % ghosts, Cauchy: {bad}/{runs} runs off, RMSE/√CRLB {ratio:.3}");
    assert_eq!(bad, 0, "RMSE/√CRLB {ratio:.3}");
    assert!(ratio < 1.2, "RMSE/√CRLB {ratio:.3}");
}
