//! Training the reconstruction model (appendix C.2) from shards: the loss
//! is the Chamfer distance (m², assets/paper.md §7) between points sampled uniformly
//! by area on the predicted surface (vision charts + touch charts) and the
//! ground-truth cloud; per instance a random number of grasps in 0..=5
//! with random actions. Adam, validation every epoch, best weights kept,
//! patience, checkpoints that `--resume` continues from, metrics and
//! curves (the run folder of `activetouch_training::run`).
//!
//! Evaluation on the test split: the CD after 0..=5 random actions as a
//! percentage of the CD with none (the analogue of Table 1), from
//! `eval_points` points on each side averaged over `eval_samplings`
//! samplings (appendix: 30,000 and 3), and, with vision, F1^τ and F1^2τ
//! with no touch (the analogue of Table 3).

use activetouch_config::protocol::Split as DatasetSplit;
use std::path::PathBuf;
use std::sync::Arc;

use activetouch_geometry::rng::{derive_seed_path, rng};
use activetouch_geometry::sample::{draw_triangle, padded_area_cdf};
use activetouch_shards::Dataset;
use anyhow::{Context, Result};
use burn::module::Module;
use burn::tensor::{Device, Int, Tensor, TensorData};
use rand::RngExt;
use serde::{Deserialize, Serialize};

use super::ablation::apply_slot_source;
use super::data::{
    Instance, ObjectData, batch_input, load_objects, random_actions, shuffled_batches,
    slot_classes, surface_faces, validation_batches,
};
use super::graph::MeshGraph;
use super::model::{ReconModel, Setting};
use activetouch_training::chamfer::chamfer;
use activetouch_training::run::{self, FitSettings, RunOptions, TrainerConfig, fit};

mod config;
pub use config::*;

mod inference;
pub use inference::*;

mod metrics;
pub use metrics::*;

/// Test-split results.
#[derive(Debug, Clone, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ReconEvaluation {
    /// Mean CD (m²) after 0..=5 random actions.
    pub chamfer_by_actions: Vec<f64>,
    /// The paper's measure (Table 1's layout): the mean over objects of
    /// each object's CD after 0..=5 actions as % of its CD with none.
    pub percent_of_initial: Vec<f64>,
    /// The mean CDs' ratio (not the paper's measure; kept beside it).
    #[serde(default)]
    pub percent_of_mean_initial: Vec<f64>,
    /// Every test object's CD after 0..=5 random actions (m²), in the
    /// split's order.
    #[serde(default)]
    pub per_object: Vec<Vec<f64>>,
    /// With vision and no touch: F1^τ (%); none for a touch-only setting.
    pub f1_tau: Option<f64>,
    /// With vision and no touch: F1^2τ (%).
    pub f1_2tau: Option<f64>,
    /// Test objects evaluated.
    pub objects: usize,
    /// The test objects' thinness, true and predicted (none in reports
    /// written before it was measured).
    #[serde(default)]
    pub thinness: Option<Thinness>,
}

/// What a finished run reports.
#[derive(Debug, Clone, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ReconReport {
    /// The run folder (as it was when the report was written).
    pub run: PathBuf,
    /// The learning setting the model was trained in.
    pub setting: Setting,
    /// Whether the model is blind to touches (`ReconConfig::touch_blind`).
    #[serde(default)]
    pub touch_blind: bool,
    /// Epochs trained (the last one's number).
    pub epochs_done: u64,
    /// The epoch whose weights were kept: the best validation loss.
    pub best_epoch: u64,
    /// That epoch's validation loss (CD, m²).
    pub best_validation_loss: f64,
    /// Objects of the training split used.
    pub train_objects: usize,
    /// Objects of the validation split used.
    pub validation_objects: usize,
    /// Test-split results of the kept weights (none without test objects).
    pub test: Option<ReconEvaluation>,
}

