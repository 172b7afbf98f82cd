//! The vision stage: each object's pre-rendered image and camera.

use activetouch_rendering::renderer::DepthRenderer;
use activetouch_rendering::vision::VisionSetup;
use activetouch_shards::foxglove_convert::{camera_calibration, frame_transform, rgb8_image};
use activetouch_shards::layout::{Stage, frame, object_time_ns, topic};
use activetouch_shards::manifest::ShardEntry;
use activetouch_shards::schema::{CameraModel, Pose};
use anyhow::Result;
use foxglove::messages::FrameTransforms;
use nalgebra::{Isometry3, UnitQuaternion, Vector3};

use activetouch_rendering::vision::object_color;

use super::objects::shard_meshes;
use super::{Job, in_batches, write_shard};

pub(super) fn renderer<'j>(ctx: &'j Job) -> &'j (DepthRenderer, String) {
    ctx.renderer
        .as_ref()
        .expect("the renderer is made for vision and grasps")
}

pub(super) fn make_vision_shard(ctx: &Job, index: u64) -> Result<ShardEntry> {
    let meshes = shard_meshes(ctx, index)?;
    let (a, b) = ctx.plan.identity.shard_range(index);
    let (depth, name) = renderer(ctx);
    let setup = VisionSetup::default();
    let seed = ctx.recipe.recipe.seed;
    // OpenGL camera (−z forward, +y up) → optical frame (+z forward, +y down).
    let optical = Isometry3::from_parts(
        Default::default(),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f32::consts::PI),
    );
    write_shard(ctx, Stage::Vision, index, Some(name.clone()), |file| {
        in_batches(
            a,
            b,
            |id| {
                Ok(meshes
                    .get(&id)
                    .map(|mesh| depth.vision(mesh, &setup, object_color(seed, id))))
            },
            |id, image| {
                ctx.progress.inc(1);
                let Some(image) = image else { return Ok(()) };
                let t = object_time_ns(id);
                let c = &setup.camera;
                file.write(
                    topic::VISION_IMAGE,
                    t,
                    &rgb8_image(
                        &image.rgb,
                        image.width as u32,
                        image.height as u32,
                        frame::VISION_CAMERA,
                        t,
                    ),
                )?;
                file.write(
                    topic::VISION_CAMERA,
                    t,
                    &CameraModel {
                        object_id: id,
                        fov_y_degrees: c.fov_y_degrees as f64,
                        width: c.width as u32,
                        height: c.height as u32,
                        near: c.near as f64,
                        far: c.far as f64,
                        camera_to_object: Some(Pose::from_isometry(&setup.pose)),
                        object_color: object_color(seed, id).to_vec(),
                        ambient: setup.ambient,
                        lights_xyzi: setup
                            .lights
                            .iter()
                            .flat_map(|(p, i)| [p[0], p[1], p[2], *i])
                            .collect(),
                    },
                )?;
                let optical_frame = format!("{}_optical", frame::VISION_CAMERA);
                file.write(
                    topic::VISION_CALIBRATION,
                    t,
                    &camera_calibration(
                        c.fov_y_degrees as f64,
                        c.width as u32,
                        c.height as u32,
                        &optical_frame,
                        t,
                    ),
                )?;
                file.write(
                    topic::TF,
                    t,
                    &FrameTransforms {
                        transforms: vec![
                            frame_transform(frame::OBJECT, frame::VISION_CAMERA, &setup.pose, t),
                            frame_transform(frame::VISION_CAMERA, &optical_frame, &optical, t),
                        ],
                    },
                )?;
                Ok(())
            },
        )?;
        Ok(Vec::new())
    })
}
