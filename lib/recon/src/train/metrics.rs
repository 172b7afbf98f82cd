//! The Chamfer distances a trained model is judged by: of each predicted
//! mesh against its object's ground truth, with the sampling seeded per
//! object, and a split's evaluation.

use crate::data::{Instance, ObjectData, random_actions};
use crate::model::ReconModel;
use crate::train::{Predictor, ReconConfig, ReconEvaluation};
use activetouch_geometry::TriMesh;
use activetouch_geometry::chamfer::{
    IndexedCloud, chamfer_distance, chamfer_parts, f1_score, mean_curve, mean_percent_of_initial,
    percent_of_mean_initial,
};
use activetouch_geometry::extent::{surface_thinness, thinness};
use activetouch_geometry::rng::{derive_seed_path, rng};
use activetouch_geometry::sample::sample_surface;
use burn::module::Module;
use burn::tensor::Device;
use rand::RngExt;
use rayon::prelude::*;

/// The test evaluation's first `n` random actions on object `id` (each
/// `n` extends `n − 1`'s).
pub fn evaluation_actions(config: &ReconConfig, id: u64, n: usize) -> Vec<usize> {
    random_actions(
        config.seed,
        activetouch_geometry::rng::streams::EVALUATION,
        id,
        n,
    )
}

/// The test evaluation's instance of object `object` (its index among the
/// evaluated objects, id `id`) after `n` actions: none at any `n` for a
/// touch-blind model (each `n` keeps its sampling seed, so its CDs pair
/// with a touch model's).
pub fn evaluation_instance(config: &ReconConfig, object: usize, id: u64, n: usize) -> Instance {
    Instance {
        object,
        actions: if config.touch_blind {
            Vec::new()
        } else {
            evaluation_actions(config, id, n)
        },
    }
}

/// The sampling seed of the test evaluation's CD of object `id` after `n`
/// actions.
pub fn evaluation_seed(config: &ReconConfig, id: u64, n: usize) -> u64 {
    derive_seed_path(
        config.seed,
        &[activetouch_geometry::rng::streams::EVALUATION, id, n as u64],
    )
}

/// CD after 0..=5 random actions on `objects` (and F1 with vision).
pub fn evaluate(
    model: &ReconModel,
    config: &ReconConfig,
    objects: &[ObjectData],
    device: &Device,
) -> ReconEvaluation {
    let graph = config.graph();
    let model = model.valid();
    let plain = device.clone().inner();
    let mut curves: Vec<Vec<f64>> = Vec::with_capacity(objects.len());
    let (mut f1, mut f1_2) = (0.0f64, 0.0f64);
    let mut shapes = Thinness::default();
    for (o, object) in objects.iter().enumerate() {
        let instances: Vec<Instance> = (0..=crate::data::BUDGET)
            .map(|n| evaluation_instance(config, o, object.id, n))
            .collect();
        let meshes =
            Predictor::new(&model, &graph, config.setting, &plain).meshes(objects, &instances);
        let mut curve = Vec::with_capacity(meshes.len());
        for (n, mesh) in meshes.iter().enumerate() {
            let seed = evaluation_seed(config, object.id, n);
            curve.push(mesh_chamfer(mesh, &object.ground_truth, config, seed));
            if n == 0 || n == crate::data::BUDGET {
                let shape = f64::from(surface_thinness(mesh, seed));
                if n == 0 {
                    shapes.predicted_no_touch.push(shape);
                    shapes.truth.push(f64::from(thinness(&object.ground_truth)));
                } else {
                    shapes.predicted.push(shape);
                }
            }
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
        thinness: Some(shapes.correlated()),
    }
}

/// Is the shape taken? Every test object's thinness
/// (`activetouch_geometry::extent::thinness`: smallest principal extent
/// over the largest) in its ground truth and in the predictions with no
/// touch and after the budget's random actions, and their correlations.
#[derive(
    Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
pub struct Thinness {
    /// Pearson's r of predicted against true thinness after the budget
    /// (none for fewer than two objects or a constant series).
    pub r: Option<f64>,
    /// The same with no touch.
    pub r_no_touch: Option<f64>,
    /// Mean true thinness over the test objects.
    pub mean_truth: f64,
    /// Mean predicted thinness after the budget.
    pub mean_predicted: f64,
    /// Mean predicted thinness with no touch.
    pub mean_predicted_no_touch: f64,
    /// Each test object's true thinness, in the split's order.
    pub truth: Vec<f64>,
    /// Each test object's predicted thinness after the budget.
    pub predicted: Vec<f64>,
    /// Each test object's predicted thinness with no touch.
    pub predicted_no_touch: Vec<f64>,
}

impl Thinness {
    fn correlated(self) -> Thinness {
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        Thinness {
            r: pearson(&self.truth, &self.predicted),
            r_no_touch: pearson(&self.truth, &self.predicted_no_touch),
            mean_truth: mean(&self.truth),
            mean_predicted: mean(&self.predicted),
            mean_predicted_no_touch: mean(&self.predicted_no_touch),
            ..self
        }
    }
}

/// Pearson's correlation of two equally long series (none when either is
/// constant or they are shorter than 2).
pub fn pearson(a: &[f64], b: &[f64]) -> Option<f64> {
    let n = a.len().min(b.len());
    if n < 2 {
        return None;
    }
    let (ma, mb) = (
        a[..n].iter().sum::<f64>() / n as f64,
        b[..n].iter().sum::<f64>() / n as f64,
    );
    let (mut ab, mut aa, mut bb) = (0.0, 0.0, 0.0);
    for (x, y) in a[..n].iter().zip(&b[..n]) {
        ab += (x - ma) * (y - mb);
        aa += (x - ma) * (x - ma);
        bb += (y - mb) * (y - mb);
    }
    let r = ab / (aa * bb).sqrt();
    r.is_finite().then_some(r)
}

/// The seed of every CD that ranks predictions of one object against each
/// other (the oracle's candidates, the policy environment's states): one
/// seed per object, so that all of them see the same ground-truth subsample
/// and the same uniform draws on their surfaces (common random numbers).
/// A greedy step then compares meshes, not sampling noise: with a fresh
/// seed per candidate the minimum of 45–50 noisy CDs is biased low and the
/// greedy curve rises where nothing improved.
pub fn object_chamfer_seed(config: &ReconConfig, object_id: u64) -> u64 {
    derive_seed_path(
        config.seed,
        &[
            activetouch_geometry::rng::streams::OBJECT_CHAMFER,
            object_id,
        ],
    )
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
    pub(crate) eval_points: usize,
    /// (the sampling's seed, the truth's subsample), in sampling order.
    pub(crate) draws: Vec<(u64, Vec<[f32; 3]>)>,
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
    pub(crate) eval_points: usize,
    pub(crate) samplings: Vec<(u64, IndexedCloud<'a>)>,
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
pub(crate) fn subsample(cloud: &[[f32; 3]], count: usize, seed: u64) -> Vec<[f32; 3]> {
    if cloud.len() <= count {
        return cloud.to_vec();
    }
    let mut r = rng(seed);
    (0..count)
        .map(|_| cloud[r.random_range(0..cloud.len())])
        .collect()
}
