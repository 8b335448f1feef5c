//! Population hot paths at the sizes RSD uses: a full window of 20 components, batches of 1024 points.
//! `log_prob/serial` vs `log_prob/parallel` is the measurement behind `PARALLEL_MIN_POINTS`.

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use rsd_core::population::Population;
use rsd_core::rng::Rng;

const K: usize = 20;

fn full_population(dim: usize) -> Population {
    let mut pop = Population::new(dim, K, 0.1, 0.1).unwrap();
    let mut rng = Rng::seed_from_u64(0);
    while pop.len() < K {
        let mean: Vec<f64> = (0..dim).map(|_| 2.0 * rng.uniform() - 1.0).collect();
        let std: Vec<f64> = (0..dim).map(|_| 0.1 + 0.4 * rng.uniform()).collect();
        pop.add(&mean, &std).unwrap();
    }
    let scores: Vec<f64> = (0..K).map(|_| rng.normal()).collect();
    pop.set_weights_from_scores(&scores).unwrap();
    pop
}

fn points(n: usize, dim: usize) -> Vec<f64> {
    let mut rng = Rng::seed_from_u64(1);
    (0..n * dim).map(|_| 2.0 * rng.uniform() - 1.0).collect()
}

fn bench_log_prob(c: &mut Criterion) {
    let mut group = c.benchmark_group("log_prob");
    for dim in [2, 4] {
        let pop = full_population(dim);
        for n in [256, 1024, 16384] {
            let z = points(n, dim);
            let label = format!("n{n}_k{K}_d{dim}");
            group.bench_with_input(BenchmarkId::new("serial", &label), &z, |b, z| {
                b.iter(|| pop.log_prob_serial(black_box(z)).unwrap())
            });
            group.bench_with_input(BenchmarkId::new("parallel", &label), &z, |b, z| {
                b.iter(|| pop.log_prob_parallel(black_box(z)).unwrap())
            });
            group.bench_with_input(BenchmarkId::new("dispatched", &label), &z, |b, z| {
                b.iter(|| pop.log_prob(black_box(z)).unwrap())
            });
        }
    }
    group.finish();
}

fn bench_component_log_prob(c: &mut Criterion) {
    let mut group = c.benchmark_group("component_log_prob");
    for dim in [2, 4] {
        let pop = full_population(dim);
        let z = points(1024, dim);
        group.bench_with_input(
            BenchmarkId::from_parameter(format!("n1024_k{K}_d{dim}")),
            &z,
            |b, z| b.iter(|| pop.component_log_prob(black_box(z)).unwrap()),
        );
    }
    group.finish();
}

fn bench_sample(c: &mut Criterion) {
    let mut group = c.benchmark_group("sample");
    for dim in [2, 4] {
        let pop = full_population(dim);
        group.bench_function(format!("n1024_k{K}_d{dim}_clamped"), |b| {
            b.iter(|| pop.sample(black_box(1024), 3, Some((-1.0, 1.0))).unwrap())
        });
    }
    group.finish();
}

fn short() -> Criterion {
    Criterion::default()
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1))
        .sample_size(30)
}

criterion_group! {
    name = benches;
    config = short();
    targets = bench_log_prob, bench_component_log_prob, bench_sample
}
criterion_main!(benches);
