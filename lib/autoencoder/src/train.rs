//! Training the autoencoder (appendix C.3) on one setting's predicted
//! shapes: every epoch, every object of the autoencoder-train split once,
//! with a random number of grasps in 0..=5, reconstructed by the trained
//! model of `recon` (frozen); the loss is the CD between the decoded 2,024
//! points and `input_points` points sampled on the predicted mesh.
//! Evaluation on the test split: the CD by number of grasps (the analogue
//! of Table 4) and the latent-space neighbours of a few objects (the data
//! of Figure 2).

use activetouch_config::protocol::Split;
use activetouch_training::run::TrainerConfig;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use activetouch_geometry::chamfer::chamfer_distance;
use activetouch_geometry::rng::{derive_seed_path, rng, shuffle};
use activetouch_geometry::sample::sample_surface;
use activetouch_shards::Dataset;
use anyhow::{Context, Result};
use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use super::model::{Autoencoder, FOLD_HIDDEN, LATENT, POINTS, nearest};
use activetouch_recon::data::{
    BUDGET, Instance, ObjectData, load_objects, random_actions, shuffled_batches, slot_classes,
    validation_batches,
};
use activetouch_recon::graph::{BatchGraph, MeshGraph, SLOT_VERTICES};
use activetouch_recon::layers::{GcnGrid, GcnShape, MASK_EMPTY, MASK_TOUCH};
use activetouch_recon::model::{ReconModel, Setting};
use activetouch_recon::train::{Predictor, ReconConfig, load_run as load_recon, meshes_of};
use activetouch_training::chamfer::chamfer;
use activetouch_training::run::{self, FitConfig, FitSettings, RunOptions, fit};

/// Every hyper-parameter of `train-ae`, the appendix's values as defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct AeConfig {
    /// The dataset folder (made by gen-dataset).
    pub dataset: PathBuf,
    /// The train-recon run whose predictions are encoded (its setting is
    /// the autoencoder's).
    pub recon: PathBuf,
    /// Appendix: learning rate 0.0001, 1000 epochs, batch 12, patience 70.
    pub fit: FitConfig,
    /// Table 7's K, H, C (grid {8, 10, 12, 15} × {300, 350, 400} × {8%, 15%}).
    pub gcn: GcnShape,
    /// Width of the FoldingNet decoder's hidden layers (FoldingNet: 512).
    pub fold_hidden: usize,
    /// Points sampled on the input mesh for the loss.
    pub input_points: usize,
    /// Most objects used from the autoencoder's training split (0 = all); a quickstart knob.
    pub max_train_objects: usize,
    /// Most objects used from the validation split (0 = all); a quickstart knob.
    pub max_validation_objects: usize,
    /// Most objects used from the test split (0 = all); a quickstart knob.
    pub max_test_objects: usize,
    /// The seed of the initial weights, the shuffles and every draw.
    pub seed: u64,
    /// The autoencoder's grid (a `[grid]` given in part keeps its values
    /// for the fields it leaves out).
    pub grid: GcnGrid,
}

impl Default for AeConfig {
    fn default() -> Self {
        AeConfig {
            dataset: PathBuf::from("output/paper/dataset"),
            recon: PathBuf::from("output/paper/recon_vt_g"),
            fit: FitConfig {
                learning_rate: 1e-4,
                adam_epsilon: activetouch_training::run::ADAM_EPSILON,
                epochs: 1000,
                batch_size: 12,
                patience: 70,
                device: activetouch_training::device::DeviceKind::Cpu,
                warmup_steps: 0,
                decay: activetouch_training::run::LearningRateDecay::None,
                final_learning_rate_fraction: 0.01,
            },
            gcn: GcnShape {
                layers: 10,
                hidden: 350,
                shared: 0.15,
            },
            fold_hidden: FOLD_HIDDEN,
            input_points: POINTS,
            max_train_objects: 0,
            max_validation_objects: 0,
            max_test_objects: 0,
            seed: 0,
            grid: GcnGrid::autoencoder(),
        }
    }
}

activetouch_training::trainer_config!(AeConfig, folders: [dataset, recon]);