/// Differentiable points on each instance's predicted surface: faces drawn
/// by area (from the current values), uniform barycentric weights.
fn sample_predicted(
    vertices: Tensor<3>,
    faces: &[Vec<[u32; 3]>],
    points: usize,
    seed: u64,
    stream: &[u64],
) -> Tensor<3> {
    let [b, v, _] = vertices.dims();
    let device = vertices.device();
    let values: Vec<f32> = vertices
        .clone()
        .into_data()
        .try_to_vec::<f32>()
        .expect("f32 vertices");
    let mut index = vec![[0i64; 3]; b * points];
    let mut weight = vec![[0.0f32; 3]; b * points];
    for (i, faces) in faces.iter().enumerate() {
        let p = |k: u32| {
            let at = (i * v + k as usize) * 3;
            [values[at], values[at + 1], values[at + 2]]
        };
        let cdf = padded_area_cdf(faces.iter().map(|f| f.map(p)));
        let mut path = vec![activetouch_geometry::rng::streams::MESH];
        path.extend_from_slice(stream);
        path.push(i as u64);
        let mut r = rng(derive_seed_path(seed, &path));
        for k in 0..points {
            let t = draw_triangle(&cdf, &mut r);
            let (r1, r2): (f32, f32) = (r.random_range(0.0..1.0), r.random_range(0.0..1.0));
            let s = r1.sqrt();
            weight[i * points + k] = [1.0 - s, s * (1.0 - r2), s * r2];
            index[i * points + k] = faces[t].map(|c| (i * v + c as usize) as i64);
        }
    }
    let flat: Tensor<2> = vertices.reshape([b * v, 3]);
    let mut out: Option<Tensor<2>> = None;
    for corner in 0..3 {
        let idx: Vec<i64> = index.iter().map(|t| t[corner]).collect();
        let w: Vec<f32> = weight.iter().map(|t| t[corner]).collect();
        let idx = Tensor::<1, Int>::from_data(TensorData::new(idx, [b * points]), &device);
        let w = Tensor::<2>::from_data(TensorData::new(w, [b * points, 1]), &device);
        let part = flat.clone().select(0, idx) * w;
        out = Some(match out {
            Some(o) => o + part,
            None => part,
        });
    }
    out.expect("three corners").reshape([b, points, 3])
}

/// The loss's random stream of validation ([`VALIDATION_STREAM`]: the
/// same points every epoch).
const VALIDATION_STREAM: &[u64] = &[u64::MAX];

/// `count` ground-truth points per instance: for validation (`stream` =
/// [`VALIDATION_STREAM`]) evenly spaced through the cloud, so every epoch
/// compares against the same points; for training, a seeded draw per
/// `stream` (the epoch, or the epoch and step).
fn truth_batch(
    objects: &[ObjectData],
    instances: &[Instance],
    count: usize,
    seed: u64,
    stream: &[u64],
    device: &Device,
) -> Tensor<3> {
    let mut data = Vec::with_capacity(instances.len() * count * 3);
    for inst in instances {
        let cloud = &objects[inst.object].ground_truth;
        let mut path = vec![activetouch_geometry::rng::streams::TRUTH];
        path.extend_from_slice(stream);
        path.push(objects[inst.object].id);
        let mut r = rng(derive_seed_path(seed, &path));
        for k in 0..count {
            let p = if cloud.len() >= count && stream == VALIDATION_STREAM {
                cloud[k * cloud.len() / count]
            } else {
                cloud[r.random_range(0..cloud.len())]
            };
            data.extend_from_slice(&p);
        }
    }
    Tensor::<3>::from_data(TensorData::new(data, [instances.len(), count, 3]), device)
}

/// A split as the losses read it: its objects, with the config and the
/// setting's mesh graph.
#[derive(Clone, Copy)]
struct Split<'a> {
    config: &'a ReconConfig,
    graph: &'a MeshGraph,
    objects: &'a [ObjectData],
}

