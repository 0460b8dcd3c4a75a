//! Monte Carlo on the paper's scenario at the paper's noise: the
//! estimators against the Cramér–Rao bound, the minimum costs against their
//! χ² degrees of freedom, and the predicted covariances against the spread
//! of the estimates.

use ctls_radar::{
    Estimate, LocateOptions, PipelineOptions, RadarCovariance, Scenario, Stage, locate, paper_pipeline,
};
use nalgebra::Matrix2;

/// 500 independent draws (seeds 0..500). Why this many: the RMSE² of a
/// target is a mean of squared 2-D Gaussian errors, whose relative
/// standard deviation is at most √(2/R); over R = 500 runs and 8 targets
/// (correlated through the shared biases) the standard error of the
/// aggregate RMSE/√CRLB ratio comes out near 1.5 % (printed below), so the
/// 10 % and 5 % requirements sit 6 and 3 standard errors away from 1.
const RUNS: u64 = 500;

struct Tally {
    sq: Vec<f64>,            // per run: Σ_p ‖e_p‖²
    err: Vec<Vec<[f64; 2]>>, // per target: errors
    cov: Vec<Matrix2<f64>>,  // per target: mean predicted covariance
    costs: Vec<f64>,
    failures: usize,
    iterations: usize,
}

impl Tally {
    fn new(p: usize) -> Self {
        Self {
            sq: Vec::new(),
            err: vec![Vec::new(); p],
            cov: vec![Matrix2::zeros(); p],
            costs: Vec::new(),
            failures: 0,
            iterations: 0,
        }
    }

    fn add(&mut self, sc: &Scenario, est: &Estimate, cost: f64) {
        if !est.report.converged {
            self.failures += 1;
        }
        self.iterations += est.report.iterations;
        let cov = est.covariance.as_ref().expect("identifiable");
        let mut s = 0.0;
        for (p, (e, t)) in est.state.positions.iter().zip(&sc.truth.positions).enumerate() {
            let d = e - t;
            s += d.norm_squared();
            self.err[p].push([d.x, d.y]);
            self.cov[p] += cov.position(p) / RUNS as f64;
        }
        self.sq.push(s);
        self.costs.push(cost);
    }

    /// RMSE/√CRLB and its standard error over runs.
    fn ratio(&self, crlb: &RadarCovariance, p: usize) -> (f64, f64) {
        let bound: f64 = (0..p).map(|i| crlb.position(i).trace()).sum();
        let n = self.sq.len() as f64;
        let mean = self.sq.iter().sum::<f64>() / n;
        let var = self.sq.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
        let ratio = (mean / bound).sqrt();
        // d√m = dm / (2√m): relative error halves under the square root.
        (ratio, ratio * 0.5 * (var / n).sqrt() / mean)
    }

    fn mean_cost(&self) -> f64 {
        self.costs.iter().sum::<f64>() / self.costs.len() as f64
    }
}

fn cost_of(est: &Estimate, stage: Stage) -> f64 {
    est.report
        .stages
        .iter()
        .rev()
        .find(|s| s.stage == stage)
        .map(|s| s.report.cost)
        .expect("stage ran")
}

