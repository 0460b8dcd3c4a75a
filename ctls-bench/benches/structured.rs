//! Criterion benches of ctls-core beyond radar (the `structured` runner's
//! problems): the errors-in-variables ARX and Hankel linear-prediction
//! solves on the sparse path at n = 10³ and 10⁴ and on the dense path at
//! n = 10², the circle with two noise terms per row against the
//! one-term geometric circle, and experiments whose noise is coupled
//! within each (by blocks at 10² and 10³ experiments, stated whole on the
//! sparse path at 10²).
#![allow(missing_docs)]

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[path = "../../ctls-core/examples/problems/mod.rs"]
mod problems;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use ctls_core::{CtlsSolver, SolverOptions, Storage};

fn solver(storage: Storage) -> CtlsSolver {
    let mut o = SolverOptions::default();
    o.storage = storage;
    CtlsSolver::new(o).expect("valid options")
}

fn toeplitz_hankel(c: &mut Criterion) {
    let mut group = c.benchmark_group("structured");
    group.sample_size(10);
    for (n, storage, name) in [
        (100, Storage::Dense, "dense"),
        (100, Storage::Sparse, "sparse"),
        (1000, Storage::Sparse, "sparse"),
        (10_000, Storage::Sparse, "sparse"),
    ] {
        let s = solver(storage);
        let arx = problems::arx(n, 0.5, 0.3, 1);
        let start = arx.noisy.least_squares().expect("LS");
        group.bench_with_input(BenchmarkId::new(format!("arx_{name}"), n), &n, |b, _| {
            b.iter(|| s.solve(&arx.noisy, &start).expect("solves"))
        });
        let lp = problems::harmonic(n, 0.1, 1);
        let start = lp.noisy.total_least_squares().expect("TLS");
        group.bench_with_input(BenchmarkId::new(format!("hankel_{name}"), n), &n, |b, _| {
            b.iter(|| s.solve(&lp.noisy, &start).expect("solves"))
        });
    }
    group.finish();
}

fn circles(c: &mut Criterion) {
    let mut group = c.benchmark_group("circle");
    let s = solver(Storage::Auto);
    for n in [20, 200] {
        for (single, name) in [(false, "two_terms"), (true, "one_term")] {
            let (noisy, _, _) = problems::circle(n, 0.3, false, single, 1);
            let start = problems::circle_least_squares(&noisy);
            group.bench_with_input(BenchmarkId::new(name, n), &n, |b, _| {
                b.iter(|| s.solve_separable(&noisy, &start).expect("solves"))
            });
        }
    }
    group.finish();
}

fn experiments(c: &mut Criterion) {
    let mut group = c.benchmark_group("experiments");
    group.sample_size(10);
    let (auto, sparse) = (solver(Storage::Auto), solver(Storage::Sparse));
    for n in [100, 1000] {
        let (noisy, _, _) = problems::experiments(n, 0.3, 0.2, 1);
        let start = noisy.least_squares();
        group.bench_with_input(BenchmarkId::new("coupled", n), &n, |b, _| {
            b.iter(|| auto.solve_coupled(&noisy, &start).expect("solves"))
        });
        if n == 100 {
            let whole = noisy.whole();
            group.bench_with_input(BenchmarkId::new("whole_sparse", n), &n, |b, _| {
                b.iter(|| sparse.solve(&whole, &start).expect("solves"))
            });
        }
    }
    group.finish();
}

criterion_group!(benches, toeplitz_hankel, circles, experiments);
criterion_main!(benches);
