//! SeenBuffer: tree build, 16 nearest / argmax-log-prob queries, and the brute-force reference,
//! for N ∈ {1e3, 1e4, 1e5, 3e5} and d ∈ {2, 4}; plus the chunked maximum at RSD's sizes and a large
//! batch of queries (where rayon kicks in). Short measurement times: the whole file runs in ~2-3 min.

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use rsd_core::rng::Rng;
use rsd_core::seen::{brute_force, SeenBuffer};

const QUERIES: usize = 16;

fn uniform(rng: &mut Rng, n: usize, lo: f64, hi: f64) -> Vec<f64> {
    (0..n).map(|_| lo + (hi - lo) * rng.uniform()).collect()
}

struct Case {
    dim: usize,
    points: Vec<f64>,
    means: Vec<f64>,
    stds: Vec<f64>,
}

fn case(n: usize, dim: usize, queries: usize) -> Case {
    let mut rng = Rng::seed_from_u64((n * 10 + dim) as u64);
    Case {
        dim,
        points: uniform(&mut rng, n * dim, -1.0, 1.0),
        means: uniform(&mut rng, queries * dim, -1.0, 1.0),
        stds: uniform(&mut rng, queries * dim, 0.1, 0.5),
    }
}

fn built(c: &Case) -> SeenBuffer {
    let mut buf = SeenBuffer::new(c.dim).expect("dim > 0");
    buf.extend(&c.points).expect("finite points");
    buf.rebuild_index();
    buf
}

fn bench_sizes(c: &mut Criterion) {
    let mut group = c.benchmark_group("seen");
    for dim in [2, 4] {
        for n in [1_000, 10_000, 100_000, 300_000] {
            let cs = case(n, dim, QUERIES);
            let label = format!("n{n}_d{dim}");
            let mut buf = built(&cs);
            group.bench_function(BenchmarkId::new("build", &label), |b| {
                b.iter(|| buf.rebuild_index())
            });
            group.bench_function(BenchmarkId::new("nearest16", &label), |b| {
                b.iter(|| buf.nearest(black_box(&cs.means)).expect("valid"))
            });
            group.bench_function(BenchmarkId::new("argmax16", &label), |b| {
                b.iter(|| {
                    buf.argmax_log_prob(black_box(&cs.means), &cs.stds, None)
                        .expect("valid")
                })
            });
            group.bench_function(BenchmarkId::new("brute_nearest16", &label), |b| {
                b.iter(|| brute_force::nearest(&cs.points, dim, black_box(&cs.means)))
            });
            group.bench_function(BenchmarkId::new("brute_argmax16", &label), |b| {
                b.iter(|| {
                    brute_force::argmax_log_prob(&cs.points, dim, black_box(&cs.means), &cs.stds)
                })
            });
        }
    }
    group.finish();
}

/// RSD's confidence term: 16 Gaussians against 16 chunks of the previous stage's final states
/// (96..960 points), and a larger buffer where chunks get their own trees.
fn bench_chunked(c: &mut Criterion) {
    let mut group = c.benchmark_group("seen_chunked");
    for n in [960, 10_000] {
        let cs = case(n, 4, QUERIES);
        let mut buf = built(&cs);
        group.bench_function(BenchmarkId::new("argmax16_k16", format!("n{n}_d4")), |b| {
            b.iter(|| {
                buf.argmax_log_prob(black_box(&cs.means), &cs.stds, Some(16))
                    .expect("valid")
            })
        });
    }
    group.finish();
}

/// Many queries at once (above the rayon threshold).
fn bench_many_queries(c: &mut Criterion) {
    let mut group = c.benchmark_group("seen_many");
    let cs = case(100_000, 4, 1024);
    let mut buf = built(&cs);
    group.bench_function("argmax1024/n100000_d4", |b| {
        b.iter(|| {
            buf.argmax_log_prob(black_box(&cs.means), &cs.stds, None)
                .expect("valid")
        })
    });
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2))
        .sample_size(10);
    targets = bench_sizes, bench_chunked, bench_many_queries
}
criterion_main!(benches);
