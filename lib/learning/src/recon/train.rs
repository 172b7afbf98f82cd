//! Training the reconstruction model (appendix C.2) from shards: the loss
//! is the Chamfer distance (m², assets/paper.md §7) between points sampled uniformly
//! by area on the predicted surface (vision charts + touch charts) and the
//! ground-truth cloud; per instance a random number of grasps in 0..=5
//! with random actions. Adam, validation every epoch, best weights kept,
//! patience, checkpoints that `--resume` continues from, metrics and
//! curves (the run folder of `crate::run`).
//!
//! Evaluation on the test split: the CD after 0..=5 random actions as a
//! percentage of the CD with none (the analogue of Table 1), from
//! `eval_points` points on each side averaged over `eval_samplings`
//! samplings (appendix: 30,000 and 3), and, with vision, F1^τ and F1^2τ
//! with no touch (the analogue of Table 3).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use activetouch_geometry::TriMesh;
use activetouch_geometry::chamfer::{
    IndexedCloud, chamfer_distance, chamfer_parts, f1_score, mean_curve, mean_percent_of_initial,
    percent_of_mean_initial,
};
use activetouch_geometry::rng::{derive_seed_path, rng};
use activetouch_geometry::sample::sample_surface;
use activetouch_shards::Dataset;
use anyhow::{Context, Result, bail};
use burn::module::Module;
use burn::tensor::{Device, Int, Tensor, TensorData};
use rand::RngExt;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::ablation::{ReconAblation, apply_slot_source};
use super::data::{
    Instance, ObjectData, batch_input, batch_input_sharing_images, cameras_of, distinct_objects,
    images_of, load_objects, random_actions, shuffled_batches, slot_classes, surface_faces,
    validation_batches,
};
use super::graph::MeshGraph;
use super::layers::{GcnGrid, GcnShape};
use super::locality::ReconArchitecture;
use super::model::{ImageMaps, ReconModel, Setting, setting_graph};
use crate::chamfer::chamfer;
use crate::device::device;
use crate::run::{self, FitSettings, RunFolder, fit};

/// Every hyper-parameter of `train-recon`, the appendix's values as
/// defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReconConfig {
    pub dataset: PathBuf,
    pub setting: Setting,
    /// Appendix: 0.0001.
    pub learning_rate: f64,
    /// Adam's ε (PyTorch's and the release's 1e-8).
    pub adam_epsilon: f64,
    /// Appendix: 1000.
    pub epochs: u64,
    /// Appendix: 12.
    pub batch_size: usize,
    /// Appendix: 70.
    pub patience: u64,
    /// Table 7's K, H and C (the grid's middle values by default).
    pub gcn: GcnShape,
    /// Points sampled on the prediction and drawn from the ground truth per
    /// instance for the training loss.
    pub mesh_points: usize,
    pub ground_truth_points: usize,
    /// Evaluation: points per side and samplings (appendix: 30,000, 3).
    pub eval_points: usize,
    pub eval_samplings: usize,
    /// F1's distance threshold τ (metres; objects' longest side is 0.5 m).
    pub f1_threshold: f32,
    /// Most objects used from the training / validation / test split
    /// (0 = all); quickstart knobs.
    pub max_train_objects: usize,
    pub max_validation_objects: usize,
    pub max_test_objects: usize,
    pub seed: u64,
    pub device: String,
    pub grid: GcnGrid,
    /// A model blind to touches: trained and evaluated with no touch at all
    /// (every instance's actions dropped). The baseline the touch model's
    /// CDs are compared with (`evaluate`'s "touch vs blind" table), besides
    /// its own prediction with no touch.
    #[serde(default)]
    pub touch_blind: bool,
    /// Diagnostics, not the paper's method (`recon::ablation`): what fills
    /// the slots, and a memorisation test.
    #[serde(default)]
    pub ablation: ReconAblation,
    /// Departures from the paper's model (`recon::locality`), off by
    /// default.
    #[serde(default)]
    pub architecture: ReconArchitecture,
}