impl activetouch_config::Validate for AeConfig {
    fn validate(&self, c: &mut activetouch_config::Checks) {
        use activetouch_config::limits::{MAX_POINTS, MAX_WIDTH};
        self.check_fit_and_folders(c);
        c.table("gcn", &self.gcn);
        c.between("fold_hidden", self.fold_hidden, 1, MAX_WIDTH);
        c.between("input_points", self.input_points, 1, MAX_POINTS);
        // max_*_objects: any (0 = all); seed: any.
        c.table("grid", &self.grid);
        // The chart sphere's vision vertices: every setting's mesh has them.
        let vertices = activetouch_recon::sphere::CHARTS * SLOT_VERTICES;
        let gcn = self
            .grid
            .widest_training_bytes(self.gcn, self.fit.batch_size, vertices);
        let b = self.fit.batch_size as f64;
        let folding = b * POINTS as f64 * self.fold_hidden as f64 * 4.0
            + 2.0 * self.fold_hidden as f64 * self.fold_hidden as f64 * 16.0;
        c.fits_in_memory(
            &format!(
                "a training step ({} shapes' {POINTS} × {} Chamfer distances, the decoder's \
                 {}-wide foldings and the GCN, with Adam's state)",
                self.fit.batch_size, self.input_points, self.fold_hidden
            ),
            activetouch_recon::train::chamfer_bytes(self.fit.batch_size, POINTS, self.input_points)
                + folding
                + gcn,
        );
    }
}

/// The frozen reconstruction model the autoencoder reads, with its graph.
pub struct Shapes {
    pub config: ReconConfig,
    pub model: ReconModel,
    pub graph: MeshGraph,
}

impl Shapes {
    pub fn load(run: &Path, device: &Device) -> Result<Shapes> {
        let (config, model) = load_recon(run, device)?;
        Ok(Shapes {
            graph: config.graph(),
            model: model.valid(),
            config,
        })
    }

    pub fn setting(&self) -> Setting {
        self.config.setting
    }
}

/// The autoencoder's inputs for `instances`: predicted vertices [B, V, 3],
/// the present-vertex mask [B, V, 1], the graph, and the predicted meshes.
pub struct AeBatch {
    pub vertices: Tensor<3>,
    /// [B, V]: every vertex's mask class (vision, no touch, touch, empty).
    pub classes: Tensor<2, burn::tensor::Int>,
    pub present: Tensor<3>,
    pub graph: BatchGraph,
    pub meshes: Vec<activetouch_geometry::TriMesh>,
}

pub fn ae_batch(
    shapes: &Shapes,
    objects: &[ObjectData],
    instances: &[Instance],
    device: &Device,
) -> AeBatch {
    let plain = device.clone().inner();
    let values = Predictor::new(&shapes.model, &shapes.graph, shapes.setting(), &plain)
        .vertices(objects, instances);
    let meshes = meshes_of(&shapes.graph, objects, instances, &values);
    let (b, v) = (instances.len(), shapes.graph.vertices());
    let mut present = vec![0.0f32; b * v];
    let mut filled = Vec::with_capacity(b);
    let mut all_classes = Vec::with_capacity(b);
    for (i, inst) in instances.iter().enumerate() {
        let classes = slot_classes(&shapes.graph, &objects[inst.object], &inst.actions);
        present[i * v..i * v + shapes.graph.vision_vertices].fill(1.0);
        for (s, &c) in classes.iter().enumerate() {
            if c == MASK_TOUCH {
                let at = i * v + shapes.graph.vision_vertices + s * SLOT_VERTICES;
                present[at..at + SLOT_VERTICES].fill(1.0);
            }
        }
        filled.push(classes.iter().map(|&c| c != MASK_EMPTY).collect());
        all_classes.push(classes);
    }
    AeBatch {
        vertices: Tensor::<3>::from_data(TensorData::new(values, [b, v, 3]), device),
        classes: activetouch_recon::model::mask_classes(&shapes.graph, &all_classes, device),
        present: Tensor::<3>::from_data(TensorData::new(present, [b, v, 1]), device),
        graph: BatchGraph::new(&shapes.graph, &filled, false, device),
        meshes,
    }
}

fn targets(
    meshes: &[activetouch_geometry::TriMesh],
    instances: &[Instance],
    objects: &[ObjectData],
    points: usize,
    seed: u64,
    stream: u64,
    device: &Device,
) -> Tensor<3> {
    let mut data = Vec::with_capacity(meshes.len() * points * 3);
    for (mesh, inst) in meshes.iter().zip(instances) {
        let s = derive_seed_path(
            seed,
            &[
                activetouch_geometry::rng::streams::AUTOENCODER_INPUT,
                stream,
                objects[inst.object].id,
                inst.actions.len() as u64,
            ],
        );
        for p in sample_surface(mesh, points, s) {
            data.extend_from_slice(&p);
        }
    }
    Tensor::<3>::from_data(TensorData::new(data, [meshes.len(), points, 3]), device)
}

/// A split as the losses and the evaluation read it: its objects, with
/// the frozen reconstruction model and the config.
#[derive(Clone, Copy)]
struct AeSplit<'a> {
    shapes: &'a Shapes,
    config: &'a AeConfig,
    objects: &'a [ObjectData],
}

