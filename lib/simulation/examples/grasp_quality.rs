//! Grasp quality against settings, for tuning: joint-limit excess, link
//! penetration (sphere and box; share of procedural grasps over 1 mm) and
//! time per grasp. Arguments: groups of five numbers
//! `min_link_mass settle_steps motor_max_torque prediction_distance substeps`, e.g.
//! `cargo run --release -p activetouch-simulation --example grasp_quality -- 0.15 4 0.3 0.005 1`.
use activetouch_geometry::MeshSource;
use activetouch_geometry::actions::paper_actions;
use activetouch_geometry::math::to_parry;
use activetouch_geometry::primitives::{cuboid, icosphere};
use activetouch_objects::{ProceduralSettings, generate_object};
use activetouch_simulation::grasp::{GraspSettings, GraspWorld};
use activetouch_simulation::hand::HandModel;
use parry3d::shape::TriMesh as P;
fn main() {
    let hand = HandModel::allegro_right().unwrap();
    let limits = hand.limits();
    let actions = paper_actions();
    let mut meshes: Vec<_> = (0..3)
        .map(|i| {
            generate_object(2021, i, &ProceduralSettings::default())
                .unwrap()
                .mesh
        })
        .collect();
    meshes.push(icosphere(0.25, 3));
    meshes.push(cuboid([0.25, 0.15, 0.1]));
    let mut args: Vec<f32> = std::env::args()
        .skip(1)
        .map(|a| a.parse().unwrap())
        .collect();
    if args.is_empty() {
        args = vec![0.15, 4.0, 0.4, 0.005, 1.0];
    }
    for c in args.chunks(5) {
        let (mass, settle, torque, pred) = (c[0], c[1] as u32, c[2], c[3]);
        let mut s = GraspSettings::default();
        let t = std::time::Instant::now();
        s.min_link_mass = mass;
        s.settle_steps = settle;
        s.motor_max_torque = torque;
        s.prediction_distance = pred;
        s.substeps = c[4] as u32;
        let (mut worst, mut pen, mut over) = (0f32, 0f32, 0usize);
        for (mi, m) in meshes.iter().enumerate() {
            let shape = P::new(
                m.positions.iter().map(|&p| to_parry(p)).collect(),
                m.triangles.clone(),
            )
            .unwrap();
            let mut w = GraspWorld::new(&hand, m, &MeshSource::generated("o"), &s).unwrap();
            for a in &actions {
                let r = w.grasp(a);
                for (k, &q) in r.joint_angles.iter().enumerate() {
                    let (lo, hi) = limits[k];
                    worst = worst.max((lo - q).max(q - hi));
                }
                let depth = w
                    .link_penetrations(&shape)
                    .into_iter()
                    .map(|(_, d)| d)
                    .fold(0.0f32, f32::max);
                if mi >= 3 {
                    pen = pen.max(depth);
                } else if depth > 0.001 {
                    over += 1;
                }
            }
        }
        println!(
            "substeps {} mass {mass} settle {settle} torque {torque} pred {pred}: worst limit excess {worst:.3} rad, sphere/box penetration {:.2} mm, procedural grasps over 1 mm {}/150, {:.2} ms/grasp",
            c[4],
            pen * 1e3,
            over,
            t.elapsed().as_secs_f64() * 1e3 / 250.0
        );
    }
}
