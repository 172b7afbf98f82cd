//! The reconstruction trainer's config (a TOML file; appendix C.2's values
//! by default).

use crate::ablation::ReconAblation;
use crate::layers::{GcnGrid, GcnShape};
use crate::locality::ReconArchitecture;
use crate::model::Setting;
use activetouch_training::device::DeviceKind;
use activetouch_training::run::{ADAM_EPSILON, FitConfig};
use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Every hyper-parameter of `train-recon`, the appendix's values as
/// defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ReconConfig {
    /// The dataset folder (made by gen-dataset, with the `touch-charts` stage).
    pub dataset: PathBuf,
    pub setting: Setting,
    /// Appendix: learning rate 0.0001, 1000 epochs, batch 12, patience 70.
    pub fit: FitConfig,
    /// Table 7's K, H and C (the grid's middle values by default).
    pub gcn: GcnShape,
    /// Points sampled on the prediction per instance for the training loss.
    pub mesh_points: usize,
    /// Points drawn from the ground-truth cloud per instance for the training loss.
    pub ground_truth_points: usize,
    /// Evaluation: points sampled on each side of the Chamfer distance
    /// (appendix: 30,000).
    pub eval_points: usize,
    /// Samplings of the evaluation, their CDs averaged (appendix: 3).
    pub eval_samplings: usize,
    /// F1's distance threshold τ (metres; objects' longest side is 0.3226 m
    /// by default).
    pub f1_threshold: f32,
    /// Most objects used from the training split (0 = all); a quickstart
    /// knob.
    pub max_train_objects: usize,
    /// Most objects used from the validation split (0 = all); a quickstart knob.
    pub max_validation_objects: usize,
    /// Most objects used from the test split (0 = all); a quickstart knob.
    pub max_test_objects: usize,
    /// The seed of the initial weights, the shuffles and every draw.
    pub seed: u64,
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
    /// What each training step minimises per instance (the validation loss,
    /// and so the best epoch, is the Chamfer distance either way).
    #[serde(default)]
    pub training_loss: TrainingLoss,
    /// When a training step's loss draws its points (on the prediction
    /// and from the ground truth).
    #[serde(default)]
    pub sampling: LossSampling,
    /// Deep supervision (not the paper's loss): a training step minimises
    /// the mean of the CDs after each deformation, not the last one's
    /// alone (validation and the test read the last one).
    #[serde(default)]
    pub deep_supervision: bool,
}

/// When the training loss draws its random points.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum LossSampling {
    /// Fresh points every step, as the release's sampling does.
    #[default]
    PerStep,
    /// One draw per epoch and place in the batch, reused by every step of
    /// the epoch (this toolchain's former behaviour, kept for ablations).
    PerEpoch,
}

/// The per-instance training objective.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum TrainingLoss {
    /// The Chamfer distance (m²), the paper's loss.
    #[default]
    Chamfer,
    /// ln of the Chamfer distance: each instance's gradient divided by its
    /// own CD, so an object that is already close counts as much as one far
    /// off (the paper's per-object measure is a ratio of CDs). Not the
    /// paper's; the training curve shows the epoch's geometric-mean CD
    /// ([`TrainingLoss::shown`]).
    LogChamfer,
}

impl TrainingLoss {
    /// What a training step minimises, from the instances' CDs [B] (m²).
    pub fn objective(self, chamfer: Tensor<1>) -> Tensor<1> {
        match self {
            TrainingLoss::Chamfer => chamfer,
            TrainingLoss::LogChamfer => chamfer.clamp_min(1e-12).log(),
        }
    }

    /// The mean objective of an epoch back in m²: for the log loss,
    /// exp(mean ln CD), the instances' geometric-mean CD.
    pub fn shown(self) -> fn(f64) -> f64 {
        match self {
            TrainingLoss::Chamfer => std::convert::identity,
            TrainingLoss::LogChamfer => f64::exp,
        }
    }

    /// What the loss curves' title adds to say what the training curve is.
    pub fn curve_note(self) -> &'static str {
        match self {
            TrainingLoss::Chamfer => "",
            TrainingLoss::LogChamfer => "; training: geometric mean (ln-CD loss)",
        }
    }
}

impl ReconConfig {
    /// The mesh graph this config's model deforms: its setting's slots,
    /// the vision charts on the architecture's sphere.
    pub fn graph(&self) -> crate::graph::MeshGraph {
        crate::model::setting_graph_with(self.setting, self.architecture.sphere_radius_m as f32)
    }
}

impl Default for ReconConfig {
    fn default() -> Self {
        ReconConfig {
            dataset: PathBuf::from("output/paper/dataset"),
            setting: Setting::VtG,
            fit: FitConfig {
                learning_rate: 1e-4,
                adam_epsilon: ADAM_EPSILON,
                epochs: 1000,
                batch_size: 12,
                patience: 70,
                device: DeviceKind::Cpu,
                warmup_steps: 0,
                decay: activetouch_training::run::LearningRateDecay::None,
                final_learning_rate_fraction: 0.01,
            },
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
            grid: GcnGrid::reconstruction(),
            touch_blind: false,
            ablation: ReconAblation::default(),
            architecture: ReconArchitecture::default(),
            training_loss: TrainingLoss::Chamfer,
            sampling: LossSampling::PerStep,
            deep_supervision: false,
        }
    }
}

activetouch_training::trainer_config!(ReconConfig, folders: [dataset]);

impl activetouch_config::Validate for ReconConfig {
    fn validate(&self, c: &mut activetouch_config::Checks) {
        // setting: an enum, checked by the parser.
        use activetouch_config::limits::{MAX_POINTS, MAX_SAMPLINGS};
        self.check_fit_and_folders(c);
        c.table("gcn", &self.gcn);
        c.between("mesh_points", self.mesh_points, 1, MAX_POINTS);
        c.between(
            "ground_truth_points",
            self.ground_truth_points,
            1,
            MAX_POINTS,
        );
        c.between("eval_points", self.eval_points, 1, MAX_POINTS);
        c.between("eval_samplings", self.eval_samplings, 1, MAX_SAMPLINGS);
        // Metres: objects are at most 10 m long, and a τ of 1 m already
        // counts every point of a default (0.3226 m) object as matched.
        c.positive_fraction("f1_threshold", self.f1_threshold);
        // max_*_objects: any (0 = all); seed: any.
        c.table("grid", &self.grid);
        c.table("architecture", &self.architecture);
        c.table("ablation", &self.ablation);
        let widest = self
            .grid
            .widest_training_bytes(self.gcn, self.fit.batch_size, MIN_VERTICES);
        c.fits_in_memory(
            &format!(
                "a training step ({} instances' {} × {} Chamfer distances, the GCN's \
                 activations and its weights with Adam's state)",
                self.fit.batch_size, self.mesh_points, self.ground_truth_points
            ),
            chamfer_bytes(
                self.fit.batch_size,
                self.mesh_points,
                self.ground_truth_points,
            ) + widest,
        );
    }
}

/// The vertices every setting's mesh has at least: the vision charts.
const MIN_VERTICES: usize = crate::sphere::CHARTS * crate::graph::SLOT_VERTICES;

/// The bytes of a batch's pairwise distances between `a` and `b` points
/// in the differentiable Chamfer distance (`activetouch_training::
/// chamfer`): autodiff keeps each instance's `a × b` clamped distances
/// (f32) until the backward pass.
pub fn chamfer_bytes(batch: usize, a: usize, b: usize) -> f64 {
    batch as f64 * a as f64 * b as f64 * 4.0
}
