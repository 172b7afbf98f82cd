//! Training the touch CNN (appendix C.1) from a dataset's shards: Adam,
//! validation every epoch, the best model kept by validation loss, early
//! stopping with patience, a checkpoint every epoch that `--resume`
//! continues from, metrics per epoch and the loss curves.
//!
//! Loss: the Chamfer distance (assets/paper.md §7, m²) between points sampled
//! uniformly by area on the predicted chart (object frame) and points drawn
//! from the touch's ground-truth local points, `chart_points` and
//! `ground_truth_points` of each (the appendix: 4,000 and 4,000).

use activetouch_config::protocol::Split;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use activetouch_geometry::sample::{draw_triangle, padded_area_cdf};
use activetouch_shards::Dataset;
use anyhow::{Result, bail};
use burn::tensor::{Device, Tensor, TensorData};
use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::data::{TouchBatch, TouchKey, prefetch, shuffled, touch_keys};
use crate::model::{TouchCnn, to_object_frame};
use activetouch_geometry::chart::{VERTICES, triangles};
use activetouch_training::chamfer::chamfer;
use activetouch_training::run::{
    self, FitConfig, FitSettings, RunOptions, TrainState, TrainerConfig, fit,
};

/// Every hyper-parameter of `train-touch`, with the appendix's values as
/// defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TouchConfig {
    /// The dataset folder (made by gen-dataset).
    pub dataset: PathBuf,
    /// Appendix: learning rate 0.001 (grid {0.0001, 0.001}), 300 epochs,
    /// batch 256 (grid {128, 256}); it keeps the best of all epochs
    /// (patience = epochs).
    pub fit: FitConfig,
    /// Points sampled on each predicted chart (appendix: 4,000).
    pub chart_points: usize,
    /// Ground-truth local points drawn per touch (appendix: 4,000).
    pub ground_truth_points: usize,
    /// Most touches of the training split used per epoch (0 = all); a
    /// quickstart knob.
    pub max_train_touches: usize,
    /// Most touches of the validation split used per evaluation (0 = all); a quickstart knob.
    pub max_validation_touches: usize,
    /// The seed of the initial weights, the shuffles and every draw.
    pub seed: u64,
    /// Grid search values (`--grid`): every combination is a run.
    pub grid: Grid,
}

/// The appendix's grid: learning rate × batch size.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Grid {
    /// Learning rates tried (appendix: {0.0001, 0.001}).
    pub learning_rate: Vec<f64>,
    /// Batch sizes tried (appendix: {128, 256}).
    pub batch_size: Vec<usize>,
}

impl Default for Grid {
    fn default() -> Self {
        Grid {
            learning_rate: vec![1e-4, 1e-3],
            batch_size: vec![128, 256],
        }
    }
}

impl Default for TouchConfig {
    fn default() -> Self {
        TouchConfig {
            dataset: PathBuf::from("output/paper/dataset"),
            fit: FitConfig {
                learning_rate: 1e-3,
                adam_epsilon: activetouch_training::run::ADAM_EPSILON,
                epochs: 300,
                batch_size: 256,
                patience: 300,
                device: activetouch_training::device::DeviceKind::Cpu,
                warmup_steps: 0,
                decay: activetouch_training::run::LearningRateDecay::None,
                final_learning_rate_fraction: 0.01,
            },
            chart_points: 4000,
            ground_truth_points: 4000,
            max_train_touches: 0,
            max_validation_touches: 0,
            seed: 0,
            grid: Grid::default(),
        }
    }
}

activetouch_training::trainer_config!(TouchConfig, folders: [dataset]);

impl activetouch_config::Validate for TouchConfig {
    fn validate(&self, c: &mut activetouch_config::Checks) {
        use activetouch_config::limits::MAX_POINTS;
        self.check_fit_and_folders(c);
        c.between("chart_points", self.chart_points, 1, MAX_POINTS);
        c.between(
            "ground_truth_points",
            self.ground_truth_points,
            1,
            MAX_POINTS,
        );
        // max_train_touches, max_validation_touches: any (0 = all); seed: any.
        c.table("grid", &self.grid);
        let batch = self
            .grid
            .batch_size
            .iter()
            .copied()
            .chain([self.fit.batch_size])
            .max()
            .unwrap_or(1);
        // Autodiff keeps every touch's clamped chart × ground-truth
        // distances (f32) until the backward pass.
        let chamfer =
            batch as f64 * self.chart_points as f64 * self.ground_truth_points as f64 * 4.0;
        let activations = batch as f64 * crate::model::activations_per_touch() as f64 * 4.0;
        let weights = crate::model::PARAMETERS as f64 * 4.0 * 4.0;
        c.fits_in_memory(
            &format!(
                "a training step ({batch} touches' {} × {} Chamfer distances, the network's \
                 activations and its weights with Adam's state)",
                self.chart_points, self.ground_truth_points
            ),
            chamfer + activations + weights,
        );
    }
}

