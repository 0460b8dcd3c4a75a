//! Monte Carlo on the paper's scenario at the paper's noise: the
//! estimators against the Cramér–Rao bound, the minimum costs against their
//! χ² degrees of freedom, and the predicted covariances against the spread
//! of the estimates.

use ctls_radar::{
    Covariance, Estimate, LocateOptions, PipelineOptions, Scenario, Stage, locate, paper_pipeline,
};
use nalgebra::Matrix2;

/// 500 independent draws (seeds 0..500). Every statistic below is compared
/// with its expectation in units of its own standard error, computed from
/// the same runs (the spread of the per-run values over √R), and allowed
/// four of them: with some 30 comparisons in the test, a false alarm from
/// noise alone has probability below 0.2 %. At R = 500 the standard errors
/// come out near 1.2 % for the RMSE/√CRLB ratios and near 5 % for a
/// target's variance ratio (printed below), so the test tells a 5 %
/// inefficiency from none.
const RUNS: u64 = 500;

/// How many standard errors a statistic may sit from its expectation.
const TOLERANCE_SE: f64 = 4.0;

/// Mean and standard error of the mean.
fn mean_se(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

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
            self.cov[p] += cov.position(p).fixed_view::<2, 2>(0, 0) / RUNS as f64;
        }
        self.sq.push(s);
        self.costs.push(cost);
    }

    /// RMSE/√CRLB and its standard error over runs.
    fn ratio(&self, crlb: &Covariance, p: usize) -> (f64, f64) {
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
    // The ML-weighted pipeline and its refinement reach the bound; the
    // Frobenius weighting is measurably less efficient (how much less, its
    // own covariance predicts: checked below).
    assert!((rp - 1.0).abs() < TOLERANCE_SE * sp, "pipeline ratio {rp} ± {sp}");
    assert!((rm - 1.0).abs() < TOLERANCE_SE * sm, "ML ratio {rm} ± {sm}");
    assert!(rpp - 1.0 > TOLERANCE_SE * spp, "paper ratio {rpp} ± {spp}");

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

    // Predicted against Monte Carlo covariance, per target: the mean
    // squared error over the mean predicted variance, and the whitened
    // error eᵀC⁻¹e (mean 2), averaged over the targets of each run (the
    // targets share the biases, so the per-run average carries their
    // correlation into its standard error).
    for (name, t) in [("pipeline", &pipeline), ("ML", &ml), ("paper as printed", &paper)] {
        let mut whitened_per_run = vec![0.0; RUNS as usize];
        for p in 0..np {
            let sq: Vec<f64> = t.err[p].iter().map(|e| e[0] * e[0] + e[1] * e[1]).collect();
            let (mc, se) = mean_se(&sq);
            let trace = t.cov[p].trace();
            let (ratio, ratio_se) = (mc / trace, se / trace);
            eprintln!(
                "{name} target {p}: Monte Carlo / predicted position variance {ratio:.3} ± {ratio_se:.3}"
            );
            assert!(
                (ratio - 1.0).abs() < TOLERANCE_SE * ratio_se,
                "{name} target {p}: ratio {ratio} ± {ratio_se}"
            );
            let inv = t.cov[p].try_inverse().expect("positive definite");
            for (w, e) in whitened_per_run.iter_mut().zip(&t.err[p]) {
                let v = nalgebra::Vector2::new(e[0], e[1]);
                *w += (v.transpose() * inv * v)[(0, 0)] / np as f64;
            }
        }
        let (whitened, se) = mean_se(&whitened_per_run);
        eprintln!("{name}: mean whitened squared error {whitened:.3} ± {se:.3} (2 expected)");
        assert!(
            (whitened - 2.0).abs() < TOLERANCE_SE * se,
            "{name}: {whitened} ± {se}"
        );
    }
}
