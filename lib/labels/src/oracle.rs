//! `gen-dataset oracle DIR --recon RUN`: the greedy oracle of one setting's
//! trained reconstruction model, as a stage of its own (`oracle_<setting>/`).
//!
//! For every object of the policy-train, validation, test and
//! autoencoder-train splits: 5 greedy steps; at each, the CD obtained by
//! adding each unused action (the whole 5 × 50 table, NaN for actions
//! already taken), computed by the model against the ground truth with the
//! run's evaluation settings (`eval_points` per side, mean of
//! `eval_samplings`; appendix: 30,000 and 3) with one sampling seed per
//! object for every candidate of every step (common random numbers, the
//! same seed as the policy environment's: a set's CD here equals the
//! environment's); the step takes the smallest.
//! The candidates of a step are one forward pass. Reads only the objects,
//! vision and touch-chart shards and the run's weights; distributable and
//! resumable like the other stages (a shard is kept only if it was made
//! with the same weights and settings).

use activetouch_config::protocol::Split;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use activetouch_recon::data::{ACTIONS, BUDGET, Instance, ObjectData, load_object};
use activetouch_recon::graph::MeshGraph;
use activetouch_recon::model::{ReconModel, Setting};
use activetouch_recon::train::{
    Predictor, ReconConfig, TruthDraws, load_run, meshes_of, object_chamfer_seed,
};
use activetouch_shards::Dataset;
use activetouch_shards::layout::{Stage, object_time_ns, topic};
use activetouch_shards::manifest::file_sha256;
use activetouch_shards::schema::{OracleStep, OracleTable};
use activetouch_training::burn::tensor::Device;
use anyhow::{Context, Result};
use rayon::prelude::*;

use activetouch_shards::progress::Progress;
use activetouch_shards::shard_files::{Plan, ShardSelection};

/// The splits the oracle labels.
pub const SPLITS: [Split; 4] = [
    Split::PolicyTrain,
    Split::Validation,
    Split::Test,
    Split::AutoencoderTrain,
];

/// What the stage did.
pub struct OracleReport {
    pub setting: Setting,
    pub made: usize,
    pub kept: usize,
    pub objects: usize,
    pub seconds: f64,
    pub manifest: Option<PathBuf>,
}

/// The greedy table of one object.
///
/// What every candidate of every step shares is computed once per object:
/// the vision stage (image maps and first deformation, with vision) and the
/// ground truth's draws and k-d trees for the object's one sampling seed.
/// The CDs equal those of [`Predictor::meshes`] + [`object_chamfers`] digit
/// for digit (`tests/train_touch.rs` checks it).
///
/// [`object_chamfers`]: activetouch_recon::train::object_chamfers
pub fn greedy_table(
    model: &ReconModel,
    graph: &MeshGraph,
    config: &ReconConfig,
    object: &ObjectData,
    device: &Device,
) -> OracleTable {
    let objects = std::slice::from_ref(object);
    let predictor = Predictor::new(model, graph, config.setting, device);
    let maps = predictor.object_image_maps(object);
    let draws = TruthDraws::new(
        &object.ground_truth,
        config,
        object_chamfer_seed(config, object.id),
    );
    let truth = draws.index();
    let cd = |instances: &[Instance]| -> Vec<f64> {
        let values = predictor.object_vertices(object, maps.as_ref(), instances);
        truth.chamfers(&meshes_of(graph, objects, instances, &values))
    };
    greedy_table_with(object.id, config, cd)
}

/// The greedy search of [`greedy_table`] with `cd` the CDs of a set of
/// instances of object `object_id` (`Instance::object` 0): the CD with no
/// action, then 5 steps, each taking the unused action of the smallest CD.
pub fn greedy_table_with(
    object_id: u64,
    config: &ReconConfig,
    cd: impl Fn(&[Instance]) -> Vec<f64>,
) -> OracleTable {
    let initial = cd(&[Instance {
        object: 0,
        actions: Vec::new(),
    }])[0];
    let mut taken: Vec<usize> = Vec::new();
    let mut steps = Vec::with_capacity(BUDGET);
    for _ in 0..BUDGET {
        let candidates: Vec<usize> = (0..ACTIONS).filter(|a| !taken.contains(a)).collect();
        let instances: Vec<Instance> = candidates
            .iter()
            .map(|&a| Instance {
                object: 0,
                actions: taken.iter().copied().chain([a]).collect(),
            })
            .collect();
        let values = cd(&instances);
        let mut chamfer = vec![f64::NAN; ACTIONS];
        for (&a, &v) in candidates.iter().zip(&values) {
            chamfer[a] = v;
        }
        let chosen = best_action(&chamfer);
        taken.push(chosen);
        steps.push(OracleStep {
            chosen_action: chosen as u32,
            chamfer,
        });
    }
    OracleTable {
        object_id,
        setting: config.setting.name().into(),
        initial_chamfer: initial,
        steps,
    }
}