impl Default for ReconConfig {
    fn default() -> Self {
        ReconConfig {
            dataset: PathBuf::from("output/paper"),
            setting: Setting::VtG,
            learning_rate: 1e-4,
            adam_epsilon: crate::run::ADAM_EPSILON,
            epochs: 1000,
            batch_size: 12,
            patience: 70,
            gcn: GcnShape {
                layers: 10,
                hidden: 350,
                shared: 0.33,
            },
            mesh_points: 10_000,
            ground_truth_points: 10_000,
            eval_points: 30_000,
            eval_samplings: 3,
            f1_threshold: 0.01,
            max_train_objects: 0,
            max_validation_objects: 0,
            max_test_objects: 0,
            seed: 0,
            device: "cpu".into(),
            grid: GcnGrid::reconstruction(),
            touch_blind: false,
            ablation: ReconAblation::default(),
            architecture: ReconArchitecture::default(),
        }
    }
}

impl ReconConfig {
    pub fn load(path: &Path) -> Result<ReconConfig> {
        crate::run::load_config(path)
    }

    /// The config of the run folder `run_dir` (its paths resolved against it).
    pub fn from_run(run_dir: &Path) -> Result<ReconConfig> {
        crate::run::load_run_config(run_dir)
    }

    pub fn to_toml(&self) -> String {
        crate::run::config_toml(self)
    }
}

impl crate::run::FolderPaths for ReconConfig {
    fn folder_paths(&mut self) -> Vec<&mut PathBuf> {
        vec![&mut self.dataset]
    }
}

impl activetouch_config::Validate for ReconConfig {
    fn validate(&self, c: &mut activetouch_config::Checks) {
        // setting: an enum, checked by the parser.
        crate::run::check_fit_fields(
            c,
            self.learning_rate,
            self.adam_epsilon,
            [self.epochs, self.batch_size as u64, self.patience],
            &self.device,
        );
        c.table("gcn", &self.gcn);
        c.at_least("mesh_points", self.mesh_points, 1);
        c.at_least("ground_truth_points", self.ground_truth_points, 1);
        c.at_least("eval_points", self.eval_points, 1);
        c.at_least("eval_samplings", self.eval_samplings, 1);
        c.positive("f1_threshold", self.f1_threshold);
        // max_*_objects: any (0 = all); seed: any.
        c.table("grid", &self.grid);
        c.table("architecture", &self.architecture);
    }
}

/// Test-split results.
#[derive(Debug, Clone, Serialize, Deserialize)]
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
    /// With vision and no touch: F1^τ and F1^2τ (%).
    pub f1_tau: Option<f64>,
    pub f1_2tau: Option<f64>,
    pub objects: usize,
}

/// What a finished run reports.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ReconReport {
    pub run: PathBuf,
    pub setting: Setting,
    /// Whether the model is blind to touches (`ReconConfig::touch_blind`).
    #[serde(default)]
    pub touch_blind: bool,
    pub epochs_done: u64,
    pub best_epoch: u64,
    pub best_validation_loss: f64,
    pub train_objects: usize,
    pub validation_objects: usize,
    pub test: Option<ReconEvaluation>,
}

