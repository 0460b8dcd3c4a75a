//! The near-ambiguity rule off the line: transmitters 50 m, 200 m and
//! 1 km off a line, and 3D ground sites (every sensor on z = 0). In every
//! seeded draw no target is answered on its mirror image without exit 2
//! or a flag, and every reported `cost_increase` is what a full re-fit of
//! every other unknown with that target held at its image costs.
//!
//! The counts asserted are exact (0 silent images); they hold for these
//! seeds, and a change to the search that loses an image fails here.

use ctls_radar::ctls_core::SolverOptions;
use ctls_radar::{Case, LocateOptions, RadarError, Reference, Scenario, State, locate, ml_refine};

/// Draws per geometry: the minimum.
const DRAWS: u64 = 25;
const SEED: u64 = 32_000_000;

/// The cost of every unknown re-fitted with target `p` held at `at`.
fn held_refit(case: &Case, est: &State, p: usize, at: ctls_radar::Point) -> f64 {
    let mut targets = case.targets().to_vec();
    targets[p].reference = Some(Reference {
        position: at,
        std: None,
    });
    let held = Case::new(
        case.dimension(),
        case.receivers().to_vec(),
        case.transmitters().to_vec(),
        targets,
        case.biases(),
    )
    .expect("the held case is valid");
    let mut start = est.clone();
    start.positions[p] = at;
    let fit = ml_refine(&held, &start, &SolverOptions::default()).expect("the held re-fit solves");
    assert!(fit.report.converged);
    fit.report.cost
}

#[derive(Debug, Default)]
struct Tally {
    refused: usize,
    answered: usize,
    flagged: usize,
    silent_images: usize,
    increases_checked: usize,
}

fn run(name: &str, scenario: &Scenario) -> Tally {
    let mut options = LocateOptions::default();
    options.allow_ambiguous = true;
    let mut tally = Tally::default();
    for r in 0..DRAWS {
        let case = scenario.observe(SEED + r).expect("a valid draw");
        let est = match locate(&case, &options) {
            Ok(e) => e,
            Err(RadarError::Ambiguous { .. } | RadarError::DegenerateGeometry { .. }) => {
                tally.refused += 1;
                continue;
            }
            Err(e) => panic!("{name} draw {r}: {e}"),
        };
        tally.answered += 1;
        let truth = scenario.effective_truth();
        for (p, t) in truth.positions.iter().enumerate() {
            let e = est.state.positions[p];
            let image = scenario.mirror_image(t);
            let flagged = est.ambiguities.iter().any(|a| a.target == p)
                || est.warnings.iter().any(|w| w.contains(&format!("targets[{p}]")));
            tally.flagged += usize::from(flagged);
            if (e - image).norm() < (e - t).norm() && !flagged {
                tally.silent_images += 1;
                eprintln!("{name} draw {r}: target {p} answered on its image, unflagged");
            }
        }
        for a in &est.ambiguities {
            let held = held_refit(&case, &est.state, a.target, a.alternative);
            // In 3D the image above the plane is reported even when the
            // other fits marginally better: the increase is then clamped.
            let expected = (held - est.report.cost).max(0.0);
            // Both are converged Newton minima of costs of a few tens.
            let tol = 1e-6 * est.report.cost.max(1.0) + 1e-6;
            assert!(
                (a.cost_increase - expected).abs() <= tol,
                "{name} draw {r}: target {} cost_increase {} against a full re-fit's {expected}",
                a.target,
                a.cost_increase
            );
            tally.increases_checked += 1;
        }
    }
    eprintln!("{name}: {tally:?}");
    tally
}

#[test]
fn no_image_is_answered_silently_and_every_increase_is_a_full_refit() {
    // Azimuths to 0.02 rad, range sums to 30 m and to 100 m (delays to
    // 0.1 and 0.3 µs): near the line the images are then near in cost,
    // and the rule has findings to check.
    let mut checked = 0;
    for range_std in [30.0, 100.0] {
        let geometries = [
            ("50 m off the line", Scenario::near_line(50.0)),
            ("200 m off the line", Scenario::near_line(200.0)),
            ("1 km off the line", Scenario::near_line(1000.0)),
            ("3D ground sites", Scenario::paper_3d().with_coplanar_sensors()),
        ];
        for (name, scenario) in geometries {
            let name = format!("{name}, σ {range_std} m");
            let t = run(&name, &scenario.with_noise(0.02, range_std));
            assert_eq!(t.silent_images, 0, "{name}: {t:?}");
            assert_eq!(t.refused + t.answered, DRAWS as usize);
            checked += t.increases_checked;
        }
    }
    // The rule is exercised: the findings above were each checked.
    assert!(checked >= 100, "only {checked} increases checked");
}