/// The action of the smallest CD (NaN entries are actions already taken;
/// ties go to the lower action).
pub fn best_action(chamfer: &[f64]) -> usize {
    chamfer
        .iter()
        .enumerate()
        .filter(|(_, v)| !v.is_nan())
        .min_by(|a, b| a.1.total_cmp(b.1))
        .map(|(a, _)| a)
        .expect("an unused action")
}

/// The CD after 0..=5 greedy actions of a table.
pub fn greedy_curve(table: &OracleTable) -> Vec<f64> {
    std::iter::once(table.initial_chamfer)
        .chain(
            table
                .steps
                .iter()
                .map(|s| s.chamfer[s.chosen_action as usize]),
        )
        .collect()
}

/// The analogue of the appendix's Table 2 from the stage alone: the CD
/// after 0..=5 greedy actions as % of the CD with none, the paper's measure
/// (the mean over a split's objects of each object's ratio).
pub fn greedy_percentages(dataset: &Dataset, setting: Setting, split: Split) -> Result<Vec<f64>> {
    let curves = greedy_curves(dataset, setting, split)?;
    Ok(activetouch_geometry::chamfer::mean_percent_of_initial(
        &curves,
    ))
}

/// Every greedy curve (CD after 0..=5 actions) of a split's objects.
pub fn greedy_curves(dataset: &Dataset, setting: Setting, split: Split) -> Result<Vec<Vec<f64>>> {
    dataset
        .split(split)?
        .iter()
        .map(|&id| Ok(greedy_curve(&dataset.oracle(setting.name(), id)?)))
        .collect()
}

/// Runs the stage for `dir` with the reconstruction model of run folder
/// `run`.
pub fn run(
    dir: &Path,
    run: &Path,
    selection: ShardSelection,
    chunk_bytes: u64,
    splits: &[Split],
    device: &Device,
) -> Result<OracleReport> {
    for split in splits {
        if !SPLITS.contains(split) {
            let known: Vec<&str> = SPLITS.iter().map(|s| s.name()).collect();
            anyhow::bail!(
                "oracle: split {:?} has no oracle table: one of {}",
                split.name(),
                known.join(", ")
            );
        }
    }
    let plan = Plan::load(dir)?;
    let dataset = Arc::new(Dataset::open(dir)?);
    let (config, model) = load_run(run, device)?;
    let setting = config.setting;
    let stage = Stage::oracle(setting.name()).expect("every setting has an oracle stage");
    let weights = run.join("best.safetensors");
    let (sha, _) = file_sha256(&weights)?;
    // The weights' bytes, not their path, name the model (a moved run
    // folder keeps its shards).
    let model_id = format!(
        "reconstruction model sha256 {sha}; CD of {} points, mean of {} samplings, seed {}, one seed per object; splits {}",
        config.eval_points,
        config.eval_samplings,
        config.seed,
        splits
            .iter()
            .map(|s| s.name())
            .collect::<Vec<_>>()
            .join(",")
    );
    let graph = config.graph();
    let mut labelled = BTreeSet::new();
    for split in splits {
        labelled.extend(dataset.split(*split)?.iter().copied());
    }
    let shards = crate::ModelShards {
        dir,
        plan: &plan,
        stage,
        selection,
        chunk_bytes,
        model_id,
    };
    let in_shard = |index: u64| {
        let (a, b) = plan.identity.shard_range(index);
        (a..b)
            .filter(|o| labelled.contains(o))
            .collect::<Vec<u64>>()
    };
    let total: u64 = shards
        .indices()
        .iter()
        .map(|&s| in_shard(s).len() as u64)
        .sum();
    let progress = Progress::new(&format!("oracle {}", setting.name()), "objects", total);
    let start = Instant::now();
    let mut objects = 0;
    let kept_objects = |index| in_shard(index).len() as u64;
    let done = shards.make(&progress, kept_objects, |index, file| {
        let ids = in_shard(index);
        // The shard's objects in parallel (each table is one object's
        // own computation, so the bytes do not depend on the thread
        // count): whole objects keep both cores busy where one
        // object's 45–50 candidates, cut into chunks of
        // INFERENCE_CHUNK, leave one idle part of the time.
        let tables: Vec<OracleTable> = ids
            .par_iter()
            .map(|&id| {
                let object =
                    load_object(&dataset, id, setting).with_context(|| format!("object {id}"))?;
                let table = greedy_table(&model, &graph, &config, &object, device);
                crate::refuse_non_finite(&table.candidate_chamfers(), &weights, || {
                    format!("the oracle table of object {id}")
                })?;
                progress.inc(1);
                Ok(table)
            })
            .collect::<Result<_>>()?;
        for (&id, table) in ids.iter().zip(&tables) {
            file.write(topic::ORACLE, object_time_ns(id), table)?;
            objects += 1;
        }
        Ok(())
    })?;
    Ok(OracleReport {
        setting,
        made: done.made,
        kept: done.kept,
        objects,
        seconds: start.elapsed().as_secs_f64(),
        manifest: done.manifest,
    })
}
