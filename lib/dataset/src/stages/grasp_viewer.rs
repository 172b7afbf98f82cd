//! `gen-dataset grasp-viewer`: one object of a recipe, its 50 grasps
//! simulated, written as an MCAP file to scrub through in Foxglove: grasp
//! `k` sits at time `k` seconds.
//!
//! Channels (all in the `object` frame, metres):
//! - `/object` (foxglove.SceneUpdate, once at t = 0): the object's mesh;
//! - `/hand` (foxglove.SceneUpdate, one per grasp): the hand's collision
//!   shapes after closing, with the grasp's outcome as entity metadata;
//! - `/tf` (foxglove.FrameTransforms, one per grasp): `object → hand` (the
//!   palm) and `object → {index,middle,ring,thumb}_sensor` (the touch
//!   cameras, looking along their −z).
//!
//! It lives beside the simulator rather than in the shard crate, so that a
//! reader of the dataset compiles no physics engine.

use std::path::{Path, PathBuf};

use activetouch_config::protocol::FINGER_COUNT;

use activetouch_geometry::actions::paper_actions;
use activetouch_geometry::{MeshSource, TriMesh};
use activetouch_objects::ObjectCatalog;
use activetouch_shards::foxglove_convert::{
    color, frame_transform, pose, timestamp, triangle_list, vector3,
};
use activetouch_shards::writer::{McapFile, ShardError};
use activetouch_simulation::grasp::{FingerOutcome, GraspRecord, GraspWorld};
use activetouch_simulation::hand::{FINGERS, HandModel, LinkGeometry};
use anyhow::{Context, Result, bail};
use foxglove::schemas::{
    Color, CubePrimitive, FrameTransforms, KeyValuePair, SceneEntity, SceneUpdate, SpherePrimitive,
};
use nalgebra::Isometry3;

use crate::recipe::LoadedRecipe;

/// What was written.
pub struct ViewerReport {
    pub path: PathBuf,
    /// Per finger: (touch, no touch, no intersection) counts over 50 grasps.
    pub outcomes: [[usize; 3]; FINGER_COUNT],
}

impl ViewerReport {
    pub fn summary(&self) -> String {
        let mut s = format!("grasp viewer written: {}\n", self.path.display());
        for (f, name) in FINGERS.iter().enumerate() {
            let [t, n, x] = self.outcomes[f];
            s.push_str(&format!(
                "  {name:>6}: {t} touch, {n} no touch, {x} no intersection\n"
            ));
        }
        s.push_str("open it in Foxglove (File > Open local file) and scrub the timeline: grasp k is at t = k s");
        s
    }
}

/// Simulates object `id`'s 50 grasps and writes the viewer file to `out`.
pub fn run(recipe: &LoadedRecipe, id: u64, out: &Path) -> Result<ViewerReport> {
    let r = &recipe.recipe;
    let catalog = ObjectCatalog::new(&r.objects, r.seed, recipe.dir())
        .with_context(|| format!("recipe {}", recipe.path.display()))?;
    if id as usize >= catalog.len() {
        bail!(
            "object {id} does not exist: the recipe has {} objects (0..{})",
            catalog.len(),
            catalog.len()
        );
    }
    let object = catalog.object(id)?;
    let hand = r.hand.load(recipe.dir())?;
    let source = MeshSource::generated(format!("object {id}"));
    let mut world = GraspWorld::new(&hand, &object.mesh, &source, &r.grasps)?;
    let grasps: Vec<_> = paper_actions().iter().map(|a| world.grasp(a)).collect();
    let mut outcomes = [[0usize; 3]; FINGER_COUNT];
    for g in &grasps {
        for (counts, outcome) in outcomes.iter_mut().zip(g.fingers) {
            let k = match outcome {
                FingerOutcome::Touch => 0,
                FingerOutcome::NoTouch => 1,
                FingerOutcome::NoIntersection => 2,
            };
            counts[k] += 1;
        }
    }
    let path = write_grasp_viewer(out, &object.mesh, &hand, &grasps)?;
    Ok(ViewerReport { path, outcomes })
}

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
        for (f, name) in FINGERS.iter().enumerate() {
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
        for (f, name) in FINGERS.iter().enumerate() {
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

/// The hand's collision boxes and spheres, placed by `link_poses` (link
/// frame → the scene's frame).
pub fn hand_primitives(
    hand: &HandModel,
    link_poses: &[Isometry3<f32>],
    color: Color,
) -> (Vec<CubePrimitive>, Vec<SpherePrimitive>) {
    let mut cubes = Vec::new();
    let mut spheres = Vec::new();
    for (l, link) in hand.links.iter().enumerate() {
        for shape in &link.shapes {
            let p = link_poses[l] * shape.pose;
            match shape.geometry {
                LinkGeometry::Box { half_extents } => cubes.push(CubePrimitive {
                    pose: Some(pose(&p)),
                    size: Some(vector3(&(half_extents * 2.0))),
                    color: Some(color),
                }),
                LinkGeometry::Sphere { radius } => spheres.push(SpherePrimitive {
                    pose: Some(pose(&p)),
                    size: Some(vector3(&nalgebra::Vector3::repeat(2.0 * radius))),
                    color: Some(color),
                }),
                // Cylinders and capsules drawn as their bounding boxes.
                LinkGeometry::Cylinder {
                    radius,
                    half_length,
                }
                | LinkGeometry::Capsule {
                    radius,
                    half_length,
                } => cubes.push(CubePrimitive {
                    pose: Some(pose(&p)),
                    size: Some(vector3(&nalgebra::Vector3::new(
                        2.0 * radius,
                        2.0 * radius,
                        2.0 * half_length,
                    ))),
                    color: Some(color),
                }),
            }
        }
    }
    (cubes, spheres)
}
