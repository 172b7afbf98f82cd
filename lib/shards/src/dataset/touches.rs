//! A touch as the dataset returns it, assembled from what a shard stores
//! (version 1: image and points; version 2: the depth code, from which both
//! are derived), one by one or streamed in file order.

use crate::foxglove_convert::{depth_of_png_image, points_of_cloud, rgb8_of_image};
use crate::layout::{action_time_ns, key_of_time, topic};
use crate::reader::{ReadError, ShardReader};
use crate::schema::{FingerTouch, GraspOutcome, Outcome};
use activetouch_sensor::TouchDepth;
use activetouch_sensor::touch::SENSING_CAMERA;
use foxglove::messages::{CompressedImage, PointCloud, RawImage};
use prost::Message;

use super::*;

/// What a shard stores of one touch.
#[derive(Clone, Copy)]
pub(crate) enum Stored<'a> {
    /// Format version 1: the image and the local points.
    ImageAndPoints(&'a RawImage, &'a PointCloud),
    /// Format version 2: the depth code, from which both are derived.
    Depth(&'a CompressedImage),
}

/// A finger's record from its outcome and, for a touch, what the shard
/// stores of it (other fingers have the constant no-contact image, no
/// points).
pub(crate) fn assemble_touch(
    shard: &ShardReader,
    outcome: &GraspOutcome,
    finger: usize,
    touch: Option<Stored>,
    no_contact: &[u8],
) -> Result<TouchRecord, DatasetError> {
    let fail = |p: String| {
        DatasetError::Read(ReadError {
            path: shard.path().to_path_buf(),
            problem: format!(
                "object {} action {} finger {finger}: {p}",
                outcome.object_id, outcome.action
            ),
        })
    };
    let f = outcome.fingers.get(finger).ok_or_else(|| {
        fail(format!(
            "the outcome lists {} fingers",
            outcome.fingers.len()
        ))
    })?;
    let sensor_to_object = f.sensor_to_object.unwrap_or_default().to_isometry();
    if touch.is_some() != (f.outcome() == Outcome::Touch) {
        return Err(fail(format!(
            "outcome {:?} with{} touch messages",
            f.outcome(),
            if touch.is_some() { "" } else { "out" }
        )));
    }
    let (image, local_points) = match touch {
        Some(Stored::ImageAndPoints(image, cloud)) => (
            rgb8_of_image(image).map_err(fail)?,
            points_of_cloud(cloud).map_err(fail)?,
        ),
        Some(Stored::Depth(depth)) => stored_depth(depth, f)
            .map_err(fail)?
            .image_and_points(&sensor_to_object),
        None => (no_contact.to_vec(), Vec::new()),
    };
    Ok(TouchRecord {
        object_id: outcome.object_id,
        action: outcome.action as usize,
        finger,
        outcome: f.outcome(),
        image,
        local_points,
        sensor_to_object,
    })
}

/// The depth code a touch's PNG holds, checked against its finger's
/// outcome (a touch, with as many contact pixels as it says).
pub(crate) fn stored_depth(image: &CompressedImage, f: &FingerTouch) -> Result<TouchDepth, String> {
    let depth = depth_of_png_image(image, SENSING_CAMERA.width, SENSING_CAMERA.height)?;
    // (A touch: at least one pixel, as many as the outcome counted.)
    let pixels = depth.contact_pixels();
    if pixels != f.contact_pixels as usize || pixels == 0 {
        return Err(format!(
            "the depth image has {pixels} contact pixels, the outcome says {}",
            f.contact_pixels
        ));
    }
    Ok(depth)
}

/// The touches of one grasps shard in file order, for the objects in `wanted`.
pub(crate) fn stream_touches(
    shard: &ShardReader,
    format_version: u32,
    wanted: std::collections::HashSet<u64>,
    no_contact: std::sync::Arc<Vec<u8>>,
) -> impl Iterator<Item = Result<TouchRecord, DatasetError>> + '_ {
    let images: Vec<String> = (0..4).map(topic::touch_image).collect();
    let points: Vec<String> = (0..4).map(topic::touch_points).collect();
    let depths: Vec<String> = (0..4).map(topic::touch_depth).collect();
    let mut outcome: Option<GraspOutcome> = None;
    let mut pending: [Option<RawImage>; 4] = Default::default();
    shard
        .messages()
        .filter_map(move |m| {
            let m = match m {
                Ok(m) => m,
                Err(e) => return Some(vec![Err(e.into())]),
            };
            let (object, action) = key_of_time(m.log_time);
            if action.is_none() || !wanted.contains(&object) {
                return None;
            }
            let bad = |what: &str, e: prost::DecodeError| {
                Some(vec![Err(DatasetError::Read(ReadError {
                    path: shard.path().to_path_buf(),
                    problem: format!("{what} at {} ns does not decode: {e}", m.log_time),
                }))])
            };
            if m.topic == topic::GRASP_OUTCOME {
                let o = match GraspOutcome::decode(m.data.as_slice()) {
                    Ok(o) => o,
                    Err(e) => return bad(&m.topic, e),
                };
                // Fingers without a touch are complete with the outcome alone.
                let records: Vec<_> = (0..4)
                    .filter(|&f| {
                        o.fingers
                            .get(f)
                            .is_some_and(|x| x.outcome() != Outcome::Touch)
                    })
                    .map(|f| assemble_touch(shard, &o, f, None, &no_contact))
                    .collect();
                outcome = Some(o);
                return Some(records);
            }
            let missing = |what: &str| {
                Some(vec![Err(DatasetError::Read(ReadError {
                    path: shard.path().to_path_buf(),
                    problem: format!("{} at {} ns comes without its {what}", m.topic, m.log_time),
                }))])
            };
            let this_outcome = || {
                outcome
                    .as_ref()
                    .filter(|o| action_time_ns(o.object_id, o.action as usize) == m.log_time)
            };
            if format_version >= 2 {
                let f = depths.iter().position(|t| *t == m.topic)?;
                let depth = match CompressedImage::decode(m.data.as_slice()) {
                    Ok(d) => d,
                    Err(e) => return bad(&m.topic, e),
                };
                let Some(o) = this_outcome() else {
                    return missing("grasp outcome");
                };
                return Some(vec![assemble_touch(
                    shard,
                    o,
                    f,
                    Some(Stored::Depth(&depth)),
                    &[],
                )]);
            }
            if let Some(f) = images.iter().position(|t| *t == m.topic) {
                match RawImage::decode(m.data.as_slice()) {
                    Ok(i) => pending[f] = Some(i),
                    Err(e) => return bad(&m.topic, e),
                }
                return None;
            }
            let f = points.iter().position(|t| *t == m.topic)?;
            let cloud = match PointCloud::decode(m.data.as_slice()) {
                Ok(c) => c,
                Err(e) => return bad(&m.topic, e),
            };
            let Some(o) = this_outcome() else {
                return missing("grasp outcome");
            };
            let Some(image) = pending[f].take() else {
                return missing("image");
            };
            Some(vec![assemble_touch(
                shard,
                o,
                f,
                Some(Stored::ImageAndPoints(&image, &cloud)),
                &[],
            )])
        })
        .flatten()
}
