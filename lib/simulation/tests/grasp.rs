//! Placement and grasps on analytic objects: a sphere and a box.

use activetouch_geometry::actions::paper_actions;
use activetouch_geometry::math::to_parry;
use activetouch_geometry::primitives::{cuboid, icosphere};
use activetouch_geometry::{MeshSource, TriMesh};
use activetouch_simulation::grasp::{FingerOutcome, GraspSettings, GraspWorld, TouchMode};
use activetouch_simulation::hand::{HandModel, MIDDLE_FINGER};
use activetouch_simulation::placement::{DEFAULT_STANDOFF, place_hand};
use nalgebra::Vector3;
use parry3d::query::PointQuery;
use parry3d::shape::TriMesh as ParryTriMesh;

fn parry_mesh(mesh: &TriMesh) -> ParryTriMesh {
    ParryTriMesh::new(
        mesh.positions.iter().map(|&p| to_parry(p)).collect(),
        mesh.triangles.clone(),
    )
    .unwrap()
}

/// The outward normals of the object's own mesh at a surface point: of every
/// triangle within 10 µm of it (one inside a face, several on an edge), by
/// brute force over the mesh (independent of the hull code).
fn mesh_normals_at(mesh: &TriMesh, p: &nalgebra::Point3<f32>) -> Vec<Vector3<f32>> {
    let q = to_parry([p.x, p.y, p.z]);
    (0..mesh.triangle_count())
        .filter(|&t| {
            let [x, y, z] = mesh.triangle_corners(t).map(to_parry);
            parry3d::shape::Triangle::new(x, y, z).distance_to_local_point(q, true) < 1e-5
        })
        .map(|t| {
            let [a, b, c] = mesh
                .triangle_corners(t)
                .map(|v| Vector3::new(v[0], v[1], v[2]));
            (b - a).cross(&(c - a)).normalize()
        })
        .collect()
}

fn objects() -> Vec<(&'static str, TriMesh)> {
    vec![
        ("sphere", icosphere(0.25, 3)),
        ("box", cuboid([0.25, 0.15, 0.1])),
    ]
}

#[test]
fn placement_puts_the_palm_tangent_to_the_surface() {
    let hand = HandModel::allegro_right().unwrap();
    for (name, mesh) in objects() {
        let hull =
            activetouch_geometry::hull::ConvexHull::of_mesh(&mesh, &MeshSource::generated(name))
                .unwrap();
        for action in paper_actions() {
            let p = place_hand(&hand, &hull, &action, DEFAULT_STANDOFF, [0.0, 0.0])
                .expect("a centred object is always hit");
            let normals = mesh_normals_at(&mesh, &p.hit_point);
            assert!(
                !normals.is_empty(),
                "{name} action {}: the hit is not on the mesh",
                action.index
            );
            // The palm faces the surface: its normal is the inward surface normal.
            let angle = normals
                .iter()
                .map(|n| p.palm_normal().angle(&(-n)).to_degrees())
                .fold(f32::INFINITY, f32::min);
            assert!(
                angle < 2.0,
                "{name} action {}: palm {angle:.2}° off the surface normal",
                action.index
            );
            // The middle fingertip's sensor sits at the standoff above the hit point.
            let sensor_in_hand = hand.sensor_poses(&hand.open_angles())[MIDDLE_FINGER];
            let sensor = p.base_pose * sensor_in_hand;
            let offset = sensor.translation.vector - p.hit_point.coords;
            assert!((offset - p.hit_normal.into_inner() * DEFAULT_STANDOFF).norm() < 1e-5);
            // With an aim, the aimed point (the sensor shifted in the palm's
            // plane) sits there instead, the palm turned the same way.
            let aim = [0.02, -0.05];
            let q = place_hand(&hand, &hull, &action, DEFAULT_STANDOFF, aim).unwrap();
            assert!(q.base_pose.rotation.angle_to(&p.base_pose.rotation) < 1e-5);
            let aimed = q.base_pose
                * nalgebra::Point3::from(
                    sensor_in_hand.translation.vector + Vector3::new(0.0, aim[0], aim[1]),
                );
            let offset = aimed - p.hit_point;
            assert!((offset - p.hit_normal.into_inner() * DEFAULT_STANDOFF).norm() < 1e-5);
        }
    }
}

#[test]
fn closed_fingers_do_not_penetrate_and_the_middle_finger_touches_the_sphere() {
    let hand = HandModel::allegro_right().unwrap();
    let settings = GraspSettings::default();
    for (name, mesh) in objects() {
        let src = MeshSource::generated(name);
        let mut world = GraspWorld::new(&hand, &mesh, &src, &settings).unwrap();
        let shape = parry_mesh(&mesh);
        let mut middle_touches = 0;
        for action in paper_actions() {
            let record = world.grasp(&action);
            assert!(record.placement.is_some());
            assert_eq!(record.joint_angles.len(), 16);
            if record.fingers[MIDDLE_FINGER] == FingerOutcome::Touch {
                middle_touches += 1;
            }
            for (group, depth) in world.link_penetrations(&shape) {
                assert!(
                    depth < 1e-3,
                    "{name} action {}: {} is {:.2} mm inside the object",
                    action.index,
                    world.group_names()[group],
                    depth * 1e3
                );
            }
            // Sensor poses are the sensor links' poses, in the object frame.
            for f in 0..4 {
                assert_eq!(record.sensor_poses[f], record.link_poses[hand.sensors[f]]);
            }
        }
        if name == "sphere" {
            assert!(
                middle_touches >= 45,
                "middle finger touched the sphere in {middle_touches}/50"
            );
        }
    }
}