#[test]
fn paper_scenario_monte_carlo() {
    let sc = Scenario::paper();
    let np = sc.truth.positions.len();
    let crlb = sc.crlb().expect("identifiable");
    let mut pipeline = Tally::new(np);
    let mut ml = Tally::new(np);
    // The paper as printed (tan form, Frobenius weighting): less efficient,
    // but its reported covariance must still be its own.
    let mut paper = Tally::new(np);
    let mut ctls_costs = Vec::new();
    for seed in 0..RUNS {
        let obs = sc.observe(seed).expect("valid");
        let est = paper_pipeline(&obs, &PipelineOptions::default()).expect("solvable");
        ctls_costs.push(cost_of(&est, Stage::Ctls));
        pipeline.add(&sc, &est, est.report.cost);
        let est = locate(&obs, &LocateOptions::default()).expect("solvable");
        ml.add(&sc, &est, cost_of(&est, Stage::MaximumLikelihood));
        let est = paper_pipeline(&obs, &PipelineOptions::paper()).expect("solvable");
        paper.add(&sc, &est, est.report.cost);
    }
    let (rp, sp) = pipeline.ratio(&crlb, np);
    let (rm, sm) = ml.ratio(&crlb, np);
    eprintln!(
        "RMSE/√CRLB over {RUNS} runs: pipeline {rp:.4} (± {sp:.4}), ML refined {rm:.4} (± {sm:.4}); \
         failures {} and {}; mean iterations {:.1} and {:.1}",
        pipeline.failures,
        ml.failures,
        pipeline.iterations as f64 / RUNS as f64,
        ml.iterations as f64 / RUNS as f64
    );
    let (rpp, spp) = paper.ratio(&crlb, np);
    eprintln!(
        "paper as printed: RMSE/√CRLB {rpp:.4} (± {spp:.4}), {} not converged",
        paper.failures
    );
    assert_eq!(pipeline.failures + ml.failures, 0);
    // The Frobenius weighting is not efficient. The paper study measured
    // 1.115 on its 200 runs; these 500 runs have a standard error of about
    // 0.013, so 1.115 ± 4 of them: measurably above the bound, and not
    // worse than the study.
    assert!((rpp - 1.115).abs() < 4.0 * 0.013, "paper ratio {rpp}");
    assert!((rp - 1.0).abs() < 0.10, "pipeline ratio {rp}");
    assert!((rm - 1.0).abs() < 0.05, "ML ratio {rm}");

    // Minimum costs: the exact model's is χ²(P(M+1) − 2P − P − M) = χ²(54),
    // the pseudo-linear CTLS cost's is χ²(P(M+1) − 4P − M) = χ²(46). The
    // mean of 500 draws of χ²(ν) has standard deviation √(2ν/500) (0.46 and
    // 0.43); allow 4 of them.
    let (dof_ml, dof_ctls) = (54.0, 46.0);
    let ctls_mean = ctls_costs.iter().sum::<f64>() / RUNS as f64;
    eprintln!(
        "mean minimum cost: ML {:.2} (dof {dof_ml}), CTLS {ctls_mean:.2} (dof {dof_ctls})",
        ml.mean_cost()
    );
    assert!((ml.mean_cost() - dof_ml).abs() < 4.0 * (2.0 * dof_ml / RUNS as f64).sqrt());
    assert!((ctls_mean - dof_ctls).abs() < 4.0 * (2.0 * dof_ctls / RUNS as f64).sqrt());

    // Predicted against Monte Carlo covariance, per target. The trace of a
    // sample covariance of 500 errors has relative standard deviation at
    // most √(2/500) ≈ 0.063: ±0.2 is over 3 of them. The whitened error
    // eᵀC⁻¹e has mean 2; pooled over 500 runs its mean has standard
    // deviation 0.063 per target, 0.3 allows for the correlation between
    // targets.
    for (name, t) in [("pipeline", &pipeline), ("ML", &ml), ("paper as printed", &paper)] {
        let mut whitened = 0.0;
        for p in 0..np {
            let mc: f64 = t.err[p].iter().map(|e| e[0] * e[0] + e[1] * e[1]).sum::<f64>() / RUNS as f64;
            let ratio = mc / t.cov[p].trace();
            eprintln!("{name} target {p}: Monte Carlo / predicted position variance {ratio:.3}");
            assert!((ratio - 1.0).abs() < 0.2, "{name} target {p}: ratio {ratio}");
            let inv = t.cov[p].try_inverse().expect("positive definite");
            whitened += t.err[p]
                .iter()
                .map(|e| {
                    let v = nalgebra::Vector2::new(e[0], e[1]);
                    (v.transpose() * inv * v)[(0, 0)]
                })
                .sum::<f64>()
                / (RUNS as f64 * np as f64);
        }
        eprintln!("{name}: mean whitened squared error {whitened:.3} (2 expected)");
        assert!((whitened - 2.0).abs() < 0.3);
    }
}
