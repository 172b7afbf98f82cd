//! The shard bookkeeping every stage of `gen-dataset` shares: the plan a
//! dataset folder is made for, which shards a worker makes, whether a shard
//! is complete, writing a shard and its sidecar atomically, and merging the
//! sidecars into the manifest.
//!
//! - Resumable: a shard is written to a temporary file, synced and renamed,
//!   then its sidecar (counts, SHA-256) is written the same way. A rerun
//!   skips a shard whose file matches its sidecar's hash and recipe, and
//!   redoes anything else.
//! - Distributable: shard `i` of every stage covers the same objects, so a
//!   worker that makes shards `{i : i mod N = I}` (`--shard-index I
//!   --num-shards N`) needs no coordinator; `gen-dataset manifest` merges.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::McapFile;
use crate::layout::{Stage, shard_file, sidecar_file};
use crate::manifest::{
    DatasetIdentity, Manifest, Published, ShardEntry, SkippedObject, file_sha256, load_sidecar,
    publish_once, remove_stale_tmp_files, write_atomically,
};
use activetouch_config::protocol::Split;
use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

/// The dataset's fixed facts, written first (`DIR/plan.json`) by every
/// worker with the same bytes: what `gen-dataset manifest` merges against.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Plan {
    #[serde(flatten)]
    pub identity: DatasetIdentity,
    /// Split of every object id.
    pub splits: Vec<String>,
    /// The format version of the dataset's shards (`datasets/FORMAT.md`);
    /// plans of version 1 did not say.
    #[serde(default = "format_version_1")]
    pub format_version: u32,
}

fn format_version_1() -> u32 {
    1
}

impl Plan {
    pub fn load(dir: &Path) -> Result<Plan> {
        let path = dir.join("plan.json");
        let text = std::fs::read_to_string(&path).with_context(|| {
            format!(
                "cannot read {} (is {} a dataset folder made by gen-dataset?)",
                path.display(),
                dir.display()
            )
        })?;
        serde_json::from_str(&text).with_context(|| format!("{}: not a valid plan", path.display()))
    }
}

/// Which shards this run makes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShardSelection {
    All,
    /// Shards `i` with `i mod count == index` (a Slurm array task or a
    /// Kubernetes indexed job).
    Worker {
        index: u64,
        count: u64,
    },
}

impl ShardSelection {
    pub fn includes(self, shard: u64) -> bool {
        match self {
            ShardSelection::All => true,
            ShardSelection::Worker { index, count } => shard % count == index,
        }
    }
}

/// Split name → sorted object ids (all five splits, empty or not),
/// leaving out `skipped` ids.
pub fn split_lists<S: AsRef<str>>(split: &[S], skipped: &[u64]) -> BTreeMap<String, Vec<u64>> {
    // Every split is listed, empty ones included.
    let mut lists: BTreeMap<String, Vec<u64>> = Split::ALL
        .iter()
        .map(|split| (split.name().to_string(), Vec::new()))
        .collect();
    for (id, name) in split.iter().enumerate() {
        if !skipped.contains(&(id as u64)) {
            lists
                .entry(name.as_ref().to_string())
                .or_default()
                .push(id as u64);
        }
    }
    lists
}

/// Creates `out` and its `plan.json` and `recipe.toml`, or checks that an
/// existing folder holds the same plan. Safe for any number of workers
/// started at once on one folder: each file is created once, atomically
/// (`publish_once`), and every other worker compares what it finds with
/// what it would have written.
pub fn prepare_folder(out: &Path, plan: &Plan) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let plan_path = out.join("plan.json");
    let text = serde_json::to_string_pretty(plan).expect("a plan serialises");
    if publish_once(&plan_path, text.as_bytes())? == Published::AlreadyThere {
        let existing = Plan::load(out)?;
        if existing.identity.recipe_hash != plan.identity.recipe_hash {
            bail!(
                "{} holds a dataset of recipe {:?} (hash {}); this recipe {:?} has hash {}: \
                 choose another --out, or remove the folder to start again",
                out.display(),
                existing.identity.recipe_name,
                existing.identity.recipe_hash,
                plan.identity.recipe_name,
                plan.identity.recipe_hash
            );
        }
        if existing.format_version != plan.format_version {
            bail!(
                "{}: a dataset of format version {} (made by another version of gen-dataset); \
                 this one writes version {}, and one folder holds one version: choose another \
                 --out (the older dataset stays readable)",
                out.display(),
                existing.format_version,
                plan.format_version
            );
        }
        if &existing != plan {
            bail!(
                "{}: the same recipe, but another plan (objects, shards or splits differ: made by \
                 another version of gen-dataset?); choose another --out",
                plan_path.display()
            );
        }
    }
    let recipe_path = out.join("recipe.toml");
    if publish_once(&recipe_path, plan.identity.recipe.as_bytes())? == Published::AlreadyThere {
        let existing = std::fs::read_to_string(&recipe_path)
            .with_context(|| format!("cannot read {}", recipe_path.display()))?;
        if existing != plan.identity.recipe {
            bail!(
                "{}: differs from the plan's recipe (edited by hand?); restore it or choose another --out",
                recipe_path.display()
            );
        }
    }
    Ok(())
}

