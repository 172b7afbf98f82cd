//! `gen-dataset`'s first three stages as sharded MCAP files: objects
//! (metadata, mesh, ground-truth cloud), vision (image and camera) and
//! grasps (outcome table, sensor poses, touch depth codes).
//!
//! - Distributable: shard `i` of every stage covers the same objects, so a
//!   worker that makes shards `{i : i mod N = I}` (`--shard-index I
//!   --num-shards N`) needs no coordinator; `gen-dataset manifest` merges.
//! - Deterministic: every object's data depends only on the recipe and the
//!   object's id; objects are computed in parallel and written in id order;
//!   zstd runs single-threaded. Same recipe → same bytes, whatever the thread
//!   count or worker split (for one depth renderer: wgpu and ray casting
//!   differ by micrometres).
//! - Resumable: each shard is written, checked and merged as
//!   `activetouch_shards::shard_files` does it for every stage.
//! - Each stage reads only earlier stages' shards: vision and grasps read
//!   the meshes from the objects shard.
//!
//! This module is the orchestrator; each stage's producer is a module of
//! its own (`objects`, `vision`, `grasps`).

mod grasps;
mod objects;
mod vision;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use activetouch_objects::ObjectCatalog;
use activetouch_rendering::renderer::DepthRenderer;
use activetouch_shards::McapFile;
use activetouch_shards::layout::{FORMAT_VERSION, Stage, shard_count};
use activetouch_shards::manifest::{DatasetIdentity, ShardEntry, SkippedObject};
use activetouch_simulation::hand::HandModel;
use anyhow::{Context, Result, bail};
use rayon::prelude::*;

use crate::recipe::LoadedRecipe;
use crate::splits::assign_splits;
use activetouch_shards::progress::Progress;
use activetouch_shards::shard_files::{
    Completeness, Plan, ShardSelection, ShardTarget, check_complete, merge_after_run,
    prepare_folder, write_shard_file,
};
pub use grasps::grasp_object;

/// What to generate, where.
#[derive(Debug, Clone)]
pub struct GenerateOptions {
    pub out: PathBuf,
    pub stages: Vec<Stage>,
    pub selection: ShardSelection,
    pub allow_gpu: bool,
    /// Show progress (bar on a terminal, log lines otherwise).
    pub progress: bool,
}

impl GenerateOptions {
    /// Every stage of the recipe, every shard, into `out`: the GPU renderer
    /// if there is one, no progress display (tests, benches).
    pub fn everything(out: PathBuf) -> Self {
        GenerateOptions {
            out,
            stages: Stage::RECIPE.to_vec(),
            selection: ShardSelection::All,
            allow_gpu: true,
            progress: false,
        }
    }
}

/// What a run did.
#[derive(Debug)]
pub struct GenerateReport {
    pub made: Vec<ShardEntry>,
    /// Shards found complete (hash checked) and kept.
    pub kept: usize,
    /// Shards found partial or stale and made again.
    pub redone: usize,
    pub manifest: Option<PathBuf>,
    pub renderer: Option<String>,
    pub elapsed: Duration,
    pub objects: u64,
}

/// Everything a shard job needs.
pub(super) struct Job<'a> {
    recipe: &'a LoadedRecipe,
    catalog: ObjectCatalog,
    plan: Plan,
    out: PathBuf,
    renderer: Option<(DepthRenderer, String)>,
    hand: Option<HandModel>,
    progress: Progress,
}

