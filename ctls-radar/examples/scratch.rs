//! Scratch exploration.
use ctls_radar::ctls_core::Weighting;
use ctls_radar::*;
fn main() {
    let sc = Scenario::paper();
    let crlb = sc.crlb().unwrap();
    let crlb_rms: f64 = (0..8).map(|p| crlb.position(p).trace()).sum::<f64>().sqrt() / (8f64).sqrt();
    println!("crlb per-target rms avg {crlb_rms:.4}");
    for (name, opts) in [
        ("robust-ml", PipelineOptions::default()),
        (
            "tan-ml",
            PipelineOptions {
                doa_form: DoaForm::Tan,
                ..Default::default()
            },
        ),
        (
            "robust-frob",
            PipelineOptions {
                weighting: Weighting::Frobenius,
                ..Default::default()
            },
        ),
        ("paper", PipelineOptions::paper()),
        (
            "robust-elim",
            PipelineOptions {
                refinement: Refinement::EliminateRange,
                ..Default::default()
            },
        ),
    ] {
        let nf = sc.noise_free().unwrap();
        let e = paper_pipeline(&nf, &opts);
        match e {
            Ok(e) => {
                let err = e
                    .state
                    .positions
                    .iter()
                    .zip(&sc.truth.positions)
                    .map(|(a, b)| (a - b).norm())
                    .fold(0.0, f64::max);
                let berr = e
                    .state
                    .range_bias
                    .iter()
                    .zip(&sc.truth.range_bias)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                println!(
                    "{name} noise-free: max pos err {err:.3e} max range bias err {berr:.3e} passes {} conv {} it {}",
                    e.report.passes, e.report.converged, e.report.iterations
                );
            }
            Err(err) => println!("{name} noise-free: error {err}"),
        }
        let runs = 200;
        let mut se = 0.0;
        let mut fails = 0;
        let mut its = 0;
        for r in 0..runs {
            let obs = sc.observe(1000 + r).unwrap();
            match paper_pipeline(&obs, &opts) {
                Ok(e) => {
                    its += e.report.iterations;
                    for p in 0..8 {
                        se += (e.state.positions[p] - sc.truth.positions[p]).norm_squared();
                    }
                    if !e.report.converged {
                        fails += 1;
                    }
                }
                Err(_) => fails += 1,
            }
        }
        let rmse = (se / (runs as f64 * 8.0)).sqrt();
        println!(
            "{name}: rmse {rmse:.4} ratio {:.3} fails {fails} mean its {:.1}",
            rmse / crlb_rms,
            its as f64 / runs as f64
        );
    }
    let mut se = 0.0;
    let mut fails = 0;
    let mut its = 0;
    for r in 0..200 {
        let obs = sc.observe(1000 + r).unwrap();
        match locate(&obs, &LocateOptions::default()) {
            Ok(e) => {
                its += e.report.iterations;
                for p in 0..8 {
                    se += (e.state.positions[p] - sc.truth.positions[p]).norm_squared();
                }
                if !e.report.converged {
                    fails += 1;
                }
            }
            Err(e) => {
                fails += 1;
                println!("{e}");
            }
        }
    }
    let rmse = (se / (200.0 * 8.0)).sqrt();
    println!(
        "locate: rmse {rmse:.4} ratio {:.3} fails {fails} its {:.1}",
        rmse / crlb_rms,
        its as f64 / 200.0
    );
}