/// Stream labels of the loss's point draws ("mesh", "grnd").
const MESH_STREAM: u64 = 0x6d657368;
const TRUTH_STREAM: u64 = 0x67726e64;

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
        let mut cdf = Vec::with_capacity(faces.len());
        let mut total = 0.0f64;
        for f in faces {
            let [a, bb, c] = f.map(p);
            let u = [bb[0] - a[0], bb[1] - a[1], bb[2] - a[2]];
            let w = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
            let n = [
                u[1] * w[2] - u[2] * w[1],
                u[2] * w[0] - u[0] * w[2],
                u[0] * w[1] - u[1] * w[0],
            ];
            total += 0.5 * ((n[0] * n[0] + n[1] * n[1] + n[2] * n[2]) as f64).sqrt() + 1e-12;
            cdf.push(total);
        }
        let mut path = vec![MESH_STREAM];
        path.extend_from_slice(stream);
        path.push(i as u64);
        let mut r = rng(derive_seed_path(seed, &path));
        for k in 0..points {
            let x = r.random_range(0.0..total);
            let t = cdf.partition_point(|&c| c < x).min(faces.len() - 1);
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

/// `count` ground-truth points per instance: for validation (`stream` =
/// u64::MAX) evenly spaced through the cloud, so every epoch compares
/// against the same points; for training, a seeded draw per epoch.
fn truth_batch(
    objects: &[ObjectData],
    instances: &[Instance],
    count: usize,
    seed: u64,
    stream: u64,
    device: &Device,
) -> Tensor<3> {
    let mut data = Vec::with_capacity(instances.len() * count * 3);
    for inst in instances {
        let cloud = &objects[inst.object].ground_truth;
        let mut r = rng(derive_seed_path(
            seed,
            &[TRUTH_STREAM, stream, objects[inst.object].id],
        ));
        for k in 0..count {
            let p = if cloud.len() >= count && stream == u64::MAX {
                cloud[k * cloud.len() / count]
            } else {
                cloud[r.random_range(0..cloud.len())]
            };
            data.extend_from_slice(&p);
        }
    }
    Tensor::<3>::from_data(TensorData::new(data, [instances.len(), count, 3]), device)
}

/// Chamfer losses [B] of a batch.
fn batch_loss(
    model: &ReconModel,
    graph: &MeshGraph,
    config: &ReconConfig,
    objects: &[ObjectData],
    instances: &[Instance],
    stream: u64,
    device: &Device,
) -> Tensor<1> {
    let input = batch_input(graph, config.setting, objects, instances, device);
    let predicted = model.forward(graph, &input);
    let faces: Vec<Vec<[u32; 3]>> = instances
        .iter()
        .map(|inst| {
            surface_faces(
                graph,
                &slot_classes(graph, &objects[inst.object], &inst.actions),
            )
        })
        .collect();
    let points = sample_predicted(
        predicted,
        &faces,
        config.mesh_points,
        config.seed,
        &[stream],
    );
    let truth = truth_batch(
        objects,
        instances,
        config.ground_truth_points,
        config.seed,
        stream,
        device,
    );
    chamfer(points, truth)
}

/// The validation loss: every object with its seeded random actions.
fn validation_loss(
    model: &ReconModel,
    graph: &MeshGraph,
    config: &ReconConfig,
    objects: &[ObjectData],
    device: &Device,
) -> f64 {
    let model = model.valid();
    let plain = device.clone().inner();
    run::mean_loss(
        as_configured(
            config,
            validation_batches(objects, config.seed, config.batch_size),
        ),
        |chunk| batch_loss(&model, graph, config, objects, chunk, u64::MAX, &plain),
    )
    .expect("batches from memory")
}

/// `batches` as `config` trains on them: a touch-blind model sees no
/// action at all.
fn as_configured(
    config: &ReconConfig,
    batches: Vec<Result<Vec<Instance>>>,
) -> Vec<Result<Vec<Instance>>> {
    if !config.touch_blind {
        return batches;
    }
    batches
        .into_iter()
        .map(|b| {
            b.map(|v| {
                v.into_iter()
                    .map(|i| Instance {
                        actions: Vec::new(),
                        ..i
                    })
                    .collect()
            })
        })
        .collect()
}

fn split_ids(dataset: &Dataset, split: &str, max: usize) -> Result<Vec<u64>> {
    let mut ids = dataset.split(split)?.to_vec();
    if max > 0 {
        ids.truncate(max);
    }
    Ok(ids)
}

/// The predicted meshes (vision charts + touch charts) of `instances`.
pub fn predict_meshes(
    model: &ReconModel,
    graph: &MeshGraph,
    setting: Setting,
    objects: &[ObjectData],
    instances: &[Instance],
    device: &Device,
) -> Vec<TriMesh> {
    let values = predict_vertices(model, graph, setting, objects, instances, device);
    meshes_of(graph, objects, instances, &values)
}

/// Instances per forward pass at inference. A batch is cut into chunks of
/// this size that run in parallel (burn's CPU kernels of this model's
/// sizes mostly run on one thread); the size is fixed, so predictions do
/// not depend on the thread count.
pub const INFERENCE_CHUNK: usize = 10;

/// The predicted vertices of `instances`: [B·V·3] (object frame, metres).
/// With vision, the image CNNs run once per distinct object.
pub fn predict_vertices(
    model: &ReconModel,
    graph: &MeshGraph,
    setting: Setting,
    objects: &[ObjectData],
    instances: &[Instance],
    device: &Device,
) -> Vec<f32> {
    let (unique, image_of) = distinct_objects(instances);
    let maps = if setting.uses_vision() {
        model.vision_stage(
            graph,
            images_of(objects, &unique, device),
            &cameras_of(objects, &unique, device),
        )
    } else {
        None
    };
    predict_chunks(
        model,
        graph,
        setting,
        objects,
        instances,
        &image_of,
        maps.as_ref(),
        device,
    )
}

/// The vision stage of one object (image maps and first deformation;
/// `None` without vision), to be
/// reused by [`predict_object_vertices`] for every prediction of it.
pub fn object_image_maps(
    model: &ReconModel,
    graph: &MeshGraph,
    setting: Setting,
    object: &ObjectData,
    device: &Device,
) -> Option<ImageMaps> {
    if setting.uses_vision() {
        let objects = std::slice::from_ref(object);
        model.vision_stage(
            graph,
            images_of(objects, &[0], device),
            &cameras_of(objects, &[0], device),
        )
    } else {
        None
    }
}

/// [`predict_vertices`] of instances of one object (`Instance::object`
/// 0), with its image maps from [`object_image_maps`].
pub fn predict_object_vertices(
    model: &ReconModel,
    graph: &MeshGraph,
    setting: Setting,
    object: &ObjectData,
    maps: Option<&ImageMaps>,
    instances: &[Instance],
    device: &Device,
) -> Vec<f32> {
    assert!(
        instances.iter().all(|i| i.object == 0),
        "instances of the one object given"
    );
    predict_chunks(
        model,
        graph,
        setting,
        std::slice::from_ref(object),
        instances,
        &vec![0i64; instances.len()],
        maps,
        device,
    )
}

/// The forward passes of [`predict_vertices`], `INFERENCE_CHUNK`
/// instances at a time in parallel; instance i shows image `image_of[i]`
/// of `maps`.
#[allow(clippy::too_many_arguments)]
fn predict_chunks(
    model: &ReconModel,
    graph: &MeshGraph,
    setting: Setting,
    objects: &[ObjectData],
    instances: &[Instance],
    image_of: &[i64],
    maps: Option<&ImageMaps>,
    device: &Device,
) -> Vec<f32> {
    let chunks: Vec<Vec<f32>> = instances
        .par_chunks(INFERENCE_CHUNK)
        .zip(image_of.par_chunks(INFERENCE_CHUNK))
        .map(|(chunk, image_of)| {
            let input =
                batch_input_sharing_images(graph, setting, objects, chunk, image_of, device);
            model
                .forward_with_maps(graph, &input, maps)
                .into_data()
                .try_to_vec::<f32>()
                .expect("f32 vertices")
        })
        .collect();
    chunks.concat()
}

/// The meshes (vision charts + touch charts) of predicted vertices.
pub fn meshes_of(
    graph: &MeshGraph,
    objects: &[ObjectData],
    instances: &[Instance],
    values: &[f32],
) -> Vec<TriMesh> {
    let v = graph.vertices();
    instances
        .iter()
        .enumerate()
        .map(|(i, inst)| {
            let positions = values[i * v * 3..(i + 1) * v * 3]
                .chunks(3)
                .map(|p| [p[0], p[1], p[2]])
                .collect();
            let faces = surface_faces(
                graph,
                &slot_classes(graph, &objects[inst.object], &inst.actions),
            );
            TriMesh::new(positions, faces).without_unused_vertices()
        })
        .collect()
}

/// Stream of the evaluation's random actions ("eval").
const EVAL_STREAM: u64 = 0x6576616c;

/// CD after 0..=5 random actions on `objects` (and F1 with vision).
pub fn evaluate(
    model: &ReconModel,
    config: &ReconConfig,
    objects: &[ObjectData],
    device: &Device,
) -> ReconEvaluation {
    let graph = setting_graph(config.setting);
    let model = model.valid();
    let plain = device.clone().inner();
    let mut curves: Vec<Vec<f64>> = Vec::with_capacity(objects.len());
    let (mut f1, mut f1_2) = (0.0f64, 0.0f64);
    for (o, object) in objects.iter().enumerate() {
        // (A touch-blind model gets no touch at any k; each k keeps its
        // sampling seed, so its CDs pair with a touch model's.)
        let instances: Vec<Instance> = (0..=super::data::MAX_ACTIONS)
            .map(|n| Instance {
                object: o,
                actions: if config.touch_blind {
                    Vec::new()
                } else {
                    random_actions(config.seed, EVAL_STREAM, object.id, n)
                },
            })
            .collect();
        let meshes = predict_meshes(&model, &graph, config.setting, objects, &instances, &plain);
        let mut curve = Vec::with_capacity(meshes.len());
        for (n, mesh) in meshes.iter().enumerate() {
            let seed = derive_seed_path(config.seed, &[EVAL_STREAM, object.id, n as u64]);
            curve.push(mesh_chamfer(mesh, &object.ground_truth, config, seed));
            if n == 0 && config.setting.uses_vision() {
                let predicted = sample_surface(mesh, config.eval_points, seed);
                let truth = subsample(&object.ground_truth, config.eval_points, seed);
                f1 += f1_score(&predicted, &truth, config.f1_threshold).f1;
                f1_2 += f1_score(&predicted, &truth, 2.0 * config.f1_threshold).f1;
            }
        }
        curves.push(curve);
    }
    let count = objects.len().max(1) as f64;
    let chamfer_by_actions = mean_curve(&curves);
    let percent_of_initial = mean_percent_of_initial(&curves);
    let percent_of_mean_initial = percent_of_mean_initial(&curves);
    let vision = config.setting.uses_vision();
    ReconEvaluation {
        chamfer_by_actions,
        percent_of_initial,
        percent_of_mean_initial,
        per_object: curves,
        f1_tau: vision.then(|| 100.0 * f1 / count),
        f1_2tau: vision.then(|| 100.0 * f1_2 / count),
        objects: objects.len(),
    }
}

/// Stream of the CDs that compare predictions of one object ("cdob").
const OBJECT_CHAMFER_STREAM: u64 = 0x63646f62;

/// The seed of every CD that ranks predictions of one object against each
/// other (the oracle's candidates, the policy environment's states): one
/// seed per object, so that all of them see the same ground-truth subsample
/// and the same uniform draws on their surfaces (common random numbers).
/// A greedy step then compares meshes, not sampling noise: with a fresh
/// seed per candidate the minimum of 45–50 noisy CDs is biased low and the
/// greedy curve rises where nothing improved.
pub fn object_chamfer_seed(config: &ReconConfig, object_id: u64) -> u64 {
    derive_seed_path(config.seed, &[OBJECT_CHAMFER_STREAM, object_id])
}

/// The evaluation CDs (m²) of predicted meshes of `object`, in parallel,
/// every one drawn with the object's one sampling seed
/// ([`object_chamfer_seed`]: common random numbers, so that candidates
/// differ by their meshes, not their sampling).
pub fn object_chamfers(meshes: &[TriMesh], object: &ObjectData, config: &ReconConfig) -> Vec<f64> {
    let truth = TruthDraws::new(
        &object.ground_truth,
        config,
        object_chamfer_seed(config, object.id),
    );
    truth.index().chamfers(meshes)
}

/// The ground-truth side of [`mesh_chamfer`] for one seed, drawn once: the
/// subsample of each of the `eval_samplings` samplings. Many predictions
/// of one object under one seed (the oracle's candidates, the policy
/// environment's states) share it; [`TruthDraws::index`] builds its k-d
/// trees once for all of them.
pub struct TruthDraws {
    eval_points: usize,
    /// (the sampling's seed, the truth's subsample), in sampling order.
    draws: Vec<(u64, Vec<[f32; 3]>)>,
}

impl TruthDraws {
    /// The draws [`mesh_chamfer`] makes of `ground_truth` with `seed`.
    pub fn new(ground_truth: &[[f32; 3]], config: &ReconConfig, seed: u64) -> Self {
        let draws = (0..config.eval_samplings.max(1))
            .map(|s| {
                let seed = derive_seed_path(seed, &[s as u64]);
                (seed, subsample(ground_truth, config.eval_points, seed))
            })
            .collect();
        TruthDraws {
            eval_points: config.eval_points,
            draws,
        }
    }

    /// The draws with their k-d trees.
    pub fn index(&self) -> IndexedTruth<'_> {
        IndexedTruth {
            eval_points: self.eval_points,
            samplings: self
                .draws
                .iter()
                .map(|(seed, cloud)| (*seed, IndexedCloud::new(cloud)))
                .collect(),
        }
    }
}

