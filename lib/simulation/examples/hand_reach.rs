//! Where the four sensor pads go while the hand closes, in the hand frame
//! (palm normal +x, fingers +z): for an open pose, the pad centre and the
//! direction the sensor looks at 0, 25, 50, 75 and 100% of the way from open
//! to closed (joint angles interpolated linearly, as the motors drive them),
//! and the open hand's most protruding point along +x. A planning aid for
//! placements: a finger can only touch a surface its pad's sweep reaches.
//! `hand_reach [16 open angles]` (default: the shipped open pose).
use activetouch_geometry::math::isometry_to_parry;
use activetouch_simulation::grasp::link_shape;
use activetouch_simulation::hand::{FINGERS, HandModel};
use nalgebra::Vector3;

fn main() {
    let mut hand = HandModel::allegro_right().unwrap();
    let args: Vec<f32> = std::env::args()
        .skip(1)
        .map(|a| a.parse().unwrap())
        .collect();
    if !args.is_empty() {
        hand.set_open_pose(&args).unwrap();
    }
    let open = hand.open_angles();
    let closed = hand.closed_angles();
    for t in [0.0f32, 0.25, 0.5, 0.75, 1.0] {
        let q: Vec<f32> = open
            .iter()
            .zip(&closed)
            .map(|(o, c)| o + t * (c - o))
            .collect();
        let poses = hand.sensor_poses(&q);
        println!("closing {:.0}%:", t * 100.0);
        for (f, p) in poses.iter().enumerate() {
            let c = p.translation.vector;
            let look = p.rotation * -Vector3::z();
            println!(
                "  {:<6} pad ({:+.3}, {:+.3}, {:+.3}) looks ({:+.2}, {:+.2}, {:+.2})",
                FINGERS[f], c.x, c.y, c.z, look.x, look.y, look.z
            );
        }
    }
    // The open hand's collision shapes as the physics builds them, each
    // one's bounding box in the hand frame.
    let links = hand.link_poses(&open);
    let mut front: (f32, String) = (f32::MIN, String::new());
    for (l, link) in hand.links.iter().enumerate() {
        for s in &link.shapes {
            let (shape, correction) = link_shape(&s.geometry);
            let pose = isometry_to_parry(&(links[l] * s.pose * correction));
            let extent = shape.compute_aabb(&pose).maxs.x;
            if extent > front.0 {
                front = (extent, link.name.clone());
            }
        }
    }
    println!(
        "open hand's front (largest x): {:+.3} m ({})",
        front.0, front.1
    );
}
