//! A touch as the dataset returns it, assembled from what a shard stores
//! (version 1: image and points; version 2: the depth code, from which both
//! are derived), one by one or streamed in file order.

use crate::foxglove_convert::{depth_of_png_image, points_of_cloud, rgb8_of_image};
use crate::layout::{action_time_ns, key_of_time, topic};
use crate::reader::{RawMessage, ShardReader};
use crate::schema::{FingerTouch, GraspOutcome, Outcome};
use activetouch_config::protocol::FINGER_COUNT;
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
        DatasetError::Read(shard.fail(format!(
            "object {} action {} finger {finger}: {p}",
            outcome.object_id, outcome.action
        )))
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
    let mut stream = TouchStream {
        shard,
        format_version,
        no_contact,
        images: (0..FINGER_COUNT).map(topic::touch_image).collect(),
        points: (0..FINGER_COUNT).map(topic::touch_points).collect(),
        depths: (0..FINGER_COUNT).map(topic::touch_depth).collect(),
        outcome: None,
        pending: Default::default(),
    };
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
            match stream.on_message(&m) {
                Ok(records) if records.is_empty() => None,
                Ok(records) => Some(records),
                Err(e) => Some(vec![Err(e)]),
            }
        })
        .flatten()
}

/// What [`stream_touches`] holds between messages: the current grasp's
/// outcome and (version 1) the images waiting for their points.
struct TouchStream<'a> {
    shard: &'a ShardReader,
    format_version: u32,
    no_contact: std::sync::Arc<Vec<u8>>,
    images: Vec<String>,
    points: Vec<String>,
    depths: Vec<String>,
    outcome: Option<GraspOutcome>,
    pending: [Option<RawImage>; FINGER_COUNT],
}

impl TouchStream<'_> {
    /// An error at message `m`.
    fn fail(&self, m: &RawMessage, problem: String) -> DatasetError {
        DatasetError::Read(
            self.shard
                .fail(format!("{} at {} ns {problem}", m.topic, m.log_time)),
        )
    }

    fn decode<T: Message + Default>(&self, m: &RawMessage) -> Result<T, DatasetError> {
        T::decode(m.data.as_slice()).map_err(|e| self.fail(m, format!("does not decode: {e}")))
    }

    /// The outcome of `m`'s grasp (it comes first in the file).
    fn outcome_of(&self, m: &RawMessage) -> Result<&GraspOutcome, DatasetError> {
        self.outcome
            .as_ref()
            .filter(|o| action_time_ns(o.object_id, o.action as usize) == m.log_time)
            .ok_or_else(|| self.fail(m, "comes without its grasp outcome".into()))
    }

    /// The touches that message `m` completes: none, one, or for an
    /// outcome those of its fingers without a touch.
    fn on_message(
        &mut self,
        m: &RawMessage,
    ) -> Result<Vec<Result<TouchRecord, DatasetError>>, DatasetError> {
        if m.topic == topic::GRASP_OUTCOME {
            let o: GraspOutcome = self.decode(m)?;
            // Fingers without a touch are complete with the outcome alone.
            let records = (0..FINGER_COUNT)
                .filter(|&f| {
                    o.fingers
                        .get(f)
                        .is_some_and(|x| x.outcome() != Outcome::Touch)
                })
                .map(|f| assemble_touch(self.shard, &o, f, None, &self.no_contact))
                .collect();
            self.outcome = Some(o);
            return Ok(records);
        }
        if self.format_version >= 2 {
            let Some(f) = self.depths.iter().position(|t| *t == m.topic) else {
                return Ok(Vec::new());
            };
            let depth: CompressedImage = self.decode(m)?;
            let o = self.outcome_of(m)?;
            let stored = Some(Stored::Depth(&depth));
            return Ok(vec![assemble_touch(self.shard, o, f, stored, &[])]);
        }
        if let Some(f) = self.images.iter().position(|t| *t == m.topic) {
            self.pending[f] = Some(self.decode(m)?);
            return Ok(Vec::new());
        }
        let Some(f) = self.points.iter().position(|t| *t == m.topic) else {
            return Ok(Vec::new());
        };
        let cloud: PointCloud = self.decode(m)?;
        // (The outcome checked before the image is taken, as the errors'
        // order has it; looked up again after, for the borrow.)
        self.outcome_of(m)?;
        let image = self.pending[f]
            .take()
            .ok_or_else(|| self.fail(m, "comes without its image".into()))?;
        let stored = Some(Stored::ImageAndPoints(&image, &cloud));
        Ok(vec![assemble_touch(
            self.shard,
            self.outcome_of(m)?,
            f,
            stored,
            &[],
        )])
    }
}