/// [`TruthDraws`] with their k-d trees.
pub struct IndexedTruth<'a> {
    eval_points: usize,
    samplings: Vec<(u64, IndexedCloud<'a>)>,
}

impl IndexedTruth<'_> {
    /// [`mesh_chamfer`] of `mesh` with the draws' seed, digit for digit:
    /// the same surface samples, the same nearest neighbours, the same
    /// sums in the same order (only the truth's draws and trees are reused).
    pub fn chamfer(&self, mesh: &TriMesh) -> f64 {
        self.samplings
            .iter()
            .map(|(seed, truth)| {
                let predicted = sample_surface(mesh, self.eval_points, *seed);
                chamfer_parts(&IndexedCloud::new(&predicted), truth).total()
            })
            .sum::<f64>()
            / self.samplings.len() as f64
    }

    /// [`IndexedTruth::chamfer`] of every mesh, in parallel.
    pub fn chamfers(&self, meshes: &[TriMesh]) -> Vec<f64> {
        meshes.par_iter().map(|mesh| self.chamfer(mesh)).collect()
    }
}

/// The evaluation CD (m²) of a predicted mesh against a ground-truth
/// cloud: `eval_points` on each side, the mean of `eval_samplings`
/// samplings (appendix: 30,000 and 3), seeded by `seed`.
pub fn mesh_chamfer(
    mesh: &TriMesh,
    ground_truth: &[[f32; 3]],
    config: &ReconConfig,
    seed: u64,
) -> f64 {
    let samplings = config.eval_samplings.max(1);
    (0..samplings)
        .map(|s| {
            let seed = derive_seed_path(seed, &[s as u64]);
            let predicted = sample_surface(mesh, config.eval_points, seed);
            let truth = subsample(ground_truth, config.eval_points, seed);
            chamfer_distance(&predicted, &truth)
        })
        .sum::<f64>()
        / samplings as f64
}

