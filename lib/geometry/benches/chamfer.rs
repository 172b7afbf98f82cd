//! Chamfer distance at the evaluation size, 30,000 × 30,000 points, both
//! directions, k-d tree builds included, on one thread and on all threads.
//! Target (issue 2): under 25 ms on one thread.
//!
//! Three pairs of clouds, each 30,000 points on spheres of radius 0.25 m
//! (an object's size): two independent samplings of the same sphere (a good
//! reconstruction), a sphere 5 mm smaller (a typical one) and one 3 cm smaller
//! (a poor one: far neighbours make every query visit more leaves).
//! `benches/chamfer_scipy.py` times scipy's cKDTree on the same clouds.

use activetouch_geometry::chamfer::chamfer_distance;
use activetouch_geometry::primitives::icosphere;
use activetouch_geometry::sample::sample_surface;
use criterion::{Criterion, criterion_group, criterion_main};

fn bench_chamfer(c: &mut Criterion) {
    let a = sample_surface(&icosphere(0.25, 4), 30_000, 1);
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let threads = rayon::current_num_threads();
    let all = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    for (name, radius) in [
        ("same_surface", 0.25f32),
        ("gap_5mm", 0.245),
        ("gap_3cm", 0.22),
    ] {
        let b = sample_surface(&icosphere(radius, 4), 30_000, 2);
        let mut group = c.benchmark_group(format!("chamfer_30k_x_30k/{name}"));
        group.bench_function("1_thread", |bench| {
            bench.iter(|| one.install(|| chamfer_distance(&a, &b)))
        });
        group.bench_function(format!("{threads}_threads"), |bench| {
            bench.iter(|| all.install(|| chamfer_distance(&a, &b)))
        });
        group.finish();
    }
}

criterion_group!(benches, bench_chamfer);
criterion_main!(benches);
