//! The stages of `gen-dataset` that run a trained model over the base
//! stages' shards, each writing shards of its own with the same bookkeeping
//! (`activetouch_shards::shard_files`):
//!
//! - [`touch_charts`]: the touch CNN's predicted chart of every touch;
//! - [`oracle`]: the greedy oracle's labels (the best next action at each
//!   step, by the reconstruction model's Chamfer distance).
//!
//! They live above the models so that the data side (`activetouch-dataset`,
//! `activetouch-shards`) compiles no deep-learning framework.

pub mod oracle;
pub mod touch_charts;

use std::path::{Path, PathBuf};

use activetouch_shards::McapFile;
use activetouch_shards::layout::Stage;
use activetouch_shards::progress::Progress;
use activetouch_shards::shard_files::{
    Completeness, Plan, ShardSelection, ShardTarget, check_complete_with, merge_after_run,
    write_shard_file,
};
use anyhow::Result;

/// Refuses derived data (`values`, of `what()`) with a value that is not
/// finite, naming the model file that made it: nothing of it is written.
/// (A model's weights are checked when loaded; this catches a model whose
/// finite weights still overflow.)
pub(crate) fn refuse_non_finite<T: Copy + Into<f64>>(
    values: &[T],
    model: &Path,
    what: impl Fn() -> String,
) -> Result<()> {
    let bad = values.iter().filter(|&&v| !v.into().is_finite()).count();
    if bad > 0 {
        anyhow::bail!(
            "{}: {bad} of the {} values of {} are not finite (NaN or infinite): the model is \
             damaged or diverged; nothing of the shard was written",
            model.display(),
            values.len(),
            what()
        );
    }
    Ok(())
}

/// The shards a model stage makes: this worker's shards of `stage` in the
/// dataset `dir`, each tagged with the model that made it (a shard made
/// with another model is made again).
pub(crate) struct ModelShards<'a> {
    pub dir: &'a Path,
    pub plan: &'a Plan,
    pub stage: Stage,
    pub selection: ShardSelection,
    pub chunk_bytes: u64,
    pub model_id: String,
}

/// What [`ModelShards::make`] did.
pub(crate) struct ShardsMade {
    pub made: usize,
    pub kept: usize,
    /// The merged manifest (when this process made every shard).
    pub manifest: Option<PathBuf>,
}

impl ModelShards<'_> {
    /// This worker's shard indices.
    pub fn indices(&self) -> Vec<u64> {
        (0..self.plan.identity.num_shards)
            .filter(|&s| self.selection.includes(s))
            .collect()
    }

    /// Writes every shard not already complete with this model through
    /// `write(index, file)`; a kept shard advances `progress` by
    /// `kept_objects(index)`. Then the progress finished and the manifest
    /// merged.
    pub fn make(
        &self,
        progress: &Progress,
        kept_objects: impl Fn(u64) -> u64,
        mut write: impl FnMut(u64, &mut McapFile) -> Result<()>,
    ) -> Result<ShardsMade> {
        let (mut made, mut kept) = (0, 0);
        for index in self.indices() {
            let complete = check_complete_with(
                self.dir,
                self.stage,
                index,
                &self.plan.identity.recipe_hash,
                Some(&self.model_id),
            )?;
            if let Completeness::Complete = complete {
                kept += 1;
                progress.inc(kept_objects(index));
                continue;
            }
            let target = ShardTarget {
                out: self.dir,
                plan: self.plan,
                stage: self.stage,
                index,
                chunk_bytes: self.chunk_bytes,
                renderer: None,
                model: Some(self.model_id.clone()),
            };
            write_shard_file(target, |file| {
                write(index, file)?;
                Ok(Vec::new())
            })?;
            made += 1;
        }
        progress.finish();
        Ok(ShardsMade {
            made,
            kept,
            manifest: merge_after_run(self.dir, self.selection)?,
        })
    }
}
