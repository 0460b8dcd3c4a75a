//! Criterion benches: the CTLS step and the default estimator, on the
//! paper's scenario and on random scenarios of P targets and M
//! transmitters. Newton iteration counts are printed once per
//! configuration (criterion measures time only).
#![allow(missing_docs)]

// The allocator the tools ship with (see ctls-bench/src/main.rs).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use ctls_core::{LinearSolver, LinearWeights, SolverOptions, Weighting};
use ctls_radar::{
    Case, CtlsEstimate, DoaForm, InitialGuess, LocateOptions, RandomScenario, Scenario, ctls_step,
    initial_guess, locate, ls_start,
};

fn cases() -> Vec<(String, Case)> {
    let mut v = vec![("paper".to_string(), Scenario::paper().observe(1).expect("valid"))];
    for (p, m) in [(8, 10), (100, 10), (1000, 10), (8, 50), (100, 50), (1000, 50)] {
        let sc = Scenario::random(
            &RandomScenario {
                transmitters: m,
                targets: p,
                ..Default::default()
            },
            1,
        )
        .expect("valid configuration");
        v.push((format!("P{p}_M{m}"), sc.observe(1).expect("valid")));
    }
    v
}

fn start(obs: &Case) -> CtlsEstimate {
    let guess = initial_guess(obs, InitialGuess::Paper).expect("regular");
    ls_start(
        obs,
        DoaForm::Robust,
        Weighting::MaximumLikelihood,
        LinearWeights::Ctls(Weighting::MaximumLikelihood),
        &guess,
    )
    .expect("LS start")
}

fn ctls(c: &mut Criterion) {
    let mut group = c.benchmark_group("ctls_step");
    group.sample_size(10);
    let options = {
        let mut o = SolverOptions::default();
        o.covariance = false;
        o
    };
    for (name, obs) in cases() {
        let s = start(&obs);
        let once = ctls_step(&obs, &s, &options).expect("solvable");
        let it = once.stages.last().map_or(0, |r| r.report.iterations);
        eprintln!("ctls_step/{name}: {it} Newton iterations");
        group.bench_with_input(BenchmarkId::from_parameter(&name), &obs, |b, obs| {
            b.iter(|| ctls_step(obs, &s, &options).expect("solvable"))
        });
    }
    group.finish();
}

fn default_estimator(c: &mut Criterion) {
    let mut group = c.benchmark_group("default_estimator");
    group.sample_size(10);
    for (name, obs) in cases() {
        let once = locate(&obs, &LocateOptions::default()).expect("solvable");
        eprintln!(
            "default_estimator/{name}: {} iterations over all stages",
            once.report.iterations
        );
        group.bench_with_input(BenchmarkId::from_parameter(&name), &obs, |b, obs| {
            b.iter(|| locate(obs, &LocateOptions::default()).expect("solvable"))
        });
    }
    group.finish();
}

fn dense_against_schur(c: &mut Criterion) {
    let mut group = c.benchmark_group("linear_algebra");
    group.sample_size(10);
    for (name, obs) in cases()
        .into_iter()
        .filter(|(n, _)| n == "paper" || n == "P100_M10")
    {
        for (label, solver) in [("dense", LinearSolver::Dense), ("schur", LinearSolver::Schur)] {
            let mut options = LocateOptions::default();
            options.pipeline.solver.linear_solver = solver;
            group.bench_with_input(BenchmarkId::new(label, &name), &obs, |b, obs| {
                b.iter(|| locate(obs, &options).expect("solvable"))
            });
        }
    }
    group.finish();
}

criterion_group!(benches, ctls, default_estimator, dense_against_schur);
criterion_main!(benches);
