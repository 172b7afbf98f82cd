//! One object's 50 grasps as an MCAP file to scrub through in Foxglove:
//! grasp `k` sits at time `k` seconds.
//!
//! Channels (all in the `object` frame, metres):
//! - `/object` (foxglove.SceneUpdate, once at t = 0): the object's mesh;
//! - `/hand` (foxglove.SceneUpdate, one per grasp): the hand's collision
//!   shapes after closing, with the grasp's outcome as entity metadata;
//! - `/tf` (foxglove.FrameTransforms, one per grasp): `object → hand` (the
//!   palm) and `object → {index,middle,ring,thumb}_sensor` (the touch
//!   cameras, looking along their −z).

use std::path::{Path, PathBuf};

use activetouch_geometry::TriMesh;
use activetouch_simulation::grasp::{FingerOutcome, GraspRecord};
use activetouch_simulation::hand::{FINGER_NAMES, HandModel};
use foxglove::schemas::{FrameTransforms, KeyValuePair, SceneEntity, SceneUpdate};

use crate::foxglove_convert::{color, frame_transform, hand_primitives, timestamp, triangle_list};
use crate::writer::{McapFile, ShardError};

const SECOND: u64 = 1_000_000_000;

fn outcome_name(o: FingerOutcome) -> &'static str {
    match o {
        FingerOutcome::Touch => "touch",
        FingerOutcome::NoTouch => "no touch",
        FingerOutcome::NoIntersection => "no intersection",
    }
}

/// Writes the viewer file for one object's grasps; returns its path.
pub fn write_grasp_viewer(
    path: &Path,
    object: &TriMesh,
    hand: &HandModel,
    grasps: &[GraspRecord],
) -> Result<PathBuf, ShardError> {
    let mut file = McapFile::create(path)?;
    file.write(
        "/object",
        0,
        &SceneUpdate {
            deletions: Vec::new(),
            entities: vec![SceneEntity {
                timestamp: Some(timestamp(0)),
                frame_id: "object".into(),
                id: "object".into(),
                triangles: vec![triangle_list(object, color(0.55, 0.65, 0.8, 1.0))],
                ..Default::default()
            }],
        },
    )?;
    for g in grasps {
        let t = g.action as u64 * SECOND;
        let mut metadata = vec![KeyValuePair {
            key: "action".into(),
            value: g.action.to_string(),
        }];
        for (f, name) in FINGER_NAMES.iter().enumerate() {
            metadata.push(KeyValuePair {
                key: (*name).into(),
                value: outcome_name(g.fingers[f]).into(),
            });
        }
        let (cubes, spheres) = if g.placement.is_some() {
            hand_primitives(hand, &g.link_poses, color(0.9, 0.6, 0.2, 0.9))
        } else {
            (Vec::new(), Vec::new())
        };
        file.write(
            "/hand",
            t,
            &SceneUpdate {
                deletions: Vec::new(),
                entities: vec![SceneEntity {
                    timestamp: Some(timestamp(t)),
                    frame_id: "object".into(),
                    id: "hand".into(),
                    metadata,
                    cubes,
                    spheres,
                    ..Default::default()
                }],
            },
        )?;
        let mut transforms = vec![frame_transform("object", "hand", &g.base_pose, t)];
        for (f, name) in FINGER_NAMES.iter().enumerate() {
            transforms.push(frame_transform(
                "object",
                &format!("{name}_sensor"),
                &g.sensor_poses[f],
                t,
            ));
        }
        file.write("/tf", t, &FrameTransforms { transforms })?;
    }
    file.finish()
}
