//! The shipped Allegro hand: structure and forward kinematics against poses
//! computed by hand from the URDF's numbers.

use std::f32::consts::FRAC_PI_2;

use activetouch_simulation::hand::{HandModel, MIDDLE_FINGER};
use nalgebra::{Point3, Vector3};

fn hand() -> HandModel {
    HandModel::allegro_right().unwrap()
}

fn close(a: Vector3<f32>, b: Vector3<f32>) -> bool {
    (a - b).norm() < 1e-5
}

#[test]
fn sixteen_joints_with_the_reference_limits() {
    let h = hand();
    assert_eq!(h.dof(), 16);
    let limits = h.limits();
    let expected = [
        (-0.47, 0.47),
        (-0.196, 1.61),
        (-0.174, 1.709),
        (-0.227, 1.618),
    ];
    for finger in 0..3 {
        for k in 0..4 {
            assert_eq!(
                limits[4 * finger + k],
                expected[k],
                "finger {finger} joint {k}"
            );
        }
    }
    assert_eq!(
        &limits[12..],
        &[
            (0.263, 1.396),
            (-0.105, 1.163),
            (-0.189, 1.644),
            (-0.162, 1.719)
        ]
    );
    let names = h.joint_names();
    assert_eq!(names[0], "joint_0.0");
    assert_eq!(names[15], "joint_15.0");
    // The release's opposed thumb, then the fallbacks.
    assert_eq!(h.open_angles()[12], 1.2);
    assert_eq!(h.open_pose_candidates().len(), 4);
    assert_eq!(h.open_pose_candidates()[3][12], 0.263);
}

#[test]
fn forward_kinematics_at_zero_matches_the_urdf_sums() {
    let h = hand();
    let zero = vec![0.0; 16];
    let s = h.sensor_poses(&zero);
    // Middle finger: joint_4 at z 0.0007, then 0.0164 + 0.054 + 0.0384 up to
    // the distal joint, and the sensor 0.0267 along the distal link.
    let middle = s[MIDDLE_FINGER];
    assert!(close(
        middle.translation.vector,
        Vector3::new(0.0, 0.0, 0.0007 + 0.0164 + 0.054 + 0.0384 + 0.0267)
    ));
    // The camera looks out of the pad (+x of the hand at zero) with image up
    // along the finger (+z).
    assert!(close(middle * Vector3::new(0.0, 0.0, -1.0), Vector3::x()));
    assert!(close(middle * Vector3::y(), Vector3::z()));
    // Index finger: base at y 0.0435, z −0.001542, tilted by −5° about x.
    let a = -0.087_266_46f32;
    let len = 0.0164 + 0.054 + 0.0384 + 0.0267;
    let expected =
        Vector3::new(0.0, 0.0435, -0.001542) + Vector3::new(0.0, -a.sin(), a.cos()) * len;
    assert!(
        close(s[0].translation.vector, expected),
        "{:?} vs {expected:?}",
        s[0].translation.vector
    );
    // Ring finger mirrors the index finger in y.
    let ring = s[2].translation.vector;
    assert!(close(
        ring,
        Vector3::new(expected.x, -expected.y, expected.z)
    ));
}