impl activetouch_config::Validate for Grid {
    fn validate(&self, c: &mut activetouch_config::Checks) {
        c.each_positive_fraction("learning_rate", &self.learning_rate);
        let max = activetouch_config::limits::MAX_BATCH;
        c.each_between("batch_size", &self.batch_size, 1, max);
    }
}

/// What a finished run reports.
#[derive(Debug, Clone, Serialize, Deserialize, schemars::JsonSchema)]
pub struct TouchReport {
    /// The run folder (as it was when the report was written).
    pub run: PathBuf,
    /// Epochs trained (the last one's number).
    pub epochs_done: u64,
    /// The epoch whose weights were kept: the best validation loss.
    pub best_epoch: u64,
    /// That epoch's validation loss (CD, m²).
    pub best_validation_loss: f64,
    /// The kept weights' test CD (m²) between predicted charts and the ground-truth local points (none without test touches).
    pub test_loss: Option<f64>,
    /// Touches of the training split used per epoch.
    pub train_touches: usize,
    /// Touches of the validation split evaluated.
    pub validation_touches: usize,
}

/// The [B, P, 25] matrix whose rows place P points uniformly by area on each
/// chart (3 barycentric weights per row), from the charts' vertices
/// [B, 25, 3] as plain numbers; draws depend on (seed, epoch, key).
fn chart_sampling(
    vertices: &[f32],
    keys: &[TouchKey],
    points: usize,
    seed: u64,
    epoch: u64,
) -> Vec<f32> {
    let tris = triangles();
    let mut w = vec![0.0f32; keys.len() * points * VERTICES];
    for (b, k) in keys.iter().enumerate() {
        let v = |i: usize| {
            let at = (b * VERTICES + i) * 3;
            [vertices[at], vertices[at + 1], vertices[at + 2]]
        };
        let cdf = padded_area_cdf(tris.iter().map(|t| t.map(v)));
        let mut r = k.rng(seed, activetouch_geometry::rng::streams::CHART, epoch);
        for p in 0..points {
            let t = draw_triangle(&cdf, &mut r);
            let (r1, r2): (f32, f32) = (r.random_range(0.0..1.0), r.random_range(0.0..1.0));
            let s = r1.sqrt();
            let bary = [1.0 - s, s * (1.0 - r2), s * r2];
            let row = (b * points + p) * VERTICES;
            for (corner, weight) in tris[t].iter().zip(bary) {
                w[row + corner] += weight;
            }
        }
    }
    w
}

/// Chamfer losses [B] of the network on a batch (autodiff when `device`
/// is an autodiff device).
fn batch_loss(
    model: &TouchCnn,
    batch: &TouchBatch,
    config: &TouchConfig,
    epoch: u64,
    device: &Device,
) -> Tensor<1> {
    let b = batch.len();
    let images = Tensor::<4>::from_data(
        TensorData::new(batch.images.clone(), [b, 3, 121, 121]),
        device,
    );
    let rotations =
        Tensor::<3>::from_data(TensorData::new(batch.rotations.clone(), [b, 3, 3]), device);
    let translations =
        Tensor::<2>::from_data(TensorData::new(batch.translations.clone(), [b, 3]), device);
    let truth = Tensor::<3>::from_data(
        TensorData::new(batch.points.clone(), [b, batch.points_per_touch, 3]),
        device,
    );
    let charts = to_object_frame(model.forward(images), rotations, translations);
    let plain: Vec<f32> = charts.to_data().try_to_vec::<f32>().expect("f32 charts");
    let w = chart_sampling(&plain, &batch.keys, config.chart_points, config.seed, epoch);
    let w = Tensor::<3>::from_data(
        TensorData::new(w, [b, config.chart_points, VERTICES]),
        device,
    );
    chamfer(w.matmul(charts), truth)
}

