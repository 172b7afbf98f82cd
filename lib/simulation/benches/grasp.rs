//! Grasps per second on one core for ~500-vertex procedural objects: hand
//! placement (hull ray cast, clearance backoff) and the closing physics
//! (5 steps + 3 settle steps) included. Target (issue 3): under 1 ms per grasp.
//! Also the one-off cost of building an object's physics world.

use activetouch_geometry::MeshSource;
use activetouch_geometry::actions::paper_actions;
use activetouch_objects::{ProceduralSettings, generate_object};
use activetouch_simulation::grasp::{GraspSettings, GraspWorld};
use activetouch_simulation::hand::HandModel;
use criterion::{Criterion, criterion_group, criterion_main};

fn bench_grasps(c: &mut Criterion) {
    let hand = HandModel::allegro_right().unwrap();
    let settings = GraspSettings::default();
    let actions = paper_actions();
    let objects: Vec<_> = (0..4)
        .map(|i| generate_object(2021, i, &ProceduralSettings::default()).unwrap())
        .collect();
    let mut group = c.benchmark_group("grasp");
    group.sample_size(20);
    for o in &objects {
        let src = MeshSource::generated(format!("object {}", o.index));
        let mut world = GraspWorld::new(&hand, &o.mesh, &src, &settings).unwrap();
        let name = format!(
            "50_actions/object_{}_{}_{}v",
            o.index,
            o.shape.family,
            o.mesh.vertex_count()
        );
        group.bench_function(name, |b| {
            b.iter(|| {
                for a in &actions {
                    std::hint::black_box(world.grasp(a));
                }
            })
        });
    }
    let o = &objects[0];
    group.bench_function("build_world/object_0", |b| {
        b.iter(|| GraspWorld::new(&hand, &o.mesh, &MeshSource::generated("o"), &settings).unwrap())
    });
    group.finish();
}

criterion_group!(benches, bench_grasps);
criterion_main!(benches);