/// Runs the selected stages for the selected shards of `recipe`.
pub fn generate(recipe: &LoadedRecipe, options: &GenerateOptions) -> Result<GenerateReport> {
    let start = Instant::now();
    let r = &recipe.recipe;
    let catalog = ObjectCatalog::new(&r.objects, r.seed, recipe.dir())
        .with_context(|| format!("recipe {}", recipe.path.display()))?;
    if let Some(warning) = catalog.shortfall() {
        eprintln!(
            "gen-dataset: warning: recipe {}: {warning}",
            recipe.path.display()
        );
    }
    let objects = catalog.len() as u64;
    let sizes = r.split_sizes(objects);
    if sizes.total() != objects {
        bail!(
            "recipe {}: [splits] add up to {} objects but the source has {objects}",
            recipe.path.display(),
            sizes.total()
        );
    }
    let per_shard = r.shards.objects_per_shard;
    let plan = Plan {
        identity: DatasetIdentity {
            recipe_name: r.name.clone(),
            recipe_hash: recipe.hash.clone(),
            recipe: r.to_toml(),
            seed: r.seed,
            objects,
            objects_per_shard: per_shard,
            num_shards: shard_count(objects, per_shard),
        },
        splits: assign_splits(r.seed, objects, &sizes)
            .into_iter()
            .map(String::from)
            .collect(),
        format_version: FORMAT_VERSION,
    };
    prepare_folder(&options.out, &plan)?;

    let shards: Vec<u64> = (0..plan.identity.num_shards)
        .filter(|&s| options.selection.includes(s))
        .collect();
    let needs_renderer = options
        .stages
        .iter()
        .any(|s| matches!(s, Stage::Vision | Stage::Grasps));
    let renderer = needs_renderer.then(|| {
        let d = DepthRenderer::new(options.allow_gpu);
        let name = match &d {
            DepthRenderer::Gpu(g) => format!("wgpu: {}", g.adapter),
            DepthRenderer::RayCast => "cpu raster".to_string(),
        };
        (d, name)
    });
    let hand = if options.stages.contains(&Stage::Grasps) {
        Some(r.hand.load(recipe.dir())?)
    } else {
        None
    };
    let work: u64 = shards
        .iter()
        .map(|&s| {
            let (a, b) = plan.identity.shard_range(s);
            b - a
        })
        .sum::<u64>()
        * options.stages.len() as u64;
    let progress = if options.progress {
        Progress::new("generate", "object-stages", work)
    } else {
        Progress::silent(work)
    };
    let ctx = Job {
        recipe,
        catalog,
        plan,
        out: options.out.clone(),
        renderer,
        hand,
        progress,
    };
    let (mut made, mut kept, mut redone) = (Vec::new(), 0, 0);
    for &shard in &shards {
        for &stage in Stage::ALL.iter().filter(|s| options.stages.contains(s)) {
            let (a, b) = ctx.plan.identity.shard_range(shard);
            match check_complete(&ctx.out, stage, shard, &ctx.plan.identity.recipe_hash)? {
                Completeness::Complete => {
                    kept += 1;
                    ctx.progress.inc(b - a);
                    continue;
                }
                Completeness::Partial | Completeness::OtherModel => redone += 1,
                Completeness::Absent => {}
            }
            let entry = match stage {
                Stage::Objects => objects::make_objects_shard(&ctx, shard)?,
                Stage::Vision => vision::make_vision_shard(&ctx, shard)?,
                Stage::Grasps => grasps::make_grasps_shard(&ctx, shard)?,
                Stage::TouchCharts => bail!("touch charts are made by `gen-dataset touch-charts`"),
                Stage::OracleTP | Stage::OracleTG | Stage::OracleVtP | Stage::OracleVtG => {
                    bail!("oracle tables are made by `gen-dataset oracle`")
                }
            };
            made.push(entry);
        }
    }
    ctx.progress.finish();
    let manifest = merge_after_run(&ctx.out, options.selection)?;
    Ok(GenerateReport {
        made,
        kept,
        redone,
        manifest,
        renderer: ctx.renderer.map(|(_, n)| n),
        elapsed: start.elapsed(),
        objects,
    })
}

/// [`write_shard_file`] for a stage made from the recipe.
pub(super) fn write_shard(
    ctx: &Job,
    stage: Stage,
    index: u64,
    renderer: Option<String>,
    write: impl FnOnce(&mut McapFile) -> Result<Vec<SkippedObject>>,
) -> Result<ShardEntry> {
    write_shard_file(
        ShardTarget {
            out: &ctx.out,
            plan: &ctx.plan,
            stage,
            index,
            chunk_bytes: ctx.recipe.recipe.shards.chunk_bytes,
            renderer,
            model: None,
        },
        write,
    )
}

/// Objects `[a, b)` in batches of the thread count: computed in parallel,
/// handed to `write` in id order, so memory stays bounded.
pub(super) fn in_batches<T: Send>(
    a: u64,
    b: u64,
    compute: impl Fn(u64) -> Result<T> + Sync,
    mut write: impl FnMut(u64, T) -> Result<()>,
) -> Result<()> {
    let batch = rayon::current_num_threads().max(1) as u64;
    let mut at = a;
    while at < b {
        let end = (at + batch).min(b);
        let results: Vec<Result<T>> = (at..end).into_par_iter().map(&compute).collect();
        for (id, result) in (at..end).zip(results) {
            write(id, result?)?;
        }
        at = end;
    }
    Ok(())
}