impl AeSplit<'_> {
    /// Losses [B] of a batch of the split's instances.
    fn loss(
        &self,
        ae: &Autoencoder,
        instances: &[Instance],
        stream: u64,
        device: &Device,
    ) -> Tensor<1> {
        let AeSplit {
            shapes,
            config,
            objects,
        } = *self;
        let batch = ae_batch(shapes, objects, instances, device);
        let decoded =
            ae.decode(ae.encode(batch.vertices, batch.classes, batch.present, &batch.graph));
        let truth = targets(
            &batch.meshes,
            instances,
            objects,
            config.input_points,
            config.seed,
            stream,
            device,
        );
        chamfer(decoded, truth)
    }

    /// The validation loss: every object with its seeded random grasps.
    fn validation_loss(&self, ae: &Autoencoder, device: &Device) -> f64 {
        let config = self.config;
        let batches = validation_batches(self.objects, config.seed, config.fit.batch_size);
        run::validation_loss(ae, device, batches, |ae, chunk, plain| {
            self.loss(ae, chunk, u64::MAX, plain)
        })
        .expect("batches from memory")
    }
}

/// Latents (200 each) of the predicted meshes of `instances`.
pub fn latents(
    ae: &Autoencoder,
    shapes: &Shapes,
    objects: &[ObjectData],
    instances: &[Instance],
    device: &Device,
) -> Vec<Vec<f32>> {
    let batch = ae_batch(shapes, objects, instances, device);
    let z: Vec<f32> = ae
        .encode(batch.vertices, batch.classes, batch.present, &batch.graph)
        .into_data()
        .try_to_vec::<f32>()
        .expect("f32 latents");
    z.chunks(LATENT).map(|c| c.to_vec()).collect()
}

/// Test-split results.
#[derive(Debug, Clone, Serialize, Deserialize, schemars::JsonSchema)]
pub struct AeEvaluation {
    /// Mean CD (m²) between the decoded points and the predicted mesh,
    /// after 0..=5 random grasps (Table 4's layout).
    pub chamfer_by_grasps: Vec<f64>,
    /// Figure 2's data: test objects with their 4 nearest neighbours in
    /// latent space, each object's latent that of its prediction after 5
    /// random grasps (with no grasp a touch-only model predicts one shape
    /// for every object, whose latents cannot tell objects apart).
    pub neighbours: Vec<(u64, Vec<u64>)>,
    /// Test objects evaluated.
    pub objects: usize,
}

#[derive(Debug, Clone, Serialize, Deserialize, schemars::JsonSchema)]
pub struct AeReport {
    /// The run folder (as it was when the report was written).
    pub run: PathBuf,
    /// The setting of the reconstruction run whose predictions it encodes.
    pub setting: Setting,
    /// Epochs trained (the last one's number).
    pub epochs_done: u64,
    /// The epoch whose weights were kept: the best validation loss.
    pub best_epoch: u64,
    /// That epoch's validation loss (CD, m²).
    pub best_validation_loss: f64,
    /// Test-split results of the kept weights (none without test objects).
    pub test: Option<AeEvaluation>,
}

impl AeSplit<'_> {
    /// The test results of `ae` on the split's objects.
    fn evaluate(&self, ae: &Autoencoder, device: &Device) -> AeEvaluation {
        let AeSplit {
            shapes,
            config,
            objects,
        } = *self;
        let ae = ae.valid();
        let plain = device.clone().inner();
        let mut sums = [0.0f64; BUDGET + 1];
        let mut grasped = Vec::new();
        for (o, object) in objects.iter().enumerate() {
            let instances: Vec<Instance> = (0..=BUDGET)
                .map(|n| Instance {
                    object: o,
                    actions: random_actions(
                        config.seed,
                        activetouch_geometry::rng::streams::EVALUATION,
                        object.id,
                        n,
                    ),
                })
                .collect();
            let batch = ae_batch(shapes, objects, &instances, &plain);
            let z = ae.encode(batch.vertices, batch.classes, batch.present, &batch.graph);
            grasped.push(
                z.clone()
                    .slice([BUDGET..BUDGET + 1, 0..LATENT])
                    .into_data()
                    .try_to_vec::<f32>()
                    .expect("f32"),
            );
            let decoded: Vec<f32> = ae
                .decode(z)
                .into_data()
                .try_to_vec::<f32>()
                .expect("f32 points");
            for (n, mesh) in batch.meshes.iter().enumerate() {
                let points: Vec<[f32; 3]> = decoded[n * POINTS * 3..(n + 1) * POINTS * 3]
                    .chunks(3)
                    .map(|p| [p[0], p[1], p[2]])
                    .collect();
                let truth = sample_surface(
                    mesh,
                    config.input_points,
                    derive_seed_path(
                        config.seed,
                        &[
                            activetouch_geometry::rng::streams::EVALUATION,
                            object.id,
                            n as u64,
                        ],
                    ),
                );
                sums[n] += chamfer_distance(&points, &truth);
            }
        }
        let count = objects.len().max(1) as f64;
        let mut picks: Vec<usize> = (0..objects.len()).collect();
        shuffle(
            &mut picks,
            &mut rng(derive_seed_path(
                config.seed,
                &[activetouch_geometry::rng::streams::EVALUATION, 2],
            )),
        );
        let neighbours = picks
            .iter()
            .take(2)
            .map(|&q| {
                (
                    objects[q].id,
                    nearest(&grasped, q, 5)
                        .into_iter()
                        .skip(1)
                        .map(|i| objects[i].id)
                        .collect(),
                )
            })
            .collect();
        AeEvaluation {
            chamfer_by_grasps: sums.iter().map(|s| s / count).collect(),
            neighbours,
            objects: objects.len(),
        }
    }
}