/// The mean loss over `keys` without gradients (validation, test).
fn evaluate(
    model: &TouchCnn,
    dataset: &Arc<Dataset>,
    keys: &[TouchKey],
    config: &TouchConfig,
    device: &Device,
) -> Result<f64> {
    if keys.is_empty() {
        return Ok(f64::NAN);
    }
    run::validation_loss(
        model,
        device,
        prefetch(
            dataset.clone(),
            keys.to_vec(),
            config.fit.batch_size,
            config.ground_truth_points,
            config.seed,
            u64::MAX,
        ),
        |model, batch, plain| batch_loss(model, batch, config, u64::MAX, plain),
    )
}

fn limit(mut keys: Vec<TouchKey>, max: usize, seed: u64) -> Vec<TouchKey> {
    if max > 0 && keys.len() > max {
        keys = shuffled(&keys, seed, u64::MAX - 1);
        keys.truncate(max);
        keys.sort();
    }
    keys
}

/// Saves the touch CNN's weights as safetensors at `path`.
pub fn save_weights(model: &TouchCnn, path: &Path) -> Result<()> {
    run::save_weights(model, path)
}

/// Loads weights saved by [`save_weights`]; a file whose tensors do not
/// have this network's names and shapes is refused.
pub fn load_weights(model: TouchCnn, path: &Path) -> Result<TouchCnn> {
    run::load_weights(model, path, "touch CNN")
}

/// Trains the touch CNN into the run folder `job.out`, resumed or stopped
/// early as `job` asks.
pub fn train(config: &TouchConfig, job: &RunOptions) -> Result<TouchReport> {
    let out = job.out;
    let run = config.open_run(job)?;
    let dataset = Arc::new(Dataset::open(&config.dataset)?);
    let device = config.fit.autodiff_device()?;
    let train_keys = limit(
        touch_keys(&dataset, Split::ReconstructionTrain)?,
        config.max_train_touches,
        config.seed,
    );
    let validation_keys = limit(
        touch_keys(&dataset, Split::Validation)?,
        config.max_validation_touches,
        config.seed,
    );
    if train_keys.is_empty() {
        bail!(
            "{}: the reconstruction_train split has no touches",
            config.dataset.display()
        );
    }
    if validation_keys.is_empty() {
        bail!(
            "{}: the validation split has no touches (the best epoch is chosen on it)",
            config.dataset.display()
        );
    }
    let report = |state: &TrainState, test_loss: Option<f64>| TouchReport {
        run: out.to_path_buf(),
        epochs_done: state.epochs_done,
        best_epoch: state.best_epoch,
        best_validation_loss: state.best_validation_loss,
        test_loss,
        train_touches: train_keys.len(),
        validation_touches: validation_keys.len(),
    };
    // (Every parameter drawn now, in module order: see `seeded`.)
    let model =
        activetouch_training::device::seeded(&device, config.seed, || TouchCnn::new(&device));
    let settings = FitSettings::new(config.fit, "touch CNN", "touch CNN: Chamfer loss (m²)", job);
    let epoch_batches = |epoch| {
        Ok(prefetch(
            dataset.clone(),
            shuffled(&train_keys, config.seed, epoch),
            config.fit.batch_size,
            config.ground_truth_points,
            config.seed,
            epoch,
        )
        .into_iter())
    };
    (job.progress)(&format!(
        "{} training and {} validation touches, batches of {}",
        train_keys.len(),
        validation_keys.len(),
        config.fit.batch_size
    ));
    let (_, state, stopped) = fit(
        &run,
        model,
        &settings,
        epoch_batches,
        |model, batch, epoch| batch_loss(model, batch, config, epoch, &device),
        |model| evaluate(model, &dataset, &validation_keys, config, &device),
    )?;
    if stopped {
        return Ok(report(&state, None));
    }
    // Test loss of the best model.
    let test_keys = limit(
        touch_keys(&dataset, Split::Test)?,
        config.max_validation_touches,
        config.seed,
    );
    let best = load_weights(TouchCnn::new(&device), &run.folder.path("best.safetensors"))?;
    let test_loss = if test_keys.is_empty() {
        None
    } else {
        Some(evaluate(&best, &dataset, &test_keys, config, &device)?)
    };
    let report = report(&state, test_loss);
    run.folder.write_report(&report)?;
    Ok(report)
}
