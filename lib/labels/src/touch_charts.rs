//! `gen-dataset touch-charts DIR --touch-model RUN`: the predicted touch
//! chart of every touch of every object (25 vertices in the object frame,
//! and each finger's status), written as a stage of its own
//! (`touch_charts/`), so the reconstruction trainer never runs the CNN.
//! Reads only the grasps shards and the run's `best.safetensors`;
//! distributable and resumable like the other stages (a shard is kept only
//! if it was made with the same weights).

use activetouch_config::protocol::ACTIONS;
use std::path::{Path, PathBuf};

use activetouch_shards::Dataset;
use activetouch_shards::layout::{Stage, action_time_ns, topic};
use activetouch_shards::manifest::file_sha256;
use activetouch_shards::schema::{Outcome, TouchChart, TouchCharts};
use activetouch_touch_cnn::data::network_inputs;
use activetouch_touch_cnn::model::{TouchCnn, to_object_frame};
use activetouch_touch_cnn::train::load_weights;
use activetouch_training::burn::tensor::{Device, Tensor, TensorData};
use anyhow::{Context, Result};

use activetouch_shards::progress::Progress;
use activetouch_shards::shard_files::{Plan, ShardSelection};

/// Touches per forward pass.
const BATCH: usize = 32;

/// What the stage did.
pub struct TouchChartsReport {
    pub made: usize,
    pub kept: usize,
    pub charts: u64,
    pub manifest: Option<PathBuf>,
}

/// Runs the stage for `dir` with the touch CNN of run folder `run`.
pub fn run(
    dir: &Path,
    run: &Path,
    selection: ShardSelection,
    chunk_bytes: u64,
    device: &Device,
) -> Result<TouchChartsReport> {
    let plan = Plan::load(dir)?;
    let dataset = Dataset::open(dir)?;
    let weights = run.join("best.safetensors");
    let model = load_weights(TouchCnn::new(device), &weights)?;
    let (sha, _) = file_sha256(&weights)?;
    // The weights' bytes, not their path, name the model: a copied or
    // moved run folder makes the same charts, so its shards are kept.
    let model_id = format!("touch CNN sha256 {sha}");
    let shards = crate::ModelShards {
        dir,
        plan: &plan,
        stage: Stage::TouchCharts,
        selection,
        chunk_bytes,
        model_id,
    };
    let objects_of = |index| {
        let (a, b) = plan.identity.shard_range(index);
        a..b
    };
    let shard_size = |index| {
        let objects = objects_of(index);
        objects.end - objects.start
    };
    let total = shards.indices().into_iter().map(shard_size).sum();
    let progress = Progress::new("touch charts", "objects", total);
    // Objects a base stage skipped (no mesh, or no grasps) have no touches.
    let skipped: std::collections::BTreeSet<u64> =
        dataset.manifest().skipped.iter().map(|s| s.id).collect();
    let mut charts = 0u64;
    let done = shards.make(&progress, shard_size, |index, file| {
        for object in objects_of(index) {
            if skipped.contains(&object) {
                progress.inc(1);
                continue;
            }
            let mut grasps = Vec::with_capacity(50);
            let mut touches = Vec::new();
            for action in 0..ACTIONS {
                let g = dataset.grasp(object, action)?;
                for (finger, f) in g.fingers.iter().enumerate() {
                    if f.outcome() == Outcome::Touch {
                        touches.push((action, finger));
                    }
                }
                grasps.push(g);
            }
            let vertices = predict(&model, &dataset, object, &touches, device)?;
            crate::refuse_non_finite(&vertices, &weights, || {
                format!("the touch charts of object {object}")
            })?;
            refuse_far_charts(&vertices, &weights, object)?;
            for (action, g) in grasps.iter().enumerate() {
                let charts_of_action = g
                    .fingers
                    .iter()
                    .enumerate()
                    .map(|(finger, f)| TouchChart {
                        finger: finger as u32,
                        outcome: f.outcome,
                        vertices: touches
                            .iter()
                            .position(|&t| t == (action, finger))
                            .map(|k| vertices[k * 75..(k + 1) * 75].to_vec())
                            .unwrap_or_default(),
                    })
                    .collect();
                let t = action_time_ns(object, action);
                file.write(
                    topic::TOUCH_CHARTS,
                    t,
                    &TouchCharts {
                        object_id: object,
                        action: action as u32,
                        charts: charts_of_action,
                    },
                )?;
            }
            charts += touches.len() as u64;
            progress.inc(1);
        }
        Ok(())
    })?;
    Ok(TouchChartsReport {
        made: done.made,
        kept: done.kept,
        charts,
        manifest: done.manifest,
    })
}

/// A chart vertex farther than this from the object's origin (metres,
/// object frame) is no touch of it: objects are a few tens of centimetres
/// across, and a model whose charts land this far is damaged (a finite but
/// huge weight), not merely untrained.
pub const MAX_CHART_DISTANCE_M: f32 = 10.0;

/// Refuses charts with a vertex beyond [`MAX_CHART_DISTANCE_M`], naming
/// the model file.
fn refuse_far_charts(vertices: &[f32], weights: &Path, object: u64) -> Result<()> {
    let far = vertices
        .chunks_exact(3)
        .filter(|v| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt() > MAX_CHART_DISTANCE_M)
        .count();
    if far > 0 {
        anyhow::bail!(
            "{}: {far} vertices of the touch charts of object {object} lie more than \
             {MAX_CHART_DISTANCE_M} m from the object: the model is damaged; nothing of the \
             shard was written",
            weights.display()
        );
    }
    Ok(())
}

/// Chart vertices (object frame) of the touches, 75 floats each.
fn predict(
    model: &TouchCnn,
    dataset: &Dataset,
    object: u64,
    touches: &[(usize, usize)],
    device: &Device,
) -> Result<Vec<f32>> {
    let mut out = Vec::with_capacity(touches.len() * 75);
    for chunk in touches.chunks(BATCH) {
        let (mut images, mut rotations, mut translations) = (Vec::new(), Vec::new(), Vec::new());
        for &(action, finger) in chunk {
            let t = dataset
                .touch(object, action, finger)
                .with_context(|| format!("object {object} action {action} finger {finger}"))?;
            let (image, rotation, translation) = network_inputs(&t);
            images.extend(image);
            rotations.extend(rotation);
            translations.extend(translation);
        }
        let b = chunk.len();
        let images = Tensor::<4>::from_data(TensorData::new(images, [b, 3, 121, 121]), device);
        let rotations = Tensor::<3>::from_data(TensorData::new(rotations, [b, 3, 3]), device);
        let translations = Tensor::<2>::from_data(TensorData::new(translations, [b, 3]), device);
        let charts = to_object_frame(model.forward(images), rotations, translations);
        out.extend(charts.into_data().try_to_vec::<f32>().expect("f32 charts"));
    }
    Ok(out)
}