/// Loads a trained autoencoder from its run folder (config, best weights).
pub fn load_run(run_dir: &Path, device: &Device) -> Result<(AeConfig, Autoencoder)> {
    let config = AeConfig::from_run(run_dir)?;
    let ae = run::load_weights(
        Autoencoder::new(config.gcn, config.fold_hidden, device),
        &run_dir.join("best.safetensors"),
        "autoencoder",
    )?;
    Ok((config, ae))
}

fn split_objects(
    dataset: &Arc<Dataset>,
    split: Split,
    max: usize,
    setting: Setting,
) -> Result<Vec<ObjectData>> {
    let mut ids = dataset.split(split)?.to_vec();
    if max > 0 {
        ids.truncate(max);
    }
    load_objects(dataset, &ids, setting).with_context(|| format!("loading the {split} split"))
}

/// Trains the autoencoder into the run folder `job.out`, resumed or
/// stopped early as `job` asks.
pub fn train(config: &AeConfig, job: &RunOptions) -> Result<AeReport> {
    let (out, progress) = (job.out, job.progress);
    let run = config.open_run(job)?;
    let dataset = Arc::new(Dataset::open(&config.dataset)?);
    let device = config.fit.autodiff_device()?;
    let shapes = Shapes::load(&config.recon, &device.clone().inner())
        .with_context(|| format!("the reconstruction run {}", config.recon.display()))?;
    let setting = shapes.setting();
    let train_objects = split_objects(
        &dataset,
        Split::AutoencoderTrain,
        config.max_train_objects,
        setting,
    )?;
    let validation_objects = split_objects(
        &dataset,
        Split::Validation,
        config.max_validation_objects,
        setting,
    )?;
    activetouch_training::run::check_split_sizes(
        &config.dataset,
        Split::AutoencoderTrain,
        train_objects.len(),
        validation_objects.len(),
    )?;
    progress(&format!(
        "{}: {} training and {} validation objects",
        setting.name(),
        train_objects.len(),
        validation_objects.len()
    ));
    // (Every parameter drawn now, in module order: see `seeded`.)
    let model = activetouch_training::device::seeded(&device, config.seed, || {
        Autoencoder::new(config.gcn, config.fold_hidden, &device)
    });
    let settings = FitSettings::new(
        config.fit,
        "autoencoder",
        format!("autoencoder {}: Chamfer loss (m²)", setting.name()),
        job,
    );
    let epoch_batches = |epoch| {
        Ok(shuffled_batches(&train_objects, config.seed, epoch, config.fit.batch_size).into_iter())
    };
    let split = |objects| AeSplit {
        shapes: &shapes,
        config,
        objects,
    };
    let (_, state, stopped) = fit(
        &run,
        model,
        &settings,
        epoch_batches,
        |ae, chunk, epoch| split(&train_objects).loss(ae, chunk, epoch, &device),
        |ae| Ok(split(&validation_objects).validation_loss(ae, &device)),
    )?;
    let report = |test| AeReport {
        run: out.to_path_buf(),
        setting,
        epochs_done: state.epochs_done,
        best_epoch: state.best_epoch,
        best_validation_loss: state.best_validation_loss,
        test,
    };
    if stopped {
        return Ok(report(None));
    }
    let (_, best) = load_run(out, &device)?;
    let test_objects = split_objects(&dataset, Split::Test, config.max_test_objects, setting)?;
    let report =
        report((!test_objects.is_empty()).then(|| split(&test_objects).evaluate(&best, &device)));
    run.folder.write_report(&report)?;
    Ok(report)
}
