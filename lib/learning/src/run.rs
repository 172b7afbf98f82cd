//! A training run's folder, shared by every trainer:
//!
//! ```text
//! RUN/config.toml          the configuration used
//! RUN/metrics.jsonl        one JSON object per epoch (losses, timings, learning rate)
//! RUN/curves.png           the loss curves (written at the end, and at every epoch)
//! RUN/best.safetensors     weights of the best epoch by validation loss (+ best.json)
//! RUN/checkpoint/          the last epoch: model.bpk (burnpack: keeps parameter ids),
//!                          optimizer.bin, state.json
//! ```
//!
//! Checkpoints are written to `checkpoint.tmp/` and renamed, so a run killed
//! at any point resumes from its last complete epoch.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

/// One epoch's line in `metrics.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochMetrics {
    pub epoch: u64,
    pub train_loss: f64,
    pub validation_loss: f64,
    pub best_validation_loss: f64,
    pub learning_rate: f64,
    pub batch_size: usize,
    pub train_examples: usize,
    pub seconds: f64,
    pub examples_per_second: f64,
}

/// Where training stands after an epoch (`checkpoint/state.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    /// Epochs finished (the next epoch's index).
    pub epochs_done: u64,
    pub best_validation_loss: f64,
    pub best_epoch: u64,
    pub epochs_since_best: u64,
}

/// A run folder.
pub struct RunFolder {
    pub dir: PathBuf,
}

impl RunFolder {
    /// Opens `dir` for a run with `config` (TOML text). A fresh folder is
    /// created; an existing one must hold the same configuration and is
    /// resumed only when `resume` is set.
    pub fn open(dir: &Path, config: &str, resume: bool) -> Result<(RunFolder, Option<TrainState>)> {
        let run = RunFolder {
            dir: dir.to_path_buf(),
        };
        let config_path = dir.join("config.toml");
        if config_path.exists() {
            let existing = std::fs::read_to_string(&config_path)
                .with_context(|| format!("cannot read {}", config_path.display()))?;
            if existing != config {
                bail!(
                    "{} holds a run with another configuration; use another --out (or the same config)",
                    dir.display()
                );
            }
            if !resume {
                bail!(
                    "{} already holds a run; pass --resume to continue it, or use another --out",
                    dir.display()
                );
            }
            // A kill between the two renames of `checkpoint` leaves the
            // previous checkpoint as `checkpoint.old`: take it back.
            let (current, old) = (dir.join("checkpoint"), dir.join("checkpoint.old"));
            if !current.exists() && old.exists() {
                std::fs::rename(&old, &current)
                    .with_context(|| format!("cannot move {}", old.display()))?;
            }
            let state_path = dir.join("checkpoint").join("state.json");
            if !state_path.exists() {
                return Ok((run, None));
            }
            let state: TrainState = serde_json::from_str(
                &std::fs::read_to_string(&state_path)
                    .with_context(|| format!("cannot read {}", state_path.display()))?,
            )
            .with_context(|| format!("{}: not a valid training state", state_path.display()))?;
            // Metrics of epochs after the checkpoint (a kill between the two
            // writes) are dropped so the log matches the state.
            let metrics = run.metrics()?;
            let kept: Vec<_> = metrics
                .into_iter()
                .filter(|m| m.epoch < state.epochs_done)
                .collect();
            run.write_metrics(&kept)?;
            return Ok((run, Some(state)));
        }
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        std::fs::write(&config_path, config)
            .with_context(|| format!("cannot write {}", config_path.display()))?;
        Ok((run, None))
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// Every epoch logged so far.
    pub fn metrics(&self) -> Result<Vec<EpochMetrics>> {
        let path = self.path("metrics.jsonl");
        if !path.exists() {
            return Ok(Vec::new());
        }
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        text.lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
            .map(|(i, l)| {
                serde_json::from_str(l).with_context(|| {
                    format!("{}: line {}: not a metrics record", path.display(), i + 1)
                })
            })
            .collect()
    }

    fn write_metrics(&self, metrics: &[EpochMetrics]) -> Result<()> {
        let mut text = String::new();
        for m in metrics {
            text.push_str(&serde_json::to_string(m)?);
            text.push('\n');
        }
        let path = self.path("metrics.jsonl");
        std::fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))
    }

    /// Appends one epoch to `metrics.jsonl`.
    pub fn log(&self, m: &EpochMetrics) -> Result<()> {
        use std::io::Write;
        let path = self.path("metrics.jsonl");
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .with_context(|| format!("cannot open {}", path.display()))?;
        writeln!(f, "{}", serde_json::to_string(m)?)
            .with_context(|| format!("cannot write {}", path.display()))
    }

    /// Writes the checkpoint of an epoch: `write` fills a temporary folder,
    /// which then replaces `checkpoint/`.
    pub fn checkpoint(
        &self,
        state: &TrainState,
        write: impl FnOnce(&Path) -> Result<()>,
    ) -> Result<()> {
        let tmp = self.path("checkpoint.tmp");
        let dest = self.path("checkpoint");
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp)
                .with_context(|| format!("cannot remove {}", tmp.display()))?;
        }
        std::fs::create_dir_all(&tmp)
            .with_context(|| format!("cannot create {}", tmp.display()))?;
        write(&tmp)?;
        std::fs::write(tmp.join("state.json"), serde_json::to_string_pretty(state)?)
            .with_context(|| format!("cannot write {}", tmp.join("state.json").display()))?;
        let old = self.path("checkpoint.old");
        if dest.exists() {
            if old.exists() {
                std::fs::remove_dir_all(&old)?;
            }
            std::fs::rename(&dest, &old)
                .with_context(|| format!("cannot move {}", dest.display()))?;
        }
        std::fs::rename(&tmp, &dest).with_context(|| format!("cannot move {}", tmp.display()))?;
        if old.exists() {
            std::fs::remove_dir_all(&old)?;
        }
        Ok(())
    }
}