impl Split<'_> {
    /// Chamfer losses [B] of a batch of the split's instances.
    fn loss(
        &self,
        model: &ReconModel,
        instances: &[Instance],
        stream: &[u64],
        device: &Device,
    ) -> Tensor<1> {
        let Split {
            config,
            graph,
            objects,
        } = *self;
        let input = batch_input(graph, config.setting, objects, instances, device);
        // With deep supervision (training only), every deformation's CD,
        // averaged; else the last one's.
        let stages = if config.deep_supervision && stream != VALIDATION_STREAM {
            model.forward_stages(graph, &input)
        } else {
            vec![model.forward(graph, &input)]
        };
        let faces: Vec<Vec<[u32; 3]>> = instances
            .iter()
            .map(|inst| {
                surface_faces(
                    graph,
                    &slot_classes(graph, &objects[inst.object], &inst.actions),
                )
            })
            .collect();
        let truth = truth_batch(
            objects,
            instances,
            config.ground_truth_points,
            config.seed,
            stream,
            device,
        );
        let count = stages.len();
        let mut total: Option<Tensor<1>> = None;
        for (i, predicted) in stages.into_iter().enumerate() {
            // (The last stage draws from the stream itself, so that without
            // deep supervision the draws are as before.)
            let mut path = stream.to_vec();
            if i + 1 < count {
                path.push(i as u64);
            }
            let points =
                sample_predicted(predicted, &faces, config.mesh_points, config.seed, &path);
            let cd = chamfer(points, truth.clone());
            total = Some(match total {
                Some(t) => t + cd,
                None => cd,
            });
        }
        let total = total.expect("at least one deformation");
        if count > 1 {
            total.div_scalar(count as f64)
        } else {
            total
        }
    }

    /// The validation loss: every object with its seeded random actions.
    fn validation_loss(&self, model: &ReconModel, device: &Device) -> f64 {
        let config = self.config;
        let batches = validation_batches(self.objects, config.seed, config.fit.batch_size);
        let batches = as_configured(config, self.objects, batches);
        run::validation_loss(model, device, batches, |model, chunk, plain| {
            self.loss(model, chunk, VALIDATION_STREAM, plain)
        })
        .expect("batches from memory")
    }
}

/// `batches` of `objects` as `config` trains on them: a touch-blind model
/// sees no action at all; with `[ablation] fixed_actions` = n, every
/// instance of an object takes the same n actions.
fn as_configured(
    config: &ReconConfig,
    objects: &[ObjectData],
    batches: Vec<Result<Vec<Instance>>>,
) -> Vec<Result<Vec<Instance>>> {
    let fixed = config.ablation.fixed_actions;
    if !config.touch_blind && fixed == 0 {
        return batches;
    }
    let actions_of = |i: &Instance| {
        if config.touch_blind {
            Vec::new()
        } else {
            random_actions(
                config.seed,
                activetouch_geometry::rng::streams::FIXED_ACTIONS,
                objects[i.object].id,
                fixed,
            )
        }
    };
    batches
        .into_iter()
        .map(|b| {
            b.map(|v| {
                v.into_iter()
                    .map(|i| Instance {
                        actions: actions_of(&i),
                        ..i
                    })
                    .collect()
            })
        })
        .collect()
}

fn split_ids(dataset: &Dataset, split: DatasetSplit, max: usize) -> Result<Vec<u64>> {
    let mut ids = dataset.split(split)?.to_vec();
    if max > 0 {
        ids.truncate(max);
    }
    Ok(ids)
}

/// The first `max` objects (0 = all) of `split` of `dataset` as `config`'s
/// model sees them (its setting's fingers, its slot ablation).
pub fn load_split(
    config: &ReconConfig,
    dataset: &Dataset,
    split: DatasetSplit,
    max: usize,
) -> Result<Vec<ObjectData>> {
    let ids = split_ids(dataset, split, max)?;
    let mut objects = load_objects(dataset, &ids, config.setting)
        .with_context(|| format!("loading the {split} split of {}", dataset.root().display()))?;
    for object in &mut objects {
        apply_slot_source(object, config.ablation.slots, config.setting.fingers());
    }
    Ok(objects)
}