pub enum Completeness {
    Complete,
    Partial,
    Absent,
    /// Whole and of this recipe, but made by another model: kept until
    /// the new model's shard replaces it (a model that fails, or is
    /// refused, loses nothing).
    OtherModel,
}

/// Whether shard `index` of `stage` is complete: its sidecar names this
/// recipe and the file's size and SHA-256 match it. Anything else (a
/// temporary file, a file without sidecar, a mismatch) is removed.
pub fn check_complete(
    out: &Path,
    stage: Stage,
    index: u64,
    recipe_hash: &str,
) -> Result<Completeness> {
    check_complete_with(out, stage, index, recipe_hash, None)
}

/// As [`check_complete`], also requiring the sidecar's `model` when given;
/// a whole shard of another model is left in place
/// ([`Completeness::OtherModel`]).
pub fn check_complete_with(
    out: &Path,
    stage: Stage,
    index: u64,
    recipe_hash: &str,
    model: Option<&str>,
) -> Result<Completeness> {
    let file = out.join(shard_file(stage, index));
    let sidecar = out.join(sidecar_file(stage, index));
    let tmp = file.with_extension("mcap.tmp");
    let mut partial = false;
    if tmp.exists() {
        partial = true;
        std::fs::remove_file(&tmp).with_context(|| format!("cannot remove {}", tmp.display()))?;
    }
    if sidecar.exists() && file.exists() {
        if let Ok(entry) = load_sidecar(&sidecar)
            && entry.recipe_hash == recipe_hash
            && file_sha256(&file)? == (entry.sha256.clone(), entry.bytes)
        {
            return Ok(if model.is_none() || entry.model.as_deref() == model {
                Completeness::Complete
            } else {
                Completeness::OtherModel
            });
        }
        partial = true;
    } else if sidecar.exists() || file.exists() {
        partial = true;
    }
    for p in [&file, &sidecar] {
        if p.exists() {
            std::fs::remove_file(p).with_context(|| format!("cannot remove {}", p.display()))?;
        }
    }
    Ok(if partial {
        Completeness::Partial
    } else {
        Completeness::Absent
    })
}

/// Where a shard is written and what its entry records besides counts.
pub struct ShardTarget<'a> {
    pub out: &'a Path,
    pub plan: &'a Plan,
    pub stage: Stage,
    pub index: u64,
    pub chunk_bytes: u64,
    pub renderer: Option<String>,
    pub model: Option<String>,
}

/// Shards this process has started writing (for [`pause_point`]).
static SHARDS_STARTED: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// A test hook: with `ACTIVETOUCH_PAUSE_AT=writing:K` the process stops
/// while its K-th shard is half written (its temporary file open), with
/// `ACTIVETOUCH_PAUSE_AT=written:K` right after the K-th shard and its
/// sidecar are complete. It prints `activetouch: paused at …` on stderr
/// and sleeps until killed, so a test can SIGKILL the generator at a point
/// it chooses rather than after a delay (which depends on the machine).
fn pause_point(kind: &str, shard: u64) {
    let Ok(at) = std::env::var("ACTIVETOUCH_PAUSE_AT") else {
        return;
    };
    if at == format!("{kind}:{shard}") {
        eprintln!("activetouch: paused at {at}");
        loop {
            std::thread::sleep(Duration::from_secs(3600));
        }
    }
}

/// Writes a shard: `write` fills the file (returning the objects it
/// skipped); then it is finished, hashed and its sidecar written. On an
/// error nothing of the shard is left (the temporary file is removed).
pub fn write_shard_file(
    target: ShardTarget,
    write: impl FnOnce(&mut McapFile) -> Result<Vec<SkippedObject>>,
) -> Result<ShardEntry> {
    let (stage, index) = (target.stage, target.index);
    let rel = shard_file(stage, index);
    let path = target.out.join(&rel);
    let started = SHARDS_STARTED.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
    let mut file = McapFile::create_with_chunk_size(&path, target.chunk_bytes)?;
    let skipped = write(&mut file)?;
    pause_point("writing", started);
    let messages = file.counts().clone();
    file.finish()?;
    let (sha256, bytes) = file_sha256(&path)?;
    let (first_object, end_object) = target.plan.identity.shard_range(index);
    let entry = ShardEntry {
        stage: stage.name().into(),
        index,
        file: rel,
        first_object,
        end_object,
        messages,
        bytes,
        sha256,
        recipe_hash: target.plan.identity.recipe_hash.clone(),
        renderer: target.renderer,
        model: target.model,
        skipped,
    };
    let text = serde_json::to_string_pretty(&entry).expect("an entry serialises");
    write_atomically(
        &target.out.join(sidecar_file(stage, index)),
        text.as_bytes(),
    )?;
    pause_point("written", started);
    Ok(entry)
}