#[test]
fn forward_kinematics_at_chosen_angles_matches_hand_computation() {
    let h = hand();
    // Middle finger: proximal joint (about +y) at 90°, others 0: the finger
    // bends towards +x after the first 0.0164 m.
    let mut angles = vec![0.0; 16];
    angles[5] = FRAC_PI_2;
    let m = h.sensor_poses(&angles)[MIDDLE_FINGER];
    assert!(close(
        m.translation.vector,
        Vector3::new(0.054 + 0.0384 + 0.0267, 0.0, 0.0007 + 0.0164)
    ));
    // The pad now faces −z (back towards the palm's base).
    assert!(close(m * Vector3::new(0.0, 0.0, -1.0), -Vector3::z()));

    // Middle finger abducted by 0.3 rad about z and distal joint at 0.5 rad:
    // rotate the distal offset by the distal angle, then everything by the abduction.
    let mut angles = vec![0.0; 16];
    angles[4] = 0.3;
    angles[7] = 0.5;
    let m = h.sensor_poses(&angles)[MIDDLE_FINGER];
    let distal_joint = Vector3::new(0.0, 0.0, 0.0007 + 0.0164 + 0.054 + 0.0384);
    let distal = Vector3::new(0.0267 * 0.5f32.sin(), 0.0, 0.0267 * 0.5f32.cos());
    let (s, c) = 0.3f32.sin_cos();
    let rotated = Vector3::new(
        c * distal.x - s * distal.y,
        s * distal.x + c * distal.y,
        distal.z,
    );
    assert!(
        close(m.translation.vector, distal_joint + rotated),
        "{:?}",
        m.translation.vector
    );

    // Every link pose is the parent pose times the joint transform.
    let poses = h.link_poses(&angles);
    for j in &h.joints {
        let expected = poses[j.parent]
            * j.transform(if j.name == "joint_7.0" {
                0.5
            } else if j.name == "joint_4.0" {
                0.3
            } else {
                0.0
            });
        assert!((poses[j.child].to_homogeneous() - expected.to_homogeneous()).norm() < 1e-5);
    }
}

#[test]
fn finger_chains_end_at_their_sensors() {
    let h = hand();
    for f in 0..4 {
        let chain = h.finger_chain(f);
        assert_eq!(*chain.last().unwrap(), h.sensors[f]);
        let revolute = chain
            .iter()
            .filter(|&&l| {
                let j = h.links[l].parent_joint.unwrap();
                matches!(
                    h.joints[j].kind,
                    activetouch_simulation::hand::JointKind::Revolute { .. }
                )
            })
            .count();
        assert_eq!(revolute, 4, "finger {f}");
    }
    // The thumb opposes the fingers: at its closed pose its sensor is on the
    // palm side (+x) of the hand.
    let closed = h.closed_angles();
    let thumb = h.sensor_poses(&closed)[3];
    assert!(thumb.translation.x > 0.0, "{:?}", thumb.translation);
    let _ = Point3::<f32>::origin();
}

#[test]
fn a_hand_without_the_named_sensor_frames_is_refused() {
    let e = HandModel::load_text(
        activetouch_simulation::hand::DEFAULT_HAND_URDF,
        std::path::Path::new(activetouch_simulation::hand::DEFAULT_HAND_SOURCE),
        &[
            "index_sensor",
            "middle_sensor",
            "ring_sensor",
            "pinky_sensor",
        ]
        .map(String::from),
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("allegro_right.urdf") && e.contains("pinky_sensor"),
        "{e}"
    );
}

#[test]
fn another_urdf_hand_can_be_swapped_in_by_config() {
    use activetouch_simulation::hand::HandConfig;
    // The shipped hand with its sensor links renamed, as a user's own file.
    let text = activetouch_simulation::hand::DEFAULT_HAND_URDF.replace("_sensor\"", "_cam\"");
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("my_hand.urdf"), text).unwrap();
    let config: HandConfig = toml::from_str(
        "urdf = \"my_hand.urdf\"\nsensor_frames = [\"index_cam\", \"middle_cam\", \"ring_cam\", \"thumb_cam\"]\n",
    )
    .unwrap();
    let h = config.load(dir.path()).unwrap();
    assert_eq!(h.dof(), 16);
    assert_eq!(h.links[h.sensors[1]].name, "middle_cam");
    // Without an open pose a custom hand opens at zeros clamped into its limits.
    assert_eq!(h.open_angles()[12], 0.263);
    assert_eq!(h.open_angles()[14], 0.0);
    // A missing file is named in the error.
    let bad: HandConfig = toml::from_str("urdf = \"nope.urdf\"\n").unwrap();
    assert!(
        bad.load(dir.path())
            .unwrap_err()
            .to_string()
            .contains("nope.urdf")
    );
}