/// Trains the reconstruction model into the run folder `job.out`, resumed
/// or stopped early as `job` asks.
pub fn train(config: &ReconConfig, job: &RunOptions) -> Result<ReconReport> {
    let (out, progress) = (job.out, job.progress);
    let run = config.open_run(job)?;
    let dataset = Arc::new(Dataset::open(&config.dataset)?);
    let device = config.fit.autodiff_device()?;
    let setting = config.setting;
    let graph = config.graph();
    let load = |split: DatasetSplit, max: usize| load_split(config, &dataset, split, max);
    let train_objects = load(DatasetSplit::ReconstructionTrain, config.max_train_objects)?;
    let validation_objects = if config.ablation.validate_on_training {
        train_objects.clone()
    } else {
        load(DatasetSplit::Validation, config.max_validation_objects)?
    };
    activetouch_training::run::check_split_sizes(
        &config.dataset,
        DatasetSplit::ReconstructionTrain,
        train_objects.len(),
        validation_objects.len(),
    )?;
    progress(&format!(
        "{}: {} training and {} validation objects, {} vertices, {} slots",
        setting.name(),
        train_objects.len(),
        validation_objects.len(),
        graph.vertices(),
        graph.slots
    ));
    // (Every parameter drawn now, in module order: see `seeded`.)
    let model = activetouch_training::device::seeded(&device, config.seed, || {
        ReconModel::with(setting, config.gcn, config.architecture, &device)
    })
    .started(config.architecture.start());
    let settings = FitSettings {
        train_loss_shown: config.training_loss.shown(),
        ..FitSettings::new(
            config.fit,
            format!("reconstruction model ({})", setting.name()),
            format!(
                "reconstruction {}: Chamfer loss (m²){}",
                setting.name(),
                config.training_loss.curve_note()
            ),
            job,
        )
    };
    let epoch_batches = |epoch| {
        let batches = shuffled_batches(&train_objects, config.seed, epoch, config.fit.batch_size);
        Ok(as_configured(config, &train_objects, batches).into_iter())
    };
    let training = Split {
        config,
        graph: &graph,
        objects: &train_objects,
    };
    let validation = Split {
        objects: &validation_objects,
        ..training
    };
    // The step within its epoch (resumed runs start at an epoch's first).
    let at = std::cell::Cell::new((u64::MAX, 0u64));
    let (_, state, stopped) = fit(
        &run,
        model,
        &settings,
        epoch_batches,
        |model, chunk, epoch| {
            let (last, step) = at.get();
            let step = if last == epoch { step + 1 } else { 0 };
            at.set((epoch, step));
            let stream = match config.sampling {
                LossSampling::PerStep => vec![epoch, step],
                LossSampling::PerEpoch => vec![epoch],
            };
            let chamfer = training.loss(model, chunk, &stream, &device);
            config.training_loss.objective(chamfer)
        },
        |model| Ok(validation.validation_loss(model, &device)),
    )?;
    let mut report = ReconReport {
        run: out.to_path_buf(),
        setting,
        touch_blind: config.touch_blind,
        epochs_done: state.epochs_done,
        best_epoch: state.best_epoch,
        best_validation_loss: state.best_validation_loss,
        train_objects: train_objects.len(),
        validation_objects: validation_objects.len(),
        test: None,
    };
    if stopped {
        return Ok(report);
    }
    let (_, best) = load_run(out, &device)?;
    let test_objects = load(DatasetSplit::Test, config.max_test_objects)?;
    let test = (!test_objects.is_empty()).then(|| evaluate(&best, config, &test_objects, &device));
    // Example predictions of the first test object, as OBJ.
    if let Some(first) = test_objects.first() {
        let instances: Vec<Instance> = [0, super::data::BUDGET]
            .iter()
            .map(|&n| Instance {
                object: 0,
                actions: random_actions(
                    config.seed,
                    activetouch_geometry::rng::streams::EVALUATION,
                    first.id,
                    n,
                ),
            })
            .collect();
        let (best, plain) = (best.valid(), device.clone().inner());
        let meshes =
            Predictor::new(&best, &graph, setting, &plain).meshes(&test_objects, &instances);
        for (mesh, n) in meshes.iter().zip([0, super::data::BUDGET]) {
            let path = run
                .folder
                .path(&format!("prediction_object{}_{n}actions.obj", first.id));
            activetouch_geometry::io::write_mesh(&path, mesh)
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
    }
    report.test = test;
    run.folder.write_report(&report)?;
    Ok(report)
}

#[cfg(test)]
mod tests;
