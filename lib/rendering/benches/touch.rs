//! Time per grasp for the 4 touch readings (render + readback + the stored
//! depth code; the touch image and points are derived on read), wgpu
//! (lavapipe on CPU machines) and the CPU rasteriser side by side, for one grasp's 4 views per call and for all 200
//! views of an object in one call; and one 256 × 256 vision image.
//! Target (issue 4): under 1 ms per grasp. Run with `LP_NUM_THREADS=1` to
//! keep lavapipe on one core.

use activetouch_objects::{ProceduralSettings, generate_object};
use activetouch_rendering::renderer::{DepthRenderer, read_touches};
use activetouch_simulation::grasp::GraspWorld;
use activetouch_simulation::hand::HandModel;
use criterion::{Criterion, criterion_group, criterion_main};

fn bench_touch(c: &mut Criterion) {
    let hand = HandModel::allegro_right().unwrap();
    let o = generate_object(2021, 1, &ProceduralSettings::default()).unwrap();
    let poses = GraspWorld::default_sensor_views(&hand, &o.mesh, "o").unwrap();
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let mut group = c.benchmark_group("touch_readings");
    group.sample_size(10);
    for renderer in [DepthRenderer::new(true), DepthRenderer::RayCast] {
        let name = renderer.name();
        group.bench_function(format!("{name}/one_grasp_4_views"), |b| {
            b.iter(|| one.install(|| read_touches(&renderer, &o.mesh, &poses[..4])))
        });
        group.bench_function(format!("{name}/object_200_views_per_grasp_x50"), |b| {
            b.iter(|| one.install(|| read_touches(&renderer, &o.mesh, &poses)))
        });
        let setup = activetouch_rendering::vision::VisionSetup::default();
        group.bench_function(format!("{name}/vision_image_256"), |b| {
            b.iter(|| one.install(|| renderer.vision(&o.mesh, &setup, [0.8, 0.4, 0.2])))
        });
    }
    group.finish();
}

criterion_group!(benches, bench_touch);
criterion_main!(benches);
