//! Where a grasp's time goes: `cargo run --release -p activetouch-simulation --example grasp_timing`.
use activetouch_geometry::MeshSource;
use activetouch_geometry::actions::paper_actions;
use activetouch_objects::{ProceduralSettings, generate_object};
use activetouch_simulation::grasp::{GraspSettings, GraspWorld};
use activetouch_simulation::hand::HandModel;
use std::time::Instant;

fn main() {
    let hand = HandModel::allegro_right().unwrap();
    let actions = paper_actions();
    let o = generate_object(2021, 0, &ProceduralSettings::default()).unwrap();
    let mut settings = GraspSettings::default();
    for (label, steps, settle, pred) in [
        ("default", 5, 3, 0.02),
        ("no settle", 5, 0, 0.02),
        ("pred 5 mm", 5, 3, 0.005),
        ("1 step", 1, 0, 0.02),
    ] {
        settings.steps = steps;
        settings.settle_steps = settle;
        settings.prediction_distance = pred;
        let mut w =
            GraspWorld::new(&hand, &o.mesh, &MeshSource::generated("o"), &settings).unwrap();
        let t = Instant::now();
        let mut backoff = 0.0;
        for _ in 0..4 {
            for a in &actions {
                backoff += w.grasp(a).backoff;
            }
        }
        println!(
            "{label:>10}: {:.3} ms/grasp (mean backoff {:.1} mm)",
            t.elapsed().as_secs_f64() * 1e3 / 200.0,
            backoff * 1e3 / 200.0
        );
    }
}