#[test]
fn a_missed_placement_is_reported_as_no_intersection_never_a_touch() {
    let hand = HandModel::allegro_right().unwrap();
    // A small object far off the centre: lines from the action points to the
    // centre pass beside it.
    let mut mesh = icosphere(0.02, 2);
    mesh.map_positions(|p| [p[0] + 0.6, p[1], p[2]]);
    let mut world = GraspWorld::new(
        &hand,
        &mesh,
        &MeshSource::generated("off-centre"),
        &GraspSettings::default(),
    )
    .unwrap();
    let mut missed = 0;
    for action in paper_actions() {
        let r = world.grasp(&action);
        if r.placement.is_none() {
            missed += 1;
            assert_eq!(r.fingers, [FingerOutcome::NoIntersection; 4]);
        } else {
            assert!(!r.fingers.contains(&FingerOutcome::NoIntersection));
        }
    }
    assert!(missed >= 45, "only {missed} of 50 missed");
}

#[test]
fn grasps_are_deterministic() {
    // Actions are always simulated in index order in one world per object;
    // the same sequence gives bit-identical results in a fresh world.
    let hand = HandModel::allegro_right().unwrap();
    let mesh = cuboid([0.25, 0.15, 0.1]);
    let src = MeshSource::generated("box");
    let actions = paper_actions();
    let run = || {
        let mut w = GraspWorld::new(&hand, &mesh, &src, &GraspSettings::default()).unwrap();
        actions.iter().map(|x| w.grasp(x)).collect::<Vec<_>>()
    };
    let (a, b) = (run(), run());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.fingers, y.fingers);
        assert_eq!(
            x.joint_angles
                .iter()
                .map(|v| v.to_bits())
                .collect::<Vec<_>>(),
            y.joint_angles
                .iter()
                .map(|v| v.to_bits())
                .collect::<Vec<_>>()
        );
    }
    assert_eq!(TouchMode::Poking.fingers(), &[MIDDLE_FINGER]);
    assert_eq!(TouchMode::Grasping.fingers().len(), 4);
}

#[test]
fn objects_grasped_in_parallel_match_one_thread() {
    use activetouch_simulation::grasp::grasp_objects;
    let hand = HandModel::allegro_right().unwrap();
    let meshes = [
        icosphere(0.25, 2),
        cuboid([0.25, 0.1, 0.2]),
        cuboid([0.1, 0.25, 0.05]),
    ];
    let objects: Vec<_> = meshes
        .iter()
        .enumerate()
        .map(|(i, m)| (MeshSource::generated(format!("object {i}")), m))
        .collect();
    let actions = paper_actions();
    let settings = GraspSettings::default();
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| grasp_objects(&hand, &objects, &actions, &settings))
    };
    let (one, two) = (run(1), run(2));
    for (a, b) in one.iter().zip(&two) {
        let (a, b) = (a.as_ref().unwrap(), b.as_ref().unwrap());
        assert_eq!(a.len(), 50);
        for (x, y) in a.iter().zip(b) {
            assert_eq!(x, y);
        }
    }
}

/// The closing ("5 maximal joint updates") with nothing in a finger's way
/// takes every one of its joints to its upper limit, and no grasp ever
/// leaves a joint outside its limits. A 2 cm ball under the middle fingertip
/// stops only the middle finger; on the 0.5 m sphere the three fingers
/// stop on the surface.
#[test]
fn fingers_close_to_their_limits_unless_the_object_stops_them() {
    let hand = HandModel::allegro_right().unwrap();
    let limits = hand.limits();
    let settings = GraspSettings::default();
    let ball = icosphere(0.01, 2);
    let mut world =
        GraspWorld::new(&hand, &ball, &MeshSource::generated("ball"), &settings).unwrap();
    for action in paper_actions().iter().step_by(7) {
        let record = world.grasp(action);
        for (k, (&a, &(lo, hi))) in record.joint_angles.iter().zip(&limits).enumerate() {
            assert!(
                a >= lo - 1e-4 && a <= hi + 1e-4,
                "joint {k}: {a} outside [{lo}, {hi}]"
            );
            // Joints 4..8 are the middle finger's: the ball stops them.
            if !(4..8).contains(&k) {
                assert!(
                    (a - hi).abs() < 1e-4,
                    "action {}: joint {k} at {a}, limit {hi}",
                    action.index
                );
            }
        }
    }
    let sphere = icosphere(0.25, 3);
    let mut world =
        GraspWorld::new(&hand, &sphere, &MeshSource::generated("sphere"), &settings).unwrap();
    let mut stopped = 0;
    for action in paper_actions() {
        let record = world.grasp(&action);
        for (k, (&a, &(lo, hi))) in record.joint_angles.iter().zip(&limits).enumerate() {
            assert!(
                a >= lo - 1e-4 && a <= hi + 1e-4,
                "joint {k}: {a} outside [{lo}, {hi}]"
            );
        }
        // The index, middle and ring fingertip joints (3, 7, 11) stop on
        // the surface, short of their limits.
        if [3, 7, 11]
            .iter()
            .all(|&k| record.joint_angles[k] < limits[k].1 - 0.05)
        {
            stopped += 1;
        }
    }
    assert!(
        stopped >= 45,
        "three fingertips stopped on the sphere in {stopped}/50 grasps"
    );
}