/// What [`merge_manifest`] does with a stage that has some of its shards
/// but not all.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IncompleteStages {
    /// Fail, listing the missing shards (`gen-dataset manifest`: the user
    /// says every worker is done).
    Refuse,
    /// Leave the stage out of the manifest with a note on stderr: a stage
    /// that finished its own shards merges what is complete, so a later
    /// stage interrupted half way (or still running on other workers) does
    /// not stop an earlier one. The stage joins the manifest when it
    /// finishes.
    LeaveOut,
}

/// Merges the sidecars of `dir` into `manifest.json`. A stage with some of
/// its shards but not all is refused (the missing shards are listed) or
/// left out, as `incomplete` says.
pub fn merge_manifest(dir: &Path, incomplete: IncompleteStages) -> Result<PathBuf> {
    let plan = Plan::load(dir)?;
    let mut stages: BTreeMap<String, Vec<ShardEntry>> = BTreeMap::new();
    let mut missing = Vec::new();
    for stage in Stage::ALL {
        let mut entries = Vec::new();
        let mut absent = Vec::new();
        for index in 0..plan.identity.num_shards {
            let sidecar = dir.join(sidecar_file(stage, index));
            if sidecar.exists() {
                let entry = load_sidecar(&sidecar)?;
                if entry.recipe_hash != plan.identity.recipe_hash {
                    bail!(
                        "{}: made from recipe hash {}, the dataset's is {}",
                        sidecar.display(),
                        entry.recipe_hash,
                        plan.identity.recipe_hash
                    );
                }
                entries.push(entry);
            } else {
                absent.push(index);
            }
        }
        if entries.is_empty() {
            continue;
        }
        if !absent.is_empty() {
            missing.push(format!("{}: shards {absent:?}", stage.name()));
            if incomplete == IncompleteStages::LeaveOut {
                continue;
            }
        }
        stages.insert(stage.name().into(), entries);
    }
    if !missing.is_empty() && incomplete == IncompleteStages::LeaveOut {
        eprintln!(
            "manifest: left out, not every shard made yet: {}; each joins the manifest when its stage finishes",
            missing.join("; ")
        );
    } else if !missing.is_empty() {
        bail!(
            "{}: not every shard is made yet ({}); rerun the missing workers, then `gen-dataset manifest`",
            dir.display(),
            missing.join("; ")
        );
    }
    // An object skipped by any stage (objects: no mesh; grasps: no
    // grasps) is in no split; the first stage's reason is kept.
    let mut first_reason: BTreeMap<u64, SkippedObject> = BTreeMap::new();
    for stage in Stage::ALL {
        for entry in stages.get(stage.name()).into_iter().flatten() {
            for s in &entry.skipped {
                first_reason.entry(s.id).or_insert_with(|| s.clone());
            }
        }
    }
    let skipped: Vec<SkippedObject> = first_reason.into_values().collect();
    let skipped_ids: Vec<u64> = skipped.iter().map(|s| s.id).collect();
    if stages.contains_key(Stage::Objects.name())
        && skipped_ids.len() as u64 == plan.identity.objects
    {
        let reasons: Vec<String> = skipped
            .iter()
            .take(3)
            .map(|s| format!("object {}: {}", s.id, s.reason))
            .collect();
        bail!(
            "{}: no usable object: all {} were skipped ({}{}); fix the meshes or the recipe",
            dir.display(),
            plan.identity.objects,
            reasons.join("; "),
            if skipped.len() > 3 { "; …" } else { "" }
        );
    }
    // Every worker is done: temporary files of killed ones can go (not
    // while a stage left out may still have workers writing).
    if missing.is_empty() {
        remove_stale_tmp_files(dir)?;
    }
    let mut manifest = Manifest::new(
        plan.format_version,
        plan.identity.clone(),
        split_lists(&plan.splits, &skipped_ids),
    );
    manifest.skipped = skipped;
    for entry in stages.into_values().flatten() {
        manifest.add_shard(entry);
    }
    Ok(manifest.save(dir)?)
}

/// The manifest merged after a run that made every shard
/// ([`ShardSelection::All`]), leaving out stages still incomplete; a
/// worker's run (one of several) leaves merging to `gen-dataset manifest`.
pub fn merge_after_run(dir: &Path, selection: ShardSelection) -> Result<Option<PathBuf>> {
    if selection == ShardSelection::All {
        Ok(Some(merge_manifest(dir, IncompleteStages::LeaveOut)?))
    } else {
        Ok(None)
    }
}
