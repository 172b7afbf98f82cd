//! Chamfer distance at the evaluation size, 30,000 × 30,000 points, both
//! directions, k-d tree builds included: on one thread and on all threads.
//! Target (issue 2): under 25 ms on one thread.

use activetouch_geometry::chamfer::chamfer_distance;
use activetouch_geometry::primitives::icosphere;
use activetouch_geometry::sample::sample_surface;
use criterion::{Criterion, criterion_group, criterion_main};

fn bench_chamfer(c: &mut Criterion) {
    let a = sample_surface(&icosphere(0.25, 4), 30_000, 1);
    let b = sample_surface(&icosphere(0.22, 4), 30_000, 2);
    let mut group = c.benchmark_group("chamfer_30k_x_30k");
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    group.bench_function("1_thread", |bench| {
        bench.iter(|| one.install(|| chamfer_distance(&a, &b)))
    });
    let threads = rayon::current_num_threads();
    let all = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    group.bench_function(format!("{threads}_threads"), |bench| {
        bench.iter(|| all.install(|| chamfer_distance(&a, &b)))
    });
    group.finish();
}

criterion_group!(benches, bench_chamfer);
criterion_main!(benches);
