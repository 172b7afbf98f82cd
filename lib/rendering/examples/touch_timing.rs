//! Breakdown of the time of one object's 200 touch readings: depth render
//! (+ readback), touch formula, local points; and the formula alone on
//! synthetic full- and half-contact images (`ONLY_FORMULA=1` stops there).
//! `LP_NUM_THREADS=1 taskset -c 0` for one core.

use std::time::Instant;

use activetouch_objects::{ProceduralSettings, generate_object};
use activetouch_rendering::camera::contact_points;
use activetouch_rendering::renderer::DepthRenderer;
use activetouch_rendering::touch::{MAX_DEPTH, touch_image};
use activetouch_simulation::grasp::GraspWorld;
use activetouch_simulation::hand::HandModel;

fn main() {
    formula_alone();
    if std::env::var_os("ONLY_FORMULA").is_some() {
        return;
    }
    let hand = HandModel::allegro_right().unwrap();
    let o = generate_object(2021, 1, &ProceduralSettings::default()).unwrap();
    let poses = GraspWorld::default_sensor_views(&hand, &o.mesh, "o").unwrap();
    let gpu = DepthRenderer::new(true);
    let cube = activetouch_geometry::primitives::cuboid([0.1, 0.1, 0.1]);
    println!("object {} triangles", o.mesh.triangle_count());
    for (name, mesh) in [("cube", &cube), ("object", &o.mesh)] {
        let t = Instant::now();
        for _ in 0..5 {
            std::hint::black_box(gpu.depths(
                mesh,
                &activetouch_rendering::touch::SENSING_CAMERA,
                &poses,
            ));
        }
        println!(
            "{name} 200 views: {:.3} ms per call",
            t.elapsed().as_secs_f64() / 5.0 * 1e3
        );
    }
    for n in [1usize, 4, 20, 50, 100, 200] {
        let t = Instant::now();
        for _ in 0..5 {
            std::hint::black_box(gpu.depths(
                &o.mesh,
                &activetouch_rendering::touch::SENSING_CAMERA,
                &poses[..n],
            ));
        }
        println!(
            "{n} views: {:.3} ms per call",
            t.elapsed().as_secs_f64() / 5.0 * 1e3
        );
    }
    for renderer in [gpu, DepthRenderer::RayCast] {
        let camera = activetouch_rendering::touch::SENSING_CAMERA;
        let _ = renderer.depths(&o.mesh, &camera, &poses);
        let reps = 5;
        let (mut td, mut tt, mut tp) = (0.0, 0.0, 0.0);
        let mut contact = 0usize;
        for _ in 0..reps {
            let t0 = Instant::now();
            let depths = renderer.depths(&o.mesh, &camera, &poses);
            let t1 = Instant::now();
            let imgs: Vec<_> = depths
                .iter()
                .map(|d| touch_image(&d.depth, d.width, d.height, MAX_DEPTH))
                .collect();
            let t2 = Instant::now();
            let pts: Vec<_> = depths
                .iter()
                .zip(&poses)
                .map(|(d, p)| contact_points(&camera, d, p, MAX_DEPTH))
                .collect();
            let t3 = Instant::now();
            contact = pts.iter().map(|p| p.len()).sum();
            std::hint::black_box((imgs, pts));
            td += (t1 - t0).as_secs_f64();
            tt += (t2 - t1).as_secs_f64();
            tp += (t3 - t2).as_secs_f64();
        }
        let per_grasp = |t: f64| t / reps as f64 / 50.0 * 1e3;
        println!(
            "{}: per grasp depth {:.3} ms, touch formula {:.3} ms, points {:.3} ms ({} contact px)",
            renderer.name(),
            per_grasp(td),
            per_grasp(tt),
            per_grasp(tp),
            contact
        );
    }
}

/// Touch formula alone on a full-contact image.
pub fn formula_alone() {
    let depth: Vec<f32> = (0..121 * 121)
        .map(|i| 0.01 + 1e-5 * (i % 121) as f32)
        .collect();
    let time = |what: &str, depth: &[f32]| {
        let t = Instant::now();
        for _ in 0..200 {
            std::hint::black_box(touch_image(depth, 121, 121, MAX_DEPTH));
        }
        println!(
            "{what} touch image: {:.1} µs",
            t.elapsed().as_secs_f64() / 200.0 * 1e6
        );
    };
    time("full-contact", &depth);
    let mut half = depth.clone();
    half[..60 * 121].iter_mut().for_each(|d| *d = 0.0);
    time("half-contact", &half);
}
