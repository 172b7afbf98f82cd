//! The grasps stage: each object's 50 grasps simulated, their outcome
//! tables, sensor poses and touch depths.

use activetouch_config::protocol::FINGER_COUNT;
use activetouch_geometry::actions::{Action, paper_actions};
use activetouch_geometry::{MeshSource, TriMesh};
use activetouch_rendering::renderer::{DepthRenderer, TouchReading};
use activetouch_rendering::touch::no_contact_image;
use activetouch_shards::foxglove_convert::{depth_png_image, frame_transform, rgb8_image};
use activetouch_shards::layout::{Stage, action_time_ns, frame, object_time_ns, topic};
use activetouch_shards::manifest::{ShardEntry, SkippedObject};
use activetouch_shards::schema::{FingerTouch, GraspOutcome, Outcome, Pose};
use activetouch_simulation::grasp::{FingerOutcome, GraspRecord, GraspSettings, GraspWorld};
use activetouch_simulation::hand::HandModel;
use anyhow::Result;
use foxglove::messages::FrameTransforms;

use crate::sensing::sense_grasps;

use super::objects::shard_meshes;
use super::vision::renderer;
use super::{Job, in_batches, write_shard};

/// The outcome value of a finger.
fn outcome(o: FingerOutcome) -> Outcome {
    match o {
        FingerOutcome::Touch => Outcome::Touch,
        FingerOutcome::NoTouch => Outcome::NoTouch,
        FingerOutcome::NoIntersection => Outcome::NoIntersection,
    }
}

pub(super) fn make_grasps_shard(ctx: &Job, index: u64) -> Result<ShardEntry> {
    let meshes = shard_meshes(ctx, index)?;
    let (a, b) = ctx.plan.identity.shard_range(index);
    let (depth, name) = renderer(ctx);
    let hand = ctx.hand.as_ref().expect("the hand is loaded for grasps");
    let settings = &ctx.recipe.recipe.grasps;
    let actions = paper_actions();
    write_shard(ctx, Stage::Grasps, index, Some(name.clone()), |file| {
        let t0 = object_time_ns(a);
        file.write(
            topic::NO_CONTACT_IMAGE,
            t0,
            &rgb8_image(&no_contact_image(121, 121), 121, 121, frame::OBJECT, t0),
        )?;
        let mut skipped = Vec::new();
        in_batches(
            a,
            b,
            |id| {
                let Some(mesh) = meshes.get(&id) else {
                    return Ok(None);
                };
                Ok(Some(grasp_object(
                    hand, depth, mesh, id, settings, &actions,
                )))
            },
            |id, grasps| {
                ctx.progress.inc(1);
                let (records, readings) = match grasps {
                    None => return Ok(()),
                    Some(Ok(grasps)) => grasps,
                    Some(Err(reason)) => {
                        ctx.progress.println(&format!(
                            "skipping object {id} in the grasps stage: {reason}"
                        ));
                        skipped.push(SkippedObject { id, reason });
                        return Ok(());
                    }
                };
                for (record, touches) in records.iter().zip(&readings) {
                    let t = action_time_ns(id, record.action);
                    let fingers = (0..FINGER_COUNT)
                        .map(|f| FingerTouch {
                            finger: f as u32,
                            finger_name: activetouch_shards::layout::FINGERS[f].into(),
                            outcome: outcome(record.fingers[f]) as i32,
                            physics_contact: record.physics_contact[f],
                            contact_pixels: touches[f].depth.contact_pixels() as u32,
                            sensor_to_object: Some(Pose::from_isometry(&record.sensor_poses[f])),
                        })
                        .collect();
                    let (hit_point, hit_normal) = match &record.placement {
                        Some(p) => (
                            p.hit_point.coords.iter().map(|&v| v as f64).collect(),
                            p.hit_normal.iter().map(|&v| v as f64).collect(),
                        ),
                        None => (Vec::new(), Vec::new()),
                    };
                    file.write(
                        topic::GRASP_OUTCOME,
                        t,
                        &GraspOutcome {
                            object_id: id,
                            action: record.action as u32,
                            placed: record.placement.is_some(),
                            hit_point,
                            hit_normal,
                            hand_to_object: Some(Pose::from_isometry(&record.base_pose)),
                            backoff_m: record.backoff as f64,
                            joint_angles: record.joint_angles.clone(),
                            fingers,
                        },
                    )?;
                    let mut transforms = vec![frame_transform(
                        frame::OBJECT,
                        frame::HAND,
                        &record.base_pose,
                        t,
                    )];
                    for f in 0..FINGER_COUNT {
                        transforms.push(frame_transform(
                            frame::OBJECT,
                            &frame::sensor(f),
                            &record.sensor_poses[f],
                            t,
                        ));
                    }
                    file.write(topic::TF, t, &FrameTransforms { transforms })?;
                    // Touches only: a finger without contact has the
                    // constant no-contact image and no points, which the
                    // reader supplies from the outcome; a touch stores its
                    // depth code, from which the reader derives its image
                    // and points (FORMAT.md).
                    for (f, touch) in touches.iter().enumerate() {
                        if !touch.touch() {
                            continue;
                        }
                        file.write(
                            &topic::touch_depth(f),
                            t,
                            &depth_png_image(&touch.depth, &frame::sensor(f), t),
                        )?;
                    }
                }
                Ok(())
            },
        )?;
        Ok(skipped)
    })
}

/// One object's 50 grasps and their touch readings, or why the object
/// cannot be grasped (a mesh the physics cannot take, or a panic inside
/// the simulator or renderer): the grasps stage then skips that object,
/// as the objects stage skips a mesh it cannot make, instead of stopping
/// the whole run.
pub fn grasp_object(
    hand: &HandModel,
    depth: &DepthRenderer,
    mesh: &TriMesh,
    id: u64,
    settings: &GraspSettings,
    actions: &[Action],
) -> std::result::Result<(Vec<GraspRecord>, Vec<[TouchReading; FINGER_COUNT]>), String> {
    let source = MeshSource::generated(format!("object {id}"));
    let run = || -> std::result::Result<_, String> {
        let mut world =
            GraspWorld::new(hand, mesh, &source, settings).map_err(|e| e.to_string())?;
        let mut records: Vec<_> = actions.iter().map(|a| world.grasp(a)).collect();
        let readings = sense_grasps(depth, mesh, &mut records);
        Ok((records, readings))
    };
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(run)) {
        Ok(result) => result,
        Err(panic) => {
            let what = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "a panic".into());
            Err(format!("the simulation panicked: {what}"))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use activetouch_geometry::TriMesh;
    use activetouch_geometry::actions::paper_actions;
    use activetouch_simulation::grasp::GraspSettings;

    /// A mesh the physics cannot take (here none at all: no vertices, no
    /// hull) gives the grasps stage a reason to skip the object with, not
    /// an error that stops the run or a panic.
    #[test]
    fn an_object_the_physics_cannot_take_is_skipped_with_a_reason() {
        let flat = TriMesh {
            positions: Vec::new(),
            triangles: Vec::new(),
        };
        let hand = HandModel::allegro_right().unwrap();
        let Err(reason) = grasp_object(
            &hand,
            &DepthRenderer::RayCast,
            &flat,
            7,
            &GraspSettings::default(),
            &paper_actions(),
        ) else {
            panic!("an empty mesh cannot be grasped");
        };
        assert!(reason.contains("object 7"), "{reason}");
    }
}
