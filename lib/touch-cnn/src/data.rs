//! Touch examples and batches, read from a dataset's shards (never the
//! simulator): the touch image, the sensor pose and a fixed-size sample of
//! the touch's ground-truth local points. Batches are assembled on worker
//! threads and handed over through a bounded channel, so reading overlaps
//! training.

use activetouch_config::protocol::ACTIONS;
use activetouch_config::protocol::Split;
use std::sync::Arc;
use std::sync::mpsc::{Receiver, sync_channel};

use activetouch_geometry::rng::{Rng, derive_seed_path, rng, shuffle};
use activetouch_shards::schema::Outcome;
use activetouch_shards::{Dataset, TouchRecord};
use anyhow::{Context, Result};
use rand::RngExt;
use rayon::prelude::*;

/// One touch: object, action, finger.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct TouchKey {
    pub object: u64,
    pub action: usize,
    pub finger: usize,
}

impl TouchKey {
    /// The generator of this touch's draws from the seed stream `stream`
    /// (`activetouch_geometry::rng::streams`) in `epoch`.
    pub fn rng(&self, seed: u64, stream: u64, epoch: u64) -> Rng {
        rng(derive_seed_path(
            seed,
            &[
                stream,
                epoch,
                self.object,
                self.action as u64,
                self.finger as u64,
            ],
        ))
    }
}

/// Every touch (outcome "touch") of the objects of `split`, in order.
pub fn touch_keys(dataset: &Dataset, split: Split) -> Result<Vec<TouchKey>> {
    let ids = dataset.split(split)?.to_vec();
    let per_object: Vec<Result<Vec<TouchKey>>> = ids
        .par_iter()
        .map(|&object| {
            let mut keys = Vec::new();
            for action in 0..ACTIONS {
                let g = dataset.grasp(object, action)?;
                for (finger, f) in g.fingers.iter().enumerate() {
                    if f.outcome() == Outcome::Touch {
                        keys.push(TouchKey {
                            object,
                            action,
                            finger,
                        });
                    }
                }
            }
            Ok(keys)
        })
        .collect();
    let mut keys = Vec::new();
    for k in per_object {
        keys.extend(k?);
    }
    Ok(keys)
}

/// A batch in flat, row-major arrays, ready to become tensors.
#[derive(Debug, Clone)]
pub struct TouchBatch {
    pub keys: Vec<TouchKey>,
    /// [B, 3, 121, 121], pixel/255.
    pub images: Vec<f32>,
    /// [B, 3, 3], sensor → object rotations.
    pub rotations: Vec<f32>,
    /// [B, 3], sensor → object translations (metres).
    pub translations: Vec<f32>,
    /// [B, M, 3], ground-truth local points (object frame), M drawn with
    /// replacement from each touch's points.
    pub points: Vec<f32>,
    pub points_per_touch: usize,
}

impl TouchBatch {
    pub fn len(&self) -> usize {
        self.keys.len()
    }

    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }
}

/// What the touch CNN reads of a touch: the image as [3, 121, 121]
/// channels-first pixel/255, and the sensor → object rotation (row-major)
/// and translation (metres).
pub fn network_inputs(t: &TouchRecord) -> (Vec<f32>, [f32; 9], [f32; 3]) {
    let n = 121 * 121;
    let mut image = vec![0.0f32; 3 * n];
    for (p, rgb) in t.image.chunks_exact(3).enumerate() {
        for (c, &v) in rgb.iter().enumerate() {
            image[c * n + p] = v as f32 / 255.0;
        }
    }
    let m = t.sensor_to_object.rotation.to_rotation_matrix();
    let mut rotation = [0.0f32; 9];
    for (k, r) in rotation.iter_mut().enumerate() {
        *r = m[(k / 3, k % 3)];
    }
    let v = t.sensor_to_object.translation.vector;
    (image, rotation, [v.x, v.y, v.z])
}

/// One touch's image, rotation, translation and points, flat.
type Example = (Vec<f32>, [f32; 9], [f32; 3], Vec<f32>);

/// Reads the touches `keys` into a batch; the point draws of a touch depend
/// on (`seed`, `epoch`, key) only.
pub fn load_batch(
    dataset: &Dataset,
    keys: &[TouchKey],
    points_per_touch: usize,
    seed: u64,
    epoch: u64,
) -> Result<TouchBatch> {
    let items: Vec<Result<Example>> = keys
        .par_iter()
        .map(|k| {
            let t = dataset
                .touch(k.object, k.action, k.finger)
                .with_context(|| format!("touch {k:?}"))?;
            if t.local_points.is_empty() {
                anyhow::bail!("touch {k:?} has no local points");
            }
            let (image, rotation, translation) = network_inputs(&t);
            let mut r = k.rng(
                seed,
                activetouch_geometry::rng::streams::TOUCH_POINTS,
                epoch,
            );
            let mut points = Vec::with_capacity(points_per_touch * 3);
            for _ in 0..points_per_touch {
                let p = t.local_points[r.random_range(0..t.local_points.len())];
                points.extend_from_slice(&p);
            }
            Ok((image, rotation, translation, points))
        })
        .collect();
    let mut batch = TouchBatch {
        keys: keys.to_vec(),
        images: Vec::with_capacity(keys.len() * 3 * 121 * 121),
        rotations: Vec::with_capacity(keys.len() * 9),
        translations: Vec::with_capacity(keys.len() * 3),
        points: Vec::with_capacity(keys.len() * points_per_touch * 3),
        points_per_touch,
    };
    for item in items {
        let (image, rotation, translation, points) = item?;
        batch.images.extend(image);
        batch.rotations.extend(rotation);
        batch.translations.extend(translation);
        batch.points.extend(points);
    }
    Ok(batch)
}

/// `keys` shuffled for `epoch` (Fisher–Yates, seeded by (seed, epoch)).
pub fn shuffled(keys: &[TouchKey], seed: u64, epoch: u64) -> Vec<TouchKey> {
    let mut order = keys.to_vec();
    shuffle(
        &mut order,
        &mut rng(derive_seed_path(seed, &[0x73687566, epoch])),
    );
    order
}

/// Batches of `keys` (in that order) loaded on a worker thread, at most
/// two ahead of the consumer.
pub fn prefetch(
    dataset: Arc<Dataset>,
    keys: Vec<TouchKey>,
    batch_size: usize,
    points_per_touch: usize,
    seed: u64,
    epoch: u64,
) -> Receiver<Result<TouchBatch>> {
    let (send, receive) = sync_channel(2);
    std::thread::spawn(move || {
        for chunk in keys.chunks(batch_size.max(1)) {
            let batch = load_batch(&dataset, chunk, points_per_touch, seed, epoch);
            let failed = batch.is_err();
            if send.send(batch).is_err() || failed {
                break;
            }
        }
    });
    receive
}