/// `count` points of `cloud` (all of them, or a seeded draw).
fn subsample(cloud: &[[f32; 3]], count: usize, seed: u64) -> Vec<[f32; 3]> {
    if cloud.len() <= count {
        return cloud.to_vec();
    }
    let mut r = rng(seed);
    (0..count)
        .map(|_| cloud[r.random_range(0..cloud.len())])
        .collect()
}

/// Loads a trained model from a run folder (its config and best weights).
pub fn load_run(run_dir: &Path, device: &Device) -> Result<(ReconConfig, ReconModel)> {
    let config = ReconConfig::from_run(run_dir)?;
    let model = run::load_weights(
        ReconModel::with(config.setting, config.gcn, config.architecture, device),
        &run_dir.join("best.safetensors"),
        &format!("reconstruction model ({})", config.setting.name()),
    )?;
    Ok((config, model))
}

/// Trains the reconstruction model into the run folder `out`.
pub fn train(
    config: &ReconConfig,
    out: &Path,
    resume: bool,
    progress: &dyn Fn(&str),
) -> Result<ReconReport> {
    train_until(config, out, resume, progress, None)
}

/// As [`train`], stopping after epoch `stop_after` (0-based) if given.
pub fn train_until(
    config: &ReconConfig,
    out: &Path,
    resume: bool,
    progress: &dyn Fn(&str),
    stop_after: Option<u64>,
) -> Result<ReconReport> {
    crate::run::check_config(config)?;
    let (run, state) = RunFolder::open(out, &run::stored_config(config, out)?, resume)?;
    let dataset = Arc::new(Dataset::open(&config.dataset)?);
    let device = device(&config.device)?.autodiff();
    let setting = config.setting;
    let graph = setting_graph(setting);
    let load = |split: &str, max: usize| -> Result<Vec<ObjectData>> {
        let ids = split_ids(&dataset, split, max)?;
        let mut objects = load_objects(&dataset, &ids, setting).with_context(|| {
            format!("loading the {split} split of {}", config.dataset.display())
        })?;
        for object in &mut objects {
            apply_slot_source(object, config.ablation.slots, setting.fingers());
        }
        Ok(objects)
    };
    let train_objects = load("reconstruction_train", config.max_train_objects)?;
    let validation_objects = if config.ablation.validate_on_training {
        train_objects.clone()
    } else {
        load("validation", config.max_validation_objects)?
    };
    if train_objects.is_empty() {
        bail!(
            "{}: the reconstruction_train split has no objects",
            config.dataset.display()
        );
    }
    progress(&format!(
        "{}: {} training and {} validation objects, {} vertices, {} slots",
        setting.name(),
        train_objects.len(),
        validation_objects.len(),
        graph.vertices(),
        graph.slots
    ));
    // (Every parameter drawn now, in module order: see `seeded`.)
    let model = crate::device::seeded(&device, config.seed, || {
        ReconModel::with(setting, config.gcn, config.architecture, &device)
    });
    let settings = FitSettings {
        learning_rate: config.learning_rate,
        adam_epsilon: config.adam_epsilon,
        epochs: config.epochs,
        patience: config.patience,
        batch_size: config.batch_size,
        title: format!("reconstruction {}: Chamfer loss (m²)", setting.name()),
        what: format!("reconstruction model ({})", setting.name()),
        stop_after,
        progress,
    };
    let (_, state, stopped) = fit(
        &run,
        state,
        model,
        &settings,
        |epoch| {
            Ok(as_configured(
                config,
                shuffled_batches(&train_objects, config.seed, epoch, config.batch_size),
            )
            .into_iter())
        },
        |model, chunk, epoch| {
            batch_loss(model, &graph, config, &train_objects, chunk, epoch, &device)
        },
        |model| {
            Ok(validation_loss(
                model,
                &graph,
                config,
                &validation_objects,
                &device,
            ))
        },
    )?;
    if stopped {
        return Ok(ReconReport {
            run: out.to_path_buf(),
            setting,
            touch_blind: config.touch_blind,
            epochs_done: state.epochs_done,
            best_epoch: state.best_epoch,
            best_validation_loss: state.best_validation_loss,
            train_objects: train_objects.len(),
            validation_objects: validation_objects.len(),
            test: None,
        });
    }
    let (_, best) = load_run(out, &device)?;
    let test_objects = load("test", config.max_test_objects)?;
    let test = (!test_objects.is_empty()).then(|| evaluate(&best, config, &test_objects, &device));
    // Example predictions of the first test object, as OBJ.
    if let Some(first) = test_objects.first() {
        let instances: Vec<Instance> = [0, super::data::MAX_ACTIONS]
            .iter()
            .map(|&n| Instance {
                object: 0,
                actions: random_actions(config.seed, EVAL_STREAM, first.id, n),
            })
            .collect();
        let meshes = predict_meshes(
            &best.valid(),
            &graph,
            setting,
            &test_objects,
            &instances,
            &device.clone().inner(),
        );
        for (mesh, n) in meshes.iter().zip([0, super::data::MAX_ACTIONS]) {
            let path = run.path(&format!("prediction_object{}_{n}actions.obj", first.id));
            activetouch_geometry::io::write_mesh(&path, mesh)
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
    }
    let report = ReconReport {
        run: out.to_path_buf(),
        setting,
        touch_blind: config.touch_blind,
        epochs_done: state.epochs_done,
        best_epoch: state.best_epoch,
        best_validation_loss: state.best_validation_loss,
        train_objects: train_objects.len(),
        validation_objects: validation_objects.len(),
        test,
    };
    std::fs::write(
        run.path("report.json"),
        serde_json::to_string_pretty(&report)?,
    )?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recon::data::{CameraPose, SlotChart};
    use crate::recon::layers::{MASK_NO_TOUCH, MASK_TOUCH};
    use crate::recon::vision::IMAGE;

    /// An object with a random image, a camera 0.6 m away and a random
    /// chart (touch or no-touch) for every action and finger.
    fn object(id: u64, setting: Setting) -> ObjectData {
        let mut r = rng(id);
        let charts = (0..super::super::data::ACTIONS)
            .map(|_| {
                setting
                    .fingers()
                    .iter()
                    .map(|_| SlotChart {
                        class: if r.random_bool(0.7) {
                            MASK_TOUCH
                        } else {
                            MASK_NO_TOUCH
                        },
                        vertices: (0..25)
                            .map(|_| {
                                [
                                    r.random_range(-0.1..0.1),
                                    r.random_range(-0.1..0.1),
                                    r.random_range(-0.1..0.1),
                                ]
                            })
                            .collect(),
                    })
                    .collect()
            })
            .collect();
        ObjectData {
            id,
            ground_truth: vec![[0.0; 3]],
            image: setting
                .uses_vision()
                .then(|| (0..3 * IMAGE * IMAGE).map(|_| r.random::<f32>()).collect()),
            camera: setting.uses_vision().then(|| CameraPose {
                rotation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                translation: [0.0, 0.0, -0.6],
                tan_half_fov: 0.577,
            }),
            charts,
        }
    }

    fn max_abs_difference(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max)
    }

    /// Inference in parallel chunks with the image CNNs run once per
    /// object gives what the model gives each instance alone.
    #[test]
    fn chunked_inference_equals_one_instance_at_a_time() {
        let device = Device::flex();
        device.seed(11);
        let gcn = GcnShape {
            layers: 2,
            hidden: 16,
            shared: 0.33,
        };
        for setting in [Setting::TG, Setting::VtP] {
            let graph = setting_graph(setting);
            let model = ReconModel::new(setting, gcn, &device);
            let objects = vec![object(1, setting), object(2, setting)];
            // 23 instances: the objects interleaved, so that chunks of 10
            // hold both and the last chunk is short.
            let instances: Vec<Instance> = (0..23)
                .map(|i| Instance {
                    object: (i * 7 / 3) % 2,
                    actions: (0..i % 6).map(|a| (3 * a + i) % 50).collect(),
                })
                .collect();
            let together = predict_vertices(&model, &graph, setting, &objects, &instances, &device);
            let alone: Vec<f32> = instances
                .iter()
                .flat_map(|inst| {
                    let input = batch_input(
                        &graph,
                        setting,
                        &objects,
                        std::slice::from_ref(inst),
                        &device,
                    );
                    model
                        .forward(&graph, &input)
                        .into_data()
                        .try_to_vec::<f32>()
                        .unwrap()
                })
                .collect();
            let worst = max_abs_difference(&together, &alone);
            assert!(worst < 1e-5, "{setting:?}: differs by {worst}");
            // One object's predictions with its vision stage kept (as the
            // policy environment runs them).
            let maps = object_image_maps(&model, &graph, setting, &objects[1], &device);
            let of_1: Vec<Instance> = instances
                .iter()
                .filter(|i| i.object == 1)
                .map(|i| Instance {
                    object: 0,
                    actions: i.actions.clone(),
                })
                .collect();
            let kept = predict_object_vertices(
                &model,
                &graph,
                setting,
                &objects[1],
                maps.as_ref(),
                &of_1,
                &device,
            );
            let v3 = graph.vertices() * 3;
            let alone_of_1: Vec<f32> = instances
                .iter()
                .enumerate()
                .filter(|(_, i)| i.object == 1)
                .flat_map(|(n, _)| alone[n * v3..(n + 1) * v3].to_vec())
                .collect();
            let worst = max_abs_difference(&kept, &alone_of_1);
            assert!(worst < 1e-5, "{setting:?}, one object: differs by {worst}");
        }
    }
}
