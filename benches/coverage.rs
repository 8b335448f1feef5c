//! CoverageGrid: `add` of 30,000 points (100 trajectories of 300 steps, the authors' evaluation).

use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use rsd_core::coverage::CoverageGrid;
use rsd_core::rng::Rng;

fn bench(c: &mut Criterion) {
    let mut rng = Rng::seed_from_u64(0);
    // Random walks in a 40 × 40 box, like maze trajectories: many repeats per cell.
    let mut xy = Vec::with_capacity(60_000);
    for _ in 0..100 {
        let (mut x, mut y) = (rng.uniform() * 40.0, rng.uniform() * 40.0);
        for _ in 0..300 {
            x = (x + rng.normal() * 0.3).clamp(0.0, 40.0);
            y = (y + rng.normal() * 0.3).clamp(0.0, 40.0);
            xy.push(x);
            xy.push(y);
        }
    }
    let mut group = c.benchmark_group("coverage");
    group
        .sample_size(30)
        .measurement_time(Duration::from_secs(2))
        .warm_up_time(Duration::from_millis(500));
    group.throughput(Throughput::Elements(30_000));
    group.bench_function("add_30000", |b| {
        b.iter(|| {
            let mut g = CoverageGrid::new(1.0).expect("valid bin");
            g.add(&xy).expect("finite points");
            g.count()
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
