//! The seed paper's §4 experiments on the canonical scenario: CSV data,
//! SVG figures and a markdown summary.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};

use ctls_radar::{AngleBias, BiasModel, Point, RangeBias, Scenario};

use crate::BoxResult;
use crate::ambiguity;
use crate::detections;
use crate::estimators::{self, Estimator};
use crate::excerpts::{self, Excerpts};
use crate::montecarlo::{Nudge, OUTLIER_SIGMAS, PointStats, run_point};
use crate::plot::{Series, line_chart, track_chart};
use crate::registration;

/// What to run.
#[derive(Debug, Clone)]
pub struct PaperConfig {
    /// Monte Carlo runs per point.
    pub runs: usize,
    /// Fewer sweep points and scans.
    pub quick: bool,
    /// Output directory.
    pub out: PathBuf,
    /// Moves every measurement of every draw by one ulp.
    pub nudge: Nudge,
}

struct Sweep {
    x: Vec<f64>,
    points: Vec<PointStats>,
}

fn progress(total: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(total);
    pb.set_style(
        ProgressStyle::with_template("{prefix:>8} [{bar:40}] {pos}/{len} runs {elapsed_precise}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    pb.set_prefix(what.to_string());
    pb
}

fn decades(from: i32, to: i32, step: i32) -> Vec<f64> {
    (from..=to)
        .step_by(step as usize)
        .map(|e| 10f64.powi(e))
        .collect()
}

fn sweep(
    name: &str,
    base: &Scenario,
    xs: &[f64],
    noise: impl Fn(f64) -> (f64, f64),
    estimators: &[Estimator],
    runs: usize,
    seed: u64,
    nudge: Nudge,
) -> Sweep {
    let pb = progress((xs.len() * runs) as u64, name);
    let points = xs
        .iter()
        .enumerate()
        .map(|(i, &x)| {
            run_point(
                &{
                    let (a, r) = noise(x);
                    base.with_noise(a, r)
                },
                estimators,
                runs,
                seed + 1_000_000 * i as u64,
                nudge,
                &pb,
            )
        })
        .collect();
    pb.finish_and_clear();
    Sweep {
        x: xs.to_vec(),
        points,
    }
}

/// Curves are clipped at 10⁴ times the largest √CRLB of the sweep (and at
/// least 10 km): beyond that an estimate is meaningless anyway.
fn cap(sweep: &Sweep) -> f64 {
    let top = sweep
        .points
        .iter()
        .map(|p| p.crlb_rms)
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max);
    (1e4 * top).max(1e4)
}

fn write_sweep_csv(path: &Path, x_name: &str, sweep: &Sweep) -> BoxResult<()> {
    let mut w = csv::Writer::from_path(path)?;
    w.write_record([
        x_name,
        "estimator",
        "rmse_m",
        "rmse_inliers_m",
        "crlb_rms_m",
        "rmse_over_crlb",
        "errors",
        "not_converged",
        "outliers",
        "failures",
        "runs",
        "mean_iterations",
    ])?;
    for (x, p) in sweep.x.iter().zip(&sweep.points) {
        for e in &p.estimators {
            w.write_record([
                format!("{x:e}"),
                e.key.to_string(),
                format!("{:.6e}", e.rmse),
                format!("{:.6e}", e.rmse_inliers),
                format!("{:.6e}", p.crlb_rms),
                format!("{:.4}", e.rmse / p.crlb_rms),
                e.errors.to_string(),
                e.not_converged.to_string(),
                e.outliers.to_string(),
                e.failures().to_string(),
                e.runs.to_string(),
                format!("{:.1}", e.mean_iterations),
            ])?;
        }
    }
    w.flush()?;
    Ok(())
}

fn sweep_series(sweep: &Sweep, scale: f64) -> Vec<Series> {
    let mut series: Vec<Series> = (0..sweep.points[0].estimators.len())
        .map(|k| Series {
            label: sweep.points[0].estimators[k].label.to_string(),
            points: sweep
                .x
                .iter()
                .zip(&sweep.points)
                .map(|(x, p)| (*x * scale, p.estimators[k].rmse))
                .collect(),
            dashed: false,
        })
        .collect();
    series.push(Series {
        label: "√CRLB".into(),
        points: sweep
            .x
            .iter()
            .zip(&sweep.points)
            .map(|(x, p)| (*x * scale, p.crlb_rms))
            .collect(),
        dashed: true,
    });
    series
}

fn sweep_table(md: &mut String, x_name: &str, sweep: &Sweep) {
    let keys: Vec<&str> = sweep.points[0].estimators.iter().map(|e| e.key).collect();
    let _ = write!(md, "| {x_name} | √CRLB (m) |");
    for k in &keys {
        let _ = write!(md, " {k} |");
    }
    md.push('\n');
    md.push_str(&"|---".repeat(keys.len() + 2));
    md.push_str("|\n");
    for (x, p) in sweep.x.iter().zip(&sweep.points) {
        let _ = write!(md, "| {x:.0e} | {:.3e} |", p.crlb_rms);
        for e in &p.estimators {
            if e.rmse.is_finite() {
                let ratio = e.rmse / p.crlb_rms;
                let ratio = if ratio < 1e3 {
                    format!("{ratio:.2}")
                } else {
                    format!("{ratio:.1e}")
                };
                let _ = write!(md, " {:.3e} ({ratio}; {}) |", e.rmse, e.failures());
            } else {
                let _ = write!(md, " — ({}) |", e.failures());
            }
        }
        md.push('\n');
    }
    md.push_str("\nEach cell: RMSE in m (RMSE/√CRLB; failures).\n\n");
}

fn point_table(md: &mut String, p: &PointStats) {
    md.push_str(
        "| estimator | RMSE (m) | RMSE/√CRLB | errors | not converged | outliers | mean iterations |\n",
    );
    md.push_str("|---|---|---|---|---|---|---|\n");
    for e in &p.estimators {
        let ratio = e.rmse / p.crlb_rms;
        let ratio = if ratio < 1e3 {
            format!("{ratio:.3}")
        } else {
            format!("{ratio:.1e}")
        };
        let _ = writeln!(
            md,
            "| {} | {:.4e} | {ratio} | {} | {} | {} | {:.1} |",
            e.label, e.rmse, e.errors, e.not_converged, e.outliers, e.mean_iterations
        );
    }
    let _ = writeln!(md, "| √CRLB | {:.4e} | 1 | | | | |\n", p.crlb_rms);
}

fn per_target_series(p: &PointStats, keys: &[&str]) -> Vec<Series> {
    let mut s: Vec<Series> = p
        .estimators
        .iter()
        .filter(|e| keys.contains(&e.key))
        .map(|e| Series {
            label: e.label.to_string(),
            points: e
                .rmse_per_target
                .iter()
                .enumerate()
                .map(|(i, v)| ((i + 1) as f64, *v))
                .collect(),
            dashed: false,
        })
        .collect();
    s.push(Series {
        label: "√CRLB".into(),
        points: p
            .crlb_per_target
            .iter()
            .enumerate()
            .map(|(i, v)| ((i + 1) as f64, *v))
            .collect(),
        dashed: true,
    });
    s
}

fn write_point_csv(path: &Path, p: &PointStats) -> BoxResult<()> {
    let mut w = csv::Writer::from_path(path)?;
    let np = p.crlb_per_target.len();
    let mut header = vec!["estimator".to_string(), "rmse_m".into(), "failures".into()];
    header.extend((1..=np).map(|i| format!("rmse_target{i}_m")));
    w.write_record(&header)?;
    let mut crlb = vec!["crlb".to_string(), format!("{:.6e}", p.crlb_rms), "0".into()];
    crlb.extend(p.crlb_per_target.iter().map(|v| format!("{v:.6e}")));
    w.write_record(&crlb)?;
    for e in &p.estimators {
        let mut row = vec![
            e.key.to_string(),
            format!("{:.6e}", e.rmse),
            e.failures().to_string(),
        ];
        row.extend(e.rmse_per_target.iter().map(|v| format!("{v:.6e}")));
        w.write_record(&row)?;
    }
    w.flush()?;
    Ok(())
}

/// The moving target of Fig. 3: target 1 flies a straight line at constant
/// speed while the other seven stay; each scan is one noisy draw, localised
/// with and without bias correction.
fn fig3(cfg: &PaperConfig, base: &Scenario, md: &mut String) -> BoxResult<()> {
    let scans = if cfg.quick { 10 } else { 40 };
    let (start, end) = (
        Point::new(-27_000.0, 12_000.0, 0.0),
        Point::new(-3_000.0, 26_000.0, 0.0),
    );
    let with = estimators::by_keys(&["ml_refined"])[0];
    let without = estimators::by_keys(&["ignore_biases"])[0];
    let mut w = csv::Writer::from_path(cfg.out.join("fig3.csv"))?;
    w.write_record([
        "scan",
        "true_x",
        "true_y",
        "corrected_x",
        "corrected_y",
        "uncorrected_x",
        "uncorrected_y",
    ])?;
    let (mut truth, mut corrected, mut uncorrected) = (Vec::new(), Vec::new(), Vec::new());
    let (mut err_c, mut err_u) = (0.0f64, 0.0f64);
    for k in 0..scans {
        let mut sc = base.clone();
        let pos = start + (end - start) * (k as f64 / (scans - 1) as f64);
        sc.truth.positions[0] = pos;
        let obs = sc.observe(30_000 + k as u64)?;
        let c = (with.run)(&obs)?;
        let u = (without.run)(&obs)?;
        let (pc, pu) = (c.state.positions[0], u.state.positions[0]);
        err_c = err_c.max((pc - pos).norm());
        err_u = err_u.max((pu - pos).norm());
        w.write_record([
            k.to_string(),
            pos.x.to_string(),
            pos.y.to_string(),
            pc.x.to_string(),
            pc.y.to_string(),
            pu.x.to_string(),
            pu.y.to_string(),
        ])?;
        truth.push((pos.x, pos.y));
        corrected.push((pc.x, pc.y));
        uncorrected.push((pu.x, pu.y));
    }
    w.flush()?;
    let g = base;
    track_chart(
        &cfg.out.join("fig3.svg"),
        "Fig. 3 — a target on a straight line, scan by scan",
        &[
            Series {
                label: "true track".into(),
                points: truth,
                dashed: false,
            },
            Series {
                label: "with bias correction (default estimator)".into(),
                points: corrected,
                dashed: false,
            },
            Series {
                label: "without bias correction".into(),
                points: uncorrected,
                dashed: false,
            },
        ],
        (g.receiver.x, g.receiver.y),
        &g.transmitters.iter().map(|t| (t.x, t.y)).collect::<Vec<_>>(),
    )?;
    let _ = writeln!(
        md,
        "## Fig. 3 — moving target\n\n{scans} scans, one draw each. Largest position error of the moving target: \
         {err_c:.3} m with bias correction, {err_u:.0} m without.\n\n![fig3](fig3.svg)\n"
    );
    Ok(())
}

/// Runs the study and writes `summary.md`, the CSV files and the figures
/// into `cfg.out`. Returns the summary.
pub fn run(cfg: &PaperConfig) -> BoxResult<String> {
    std::fs::create_dir_all(&cfg.out)?;
    let t0 = Instant::now();
    let base = Scenario::paper();
    let all = estimators::all();
    let runs = cfg.runs;
    let mut md = String::new();
    let mut ex = Excerpts::default();
    let _ = writeln!(
        md,
        "# The seed paper's §4 on the canonical scenario\n\n{} Monte Carlo runs per point{}; draw r of point i \
         has seed base + 10⁶·i + r, the same for every estimator. A failure is an error, a non-converged \
         estimate, or an estimate with some target more than {OUTLIER_SIGMAS} √CRLB off (RMSE is over every \
         run that returned an estimate). Scenario: `ctls-radar/data/paper.json` (M = 10, P = 8, paper's \
         biases, σ_θ = 0.02 rad, σ_τ = 0.1 ns, c = 3·10⁸ m/s).\n",
        runs,
        if cfg.quick { " (quick run)" } else { "" }
    );

    // Figs. 2 and 4: at the paper's noise.
    let pb = progress(runs as u64, "fig2/4");
    let at_paper = run_point(&base, &all, runs, 10_000, cfg.nudge, &pb);
    pb.finish_and_clear();
    write_point_csv(&cfg.out.join("fig2_fig4.csv"), &at_paper)?;
    line_chart(
        &cfg.out.join("fig2.svg"),
        "Fig. 2 — with and without bias correction (paper noise)",
        "target",
        "RMSE (m)",
        &per_target_series(
            &at_paper,
            &[
                "proposed_robust_ml",
                "ml_refined",
                "paper_as_printed",
                "ignore_biases",
            ],
        ),
        false,
        true,
        None,
    )?;
    line_chart(
        &cfg.out.join("fig4.svg"),
        "Fig. 4 — proposed vs two-step WLS vs dependent posterior ILS (paper noise)",
        "target",
        "RMSE (m)",
        &per_target_series(
            &at_paper,
            &[
                "proposed_robust_ml",
                "paper_as_printed",
                "two_step_wls",
                "dp_ils",
                "ml_refined",
            ],
        ),
        false,
        true,
        None,
    )?;
    ex.add(
        "fig2",
        excerpts::point(
            &at_paper,
            &[
                "proposed_robust_ml",
                "ml_refined",
                "paper_as_printed",
                "ignore_biases",
            ],
        ),
    );
    ex.add(
        "fig4",
        excerpts::iterations(
            &at_paper,
            &["proposed_robust_ml", "two_step_wls", "dp_ils", "paper_as_printed"],
        ),
    );
    md.push_str("## Figs. 2 and 4 — at the paper's noise\n\n");
    point_table(&mut md, &at_paper);
    md.push_str("![fig2](fig2.svg)\n\n![fig4](fig4.svg)\n\n");

    fig3(cfg, &base, &mut md)?;

    // Fig. 5: σ_τ from 1e-5 to 1e5 ns.
    let tau_ns = if cfg.quick {
        decades(-5, 5, 2)
    } else {
        decades(-5, 5, 1)
    };
    let c = base.speed_of_light;
    let s5 = sweep(
        "fig5",
        &base,
        &tau_ns,
        |t| (base.azimuth_std.unwrap_or(0.0), c * t * 1e-9),
        &all,
        runs,
        20_000_000,
        cfg.nudge,
    );
    write_sweep_csv(&cfg.out.join("fig5.csv"), "sigma_tau_ns", &s5)?;
    line_chart(
        &cfg.out.join("fig5.svg"),
        "Fig. 5 — RMSE against the TDOA noise (σ_θ = 0.02 rad)",
        "σ_τ (ns)",
        "RMSE (m)",
        &sweep_series(&s5, 1.0),
        true,
        true,
        Some(cap(&s5)),
    )?;
    ex.add(
        "fig5",
        excerpts::sweep("σ_τ (ns)", &s5.x, &s5.points, &[1e-5, 1e-1, 1e2, 1e3, 1e4, 1e5]),
    );
    md.push_str("## Fig. 5 — RMSE against σ_τ\n\n");
    sweep_table(&mut md, "σ_τ (ns)", &s5);
    md.push_str("![fig5](fig5.svg)\n\n");

    // Fig. 6: σ_θ from 1e-6 to 0.1 rad.
    let theta = if cfg.quick {
        decades(-6, -1, 2)
    } else {
        decades(-6, -1, 1)
    };
    let s6 = sweep(
        "fig6",
        &base,
        &theta,
        |a| (a, base.range_std[0]),
        &all,
        runs,
        40_000_000,
        cfg.nudge,
    );
    write_sweep_csv(&cfg.out.join("fig6.csv"), "sigma_theta_rad", &s6)?;
    line_chart(
        &cfg.out.join("fig6.svg"),
        "Fig. 6 — RMSE against the azimuth noise (σ_τ = 0.1 ns)",
        "σ_θ (rad)",
        "RMSE (m)",
        &sweep_series(&s6, 1.0),
        true,
        true,
        Some(cap(&s6)),
    )?;
    ex.add("fig6", excerpts::sweep("σ_θ (rad)", &s6.x, &s6.points, &s6.x));
    md.push_str("## Fig. 6 — RMSE against σ_θ\n\n");
    sweep_table(&mut md, "σ_θ (rad)", &s6);
    md.push_str("![fig6](fig6.svg)\n\n");

    // Beyond the paper: the ablations, at the paper's noise and where the
    // linearisations start to differ.
    md.push_str(
        "## Beyond the paper — step 3 and the Newton curvature

One pass of LS start and CTLS without \
         and with the dependent LS (the paper's step 3), from the same starts; the whole pipeline with \
         Newton (the paper's eq. 14) and with Gauss–Newton curvature.\n\n",
    );
    let ablations = estimators::ablations();
    let s7 = sweep(
        "ablations",
        &base,
        &[0.1, 1e3, 1e4],
        |t| (base.azimuth_std.unwrap_or(0.0), c * t * 1e-9),
        &ablations,
        runs,
        50_000_000,
        cfg.nudge,
    );
    ex.add("ablations", excerpts::sweep("σ_τ (ns)", &s7.x, &s7.points, &s7.x));
    ex.add(
        "ablation_iterations",
        excerpts::sweep_iterations("σ_τ (ns)", &s7.x, &s7.points),
    );
    sweep_table(&mut md, "σ_τ (ns)", &s7);
    md.push_str("\nMean iterations over all stages:\n\n| σ_τ (ns) |");
    for e in &ablations {
        let _ = write!(md, " {} |", e.key);
    }
    md.push('\n');
    md.push_str(&"|---".repeat(ablations.len() + 1));
    md.push_str("|\n");
    for (x, p) in s7.x.iter().zip(&s7.points) {
        let _ = write!(md, "| {x:.0e} |");
        for e in &p.estimators {
            let _ = write!(md, " {:.1} |", e.mean_iterations);
        }
        md.push('\n');
    }
    md.push('\n');

    // Beyond the paper: what the azimuth contributes under each bias model,
    // at a TDOA noise where it can matter (σ_τ = 100 ns, σ_u = 30 m).
    let mut series = Vec::new();
    let mut az_rows = Vec::new();
    md.push_str(
        "## Beyond the paper — the azimuth under each bias model\n\nσ_τ = 100 ns (σ_u = 30 m), σ_θ swept; \
         default estimator and √CRLB.\n\n| σ_θ (rad) |",
    );
    let theta7 = if cfg.quick {
        decades(-5, -1, 2)
    } else {
        decades(-5, -1, 1)
    };
    for a in &theta7 {
        let _ = write!(md, " {a:.0e} |");
    }
    md.push('\n');
    md.push_str(&"|---".repeat(theta7.len() + 1));
    md.push_str("|\n");
    let ml = estimators::by_keys(&["ml_refined"]);
    for (i, (az, name, doc_name)) in [
        (AngleBias::PerTarget, "per_target", "per-target azimuth bias"),
        (AngleBias::Common, "common", "common azimuth bias"),
        (AngleBias::None, "none", "no azimuth bias"),
    ]
    .into_iter()
    .enumerate()
    {
        let model = BiasModel::new(az, RangeBias::PerTransmitter);
        let sc = base.with_bias_model(model);
        let s = sweep(
            &format!("az:{name}"),
            &sc,
            &theta7,
            |a| (a, 30.0),
            &ml,
            runs,
            60_000_000 + 100_000_000 * i as u64,
            cfg.nudge,
        );
        write_sweep_csv(
            &cfg.out.join(format!("azimuth_{name}.csv")),
            "sigma_theta_rad",
            &s,
        )?;
        az_rows.push((
            doc_name,
            s.points
                .iter()
                .map(|p| (p.estimators[0].rmse, p.crlb_rms))
                .collect(),
        ));
        let _ = write!(md, "| {name}: RMSE (√CRLB) |");
        for p in &s.points {
            let _ = write!(md, " {:.2} ({:.2}) |", p.estimators[0].rmse, p.crlb_rms);
        }
        md.push('\n');
        series.push(Series {
            label: format!("{name}: default estimator"),
            points: s
                .x
                .iter()
                .zip(&s.points)
                .map(|(x, p)| (*x, p.estimators[0].rmse))
                .collect(),
            dashed: false,
        });
        series.push(Series {
            label: format!("{name}: √CRLB"),
            points: s.x.iter().zip(&s.points).map(|(x, p)| (*x, p.crlb_rms)).collect(),
            dashed: true,
        });
    }
    line_chart(
        &cfg.out.join("azimuth_bias_models.svg"),
        "What the azimuth contributes under each bias model (σ_u = 30 m)",
        "σ_θ (rad)",
        "RMSE (m)",
        &series,
        true,
        true,
        None,
    )?;
    md.push_str("\n![azimuth](azimuth_bias_models.svg)\n\n");
    ex.add("azimuth", excerpts::pairs("σ_θ (rad)", &theta7, &az_rows));

    // Beyond the paper: the near-ambiguity rule (docs/radar.md §8).
    let offsets = ambiguity::offset_table(runs, &[0.1, 10.0], cfg.nudge);
    let refused = ambiguity::paper_table(&base, &tau_ns, runs, 20_000_000, cfg.nudge);
    let _ = write!(
        md,
        "## Beyond the paper — near-ambiguity\n\nSix illuminators on a line through the receiver, \
         alternately `offset` m off it, coordinates rounded to 0.1 m (`Scenario::near_line`); default \
         estimator, {runs} runs per row.\n\n{offsets}\nThe paper's scenario, on the draws of Fig. 5:\n\n{refused}\n"
    );
    ex.add("ambiguity_offsets", offsets);
    ex.add("ambiguity_paper", refused);

    // Beyond the paper: 3D detections (docs/radar.md §9).
    let combos = detections::combinations_table(runs, &[0.1, 10.0], 90_000_000, cfg.nudge);
    let steps = detections::pipeline_table(runs, &[0.1, 10.0], 93_000_000, cfg.nudge);
    let missing = detections::missing_table(
        runs,
        10.0,
        95_000_000,
        &cfg.out.join("detections_missing.svg"),
        cfg.nudge,
    )?;
    let flat = detections::flat_model_table(runs, 10.0, 97_000_000, cfg.nudge);
    let _ = write!(
        md,
        "## Beyond the paper — 3D detections\n\nThe paper's geometry in 3D (`Scenario::paper_3d`: \
         illuminators 15–540 m up, targets at 1.5–11 km), the paper's biases, σ_θ = σ_φ = 0.02 rad; \
         detections estimator, {runs} runs per cell.\n\n{combos}\nThe paper's steps in 3D (elevations):\n\n{steps}\nAgainst missed detections (σ_τ = 10 ns, a new \
         pattern per draw):\n\n{missing}\n![missing](detections_missing.svg)\n\nIgnoring the altitude (the same \
         3D data solved as a 2D case, σ_τ = 10 ns):\n\n{flat}\n"
    );
    ex.add("detections_combinations", combos);
    ex.add("detections_steps", steps);
    ex.add("detections_missing", missing);
    ex.add("detections_flat", flat);

    // Beyond the paper: registration (docs/radar.md §10).
    let windows = registration::window_table(runs, 10.0, 99_000_000);
    let ghosts = registration::ghost_table(runs, 10.0, 101_000_000);
    let _ = write!(
        md,
        "## Beyond the paper — registration\n\nThe 3D scene's 8 targets as tracks flying level at \
         150–250 m/s, scans 1 s apart, angle biases per track, range biases per illuminator, the first \
         tracks exact references; σ_τ = 10 ns, {runs} runs per row.\n\n{windows}\nMultipath ghosts (a \
         range sum replaced by one 300–3000 m longer) against the loss, one scan, σ_τ = 10 ns; RMSE over \
         the ghost-free √CRLB:\n\n{ghosts}\n"
    );
    ex.add("registration_windows", windows);
    ex.add("registration_ghosts", ghosts);
    std::fs::write(cfg.out.join("excerpts.md"), ex.render())?;

    let _ = writeln!(
        md,
        "Total time {:.1} s on {} threads.",
        t0.elapsed().as_secs_f64(),
        rayon::current_num_threads()
    );
    std::fs::write(cfg.out.join("summary.md"), &md)?;
    Ok(md)
}
