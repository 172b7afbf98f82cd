//! A training run's folder, shared by every trainer:
//!
//! ```text
//! RUN/config.toml          the configuration used
//! RUN/metrics.jsonl        one JSON object per epoch (losses, timings, learning rate)
//! RUN/curves.png           the loss curves (written at the end, and at every epoch)
//! RUN/best.safetensors     weights of the best epoch by validation loss (+ best.json)
//! RUN/checkpoint/          the last epoch: model.bpk (burnpack: keeps parameter ids),
//!                          optimizer.bin, state.json (the SHA-256 of each file)
//! RUN/lock                 the PID of the process training in the folder (one at a time)
//! RUN/report.json          what the run found (written last: a run without it is unfinished)
//! ```
//!
//! Every file is written beside itself, flushed to the disk and renamed
//! into place ([`durable`]); checkpoints are written to `checkpoint.tmp/`,
//! flushed, and renamed, after the epoch's metrics line. So a run killed at
//! any instant resumes from its last complete epoch and ends with the same
//! bytes as a run never killed (the fault-injection test kills it at every
//! [`interrupt::crash_point`]). Weights files record the SHA-256 of their
//! tensors and are checked, with their values' finiteness, when loaded.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use burn::store::ModuleSnapshot;
use serde::{Deserialize, Serialize};

mod weights;
pub use weights::*;

mod configs;
pub use configs::*;

mod grid;
pub use grid::*;

mod finite;
pub use finite::*;

mod heartbeat;
pub use heartbeat::*;

pub mod durable;
pub mod interrupt;

mod lock;
pub use lock::*;

/// One epoch's line in `metrics.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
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
    /// Seconds of the epoch's training pass spent waiting for its next
    /// batch: the data loading the previous step did not hide (all of the
    /// first batch's). 0 in runs logged before it was measured.
    #[serde(default)]
    pub data_wait_seconds: f64,
}

/// Where training stands after an epoch (`checkpoint/state.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct TrainState {
    /// Epochs finished (the next epoch's index).
    pub epochs_done: u64,
    pub best_validation_loss: f64,
    pub best_epoch: u64,
    pub epochs_since_best: u64,
    /// Optimiser steps taken (0 in checkpoints written before it was
    /// kept: a warm-up then starts again on resume).
    #[serde(default)]
    pub steps_done: u64,
}

/// A run folder, locked for this process while it is open.
pub struct RunFolder {
    pub dir: PathBuf,
    /// The folder's lock ([`RunLock`]), held while the folder is open.
    _lock: RunLock,
}

impl RunFolder {
    /// Opens `dir` for a run with `config` (TOML text), taking its lock
    /// ([`RunLock`]: one process per run folder). A fresh folder is
    /// created; an existing one must hold the same configuration and is
    /// resumed only when `resume` is set. A folder that holds files but no
    /// run, or that lies inside a dataset, is refused; `resume` on a folder
    /// with no run yet starts one, with a note.
    pub fn open(dir: &Path, config: &str, resume: bool) -> Result<(RunFolder, Option<TrainState>)> {
        let run = RunFolder::locked(dir)?;
        let config_path = dir.join("config.toml");
        if config_path.exists() {
            let existing = std::fs::read_to_string(&config_path)
                .with_context(|| format!("cannot read {}", config_path.display()))?;
            if existing != config {
                bail!(
                    "{} holds a run with another configuration ({}); use another --out (or the \
                     same config)",
                    dir.display(),
                    config_differences(&existing, config)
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
                durable::rename(&old, &current)?;
            }
            let state_path = dir.join("checkpoint").join("state.json");
            if !state_path.exists() {
                run.truncate_metrics(0)?;
                return Ok((run, None));
            }
            let state = read_checkpoint_state(&dir.join("checkpoint"))?;
            // Metrics of epochs after the checkpoint (a kill between the two
            // writes) are dropped so the log matches the state; the lines
            // kept are kept byte for byte.
            run.truncate_metrics(state.epochs_done)?;
            return Ok((run, Some(state)));
        }
        if resume {
            eprintln!(
                "note: {} holds no run yet (--resume): starting a fresh one",
                dir.display()
            );
        }
        durable::write_file(&config_path, config.as_bytes())?;
        Ok((run, None))
    }

    /// Opens `dir` for a run that is cheap and made again whole each time
    /// (an untrained policy's): no checkpoint and no resume, but the same
    /// lock and checks as [`Self::open`]; `config` replaces the folder's
    /// `config.toml`.
    pub fn rewrite(dir: &Path, config: &str) -> Result<RunFolder> {
        let run = RunFolder::locked(dir)?;
        durable::write_file(&dir.join("config.toml"), config.as_bytes())?;
        Ok(run)
    }

    /// `dir` created and locked, after the checks every run folder gets:
    /// not inside a dataset, and not a folder of other files.
    fn locked(dir: &Path) -> Result<RunFolder> {
        refuse_inside_dataset(dir)?;
        if !dir.join("config.toml").exists() && dir.is_dir() {
            let others = foreign_entries(dir)?;
            if !others.is_empty() {
                bail!(
                    "{} is not empty and holds no run (no config.toml; it has {}): give --out \
                     a new or empty folder",
                    dir.display(),
                    others.join(", ")
                );
            }
        }
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let lock = RunLock::take(dir, &|line| eprintln!("{line}"))?;
        // Temporaries of a writer killed before its rename (ours, and
        // burn's `NAME.PID-N.tmp`): never read.
        for entry in
            std::fs::read_dir(dir).with_context(|| format!("cannot read {}", dir.display()))?
        {
            let path = entry
                .with_context(|| format!("cannot read {}", dir.display()))?
                .path();
            if path.is_file() && durable::is_temporary(&path) {
                std::fs::remove_file(&path)
                    .with_context(|| format!("cannot remove {}", path.display()))?;
            }
        }
        Ok(RunFolder {
            dir: dir.to_path_buf(),
            _lock: lock,
        })
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// Writes what the run found, `report.json` (pretty JSON), whole or
    /// not at all.
    pub fn write_report(&self, report: &impl Serialize) -> Result<()> {
        interrupt::crash_point("report");
        durable::write_file(
            &self.path("report.json"),
            serde_json::to_string_pretty(report)?.as_bytes(),
        )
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

    /// Keeps the lines of `metrics.jsonl` of epochs before `epochs_done`,
    /// unchanged. A trainer whose checkpoint says `epochs_done` epochs must
    /// have logged each of them (a state edited by hand, or one from
    /// another run, is refused). A last line cut short (a kill while it was
    /// written, so of an epoch the checkpoint does not hold) is dropped.
    fn truncate_metrics(&self, epochs_done: u64) -> Result<()> {
        let path = self.path("metrics.jsonl");
        if !path.exists() {
            return Ok(());
        }
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let mut kept = String::new();
        let mut epochs = Vec::new();
        let lines: Vec<&str> = text.split_inclusive('\n').collect();
        for (i, line) in lines.iter().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let torn = i + 1 == lines.len() && !line.ends_with('\n');
            let m: EpochMetrics = match serde_json::from_str(line) {
                Ok(m) => m,
                Err(_) if torn => break,
                Err(e) => {
                    return Err(e).with_context(|| {
                        format!("{}: line {}: not a metrics record", path.display(), i + 1)
                    });
                }
            };
            if m.epoch < epochs_done {
                kept.push_str(line.trim_end_matches('\n'));
                kept.push('\n');
                epochs.push(m.epoch);
            }
        }
        if epochs != (0..epochs_done).collect::<Vec<_>>() {
            bail!(
                "{}: the checkpoint says {epochs_done} epochs are done, but {} logs epochs {}: \
                 the checkpoint and the log disagree (start the run again in another --out)",
                self.path("checkpoint").join("state.json").display(),
                path.display(),
                summarise(&epochs)
            );
        }
        if kept != text {
            durable::write_file(&path, kept.as_bytes())?;
        }
        Ok(())
    }

    /// Appends one epoch to `metrics.jsonl` (flushed to the disk).
    pub fn log(&self, m: &EpochMetrics) -> Result<()> {
        use std::io::Write;
        let path = self.path("metrics.jsonl");
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .with_context(|| format!("cannot open {}", path.display()))?;
        writeln!(f, "{}", serde_json::to_string(m)?)
            .and_then(|()| f.sync_all())
            .with_context(|| format!("cannot write {}", path.display()))
    }

    /// Writes the checkpoint of an epoch: `write` fills a temporary folder;
    /// its files and the folder are flushed to the disk, and only then
    /// does it replace `checkpoint/`. A kill at any instant leaves the old
    /// checkpoint or the new one (`checkpoint.old` is taken back on the
    /// next open); a signal waits for the write to finish.
    pub fn checkpoint(
        &self,
        state: &TrainState,
        write: impl FnOnce(&Path) -> Result<()>,
    ) -> Result<()> {
        let _writing = interrupt::writing_checkpoint();
        let tmp = self.path("checkpoint.tmp");
        let dest = self.path("checkpoint");
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp)
                .with_context(|| format!("cannot remove {}", tmp.display()))?;
        }
        std::fs::create_dir_all(&tmp)
            .with_context(|| format!("cannot create {}", tmp.display()))?;
        write(&tmp)?;
        interrupt::crash_point("checkpoint-files");
        let record = CheckpointRecord::new(state.clone(), &tmp)?;
        std::fs::write(
            tmp.join("state.json"),
            serde_json::to_string_pretty(&record)?,
        )
        .with_context(|| format!("cannot write {}", tmp.join("state.json").display()))?;
        durable::sync_tree(&tmp)?;
        interrupt::crash_point("checkpoint-synced");
        let old = self.path("checkpoint.old");
        if dest.exists() {
            if old.exists() {
                std::fs::remove_dir_all(&old)
                    .with_context(|| format!("cannot remove {}", old.display()))?;
            }
            durable::rename(&dest, &old)?;
        }
        interrupt::crash_point("checkpoint-swapping");
        durable::rename(&tmp, &dest)?;
        interrupt::crash_point("checkpoint-swapped");
        if old.exists() {
            std::fs::remove_dir_all(&old)
                .with_context(|| format!("cannot remove {}", old.display()))?;
        }
        Ok(())
    }
}

/// Refuses a run folder at or inside a dataset folder (one holding a
/// dataset's `plan.json` or `manifest.json`): its files would mix with the
/// shards.
fn refuse_inside_dataset(dir: &Path) -> Result<()> {
    let dir = absolute(dir)?;
    for folder in dir.ancestors() {
        for name in ["manifest.json", "plan.json"] {
            let file = folder.join(name);
            if file.is_file()
                && std::fs::read_to_string(&file).is_ok_and(|t| t.contains("\"recipe_hash\""))
            {
                bail!(
                    "{} is inside the dataset {} (it has {name}): put run folders beside the \
                     dataset, not in it",
                    dir.display(),
                    folder.display()
                );
            }
        }
    }
    Ok(())
}

/// The names in `dir` that no run folder holds before its config (a lock
/// file alone, left by a run stopped at its start, is a run's).
fn foreign_entries(dir: &Path) -> Result<Vec<String>> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot read {}", dir.display()))?
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n != LOCK_FILE && n != "config.tmp.toml")
        .collect();
    names.sort();
    if names.len() > 5 {
        let more = names.len() - 4;
        names.truncate(4);
        names.push(format!("and {more} more"));
    }
    Ok(names)
}

/// The fields in which two configs (TOML texts) differ, for messages:
/// `dataset: the run's "../a", now "../b"`.
fn config_differences(stored: &str, given: &str) -> String {
    fn walk(prefix: &str, a: &toml::Table, b: &toml::Table, out: &mut Vec<String>) {
        let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
        for key in keys {
            let name = if prefix.is_empty() {
                key.clone()
            } else {
                format!("{prefix}.{key}")
            };
            match (a.get(key), b.get(key)) {
                (Some(toml::Value::Table(x)), Some(toml::Value::Table(y))) => {
                    walk(&name, x, y, out)
                }
                (x, y) if x == y => {}
                (x, y) => {
                    let show =
                        |v: Option<&toml::Value>| v.map_or("(none)".to_string(), |v| v.to_string());
                    out.push(format!("{name}: the run's {}, now {}", show(x), show(y)));
                }
            }
        }
    }
    match (stored.parse::<toml::Table>(), given.parse::<toml::Table>()) {
        (Ok(a), Ok(b)) => {
            let mut out = Vec::new();
            walk("", &a, &b, &mut out);
            if out.is_empty() {
                "the same values, written differently".into()
            } else {
                out.join("; ")
            }
        }
        _ => "its config.toml differs".into(),
    }
}

/// `checkpoint/state.json`: the state, the SHA-256 of every file of the
/// checkpoint, and a digest over both, so a state edited by hand or paired
/// with other weights is refused on `--resume` instead of being believed.
#[derive(Debug, Clone, Serialize, Deserialize, schemars::JsonSchema)]
struct CheckpointRecord {
    #[serde(flatten)]
    state: TrainState,
    /// File name → SHA-256 (hex) of the files the checkpoint holds.
    files: std::collections::BTreeMap<String, String>,
    /// SHA-256 of the state and the files' hashes (see [`Self::digest`]).
    digest: String,
}

impl CheckpointRecord {
    fn new(state: TrainState, dir: &Path) -> Result<Self> {
        let mut files = std::collections::BTreeMap::new();
        for entry in
            std::fs::read_dir(dir).with_context(|| format!("cannot read {}", dir.display()))?
        {
            let path = entry?.path();
            let name = path
                .file_name()
                .unwrap_or_default()
                .to_string_lossy()
                .into_owned();
            if path.is_file() && name != "state.json" {
                files.insert(name, sha256_file(&path)?);
            }
        }
        let mut record = CheckpointRecord {
            state,
            files,
            digest: String::new(),
        };
        record.digest = record.digest();
        Ok(record)
    }

    fn digest(&self) -> String {
        use sha2::Digest;
        let text = serde_json::to_string(&(&self.state, &self.files)).expect("a state serialises");
        hex(&sha2::Sha256::digest(text.as_bytes()))
    }
}

/// `0..=4` style summary of epoch numbers for messages.
fn summarise(epochs: &[u64]) -> String {
    match (epochs.first(), epochs.last()) {
        (None, _) | (_, None) => "none".into(),
        (Some(a), Some(b)) if epochs.len() as u64 == b - a + 1 => format!("{a}..={b}"),
        _ => format!("{epochs:?}"),
    }
}

/// Reads and checks `checkpoint/state.json` against the files it names.
fn read_checkpoint_state(checkpoint: &Path) -> Result<TrainState> {
    let path = checkpoint.join("state.json");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let record: CheckpointRecord = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a valid training state", path.display()))?;
    if record.digest != record.digest() {
        bail!(
            "{}: the state does not match its digest (edited by hand?): start the run again in another --out",
            path.display()
        );
    }
    for (name, sha) in &record.files {
        let file = checkpoint.join(name);
        let actual =
            sha256_file(&file).with_context(|| format!("{} names {name}", path.display()))?;
        if &actual != sha {
            bail!(
                "{}: SHA-256 {actual}, but {} recorded {sha}: the checkpoint's files were changed or \
                 mixed with another checkpoint's",
                file.display(),
                path.display()
            );
        }
    }
    Ok(record.state)
}

/// What the shared training loop needs to know of a trainer.
pub struct FitSettings<'a> {
    /// The config's learning rate, Adam ε, epochs, batch size, patience.
    pub fit: FitConfig,
    /// The loss curves' title.
    pub title: String,
    /// The epoch's training loss as recorded (metrics, curves, progress)
    /// from the mean of what the steps minimise: the identity, or the
    /// inverse of a transform the loss applies (`exp` of a mean ln CD), so
    /// that it reads in the validation loss's units.
    pub train_loss_shown: fn(f64) -> f64,
    /// What the module is, for error messages ("touch CNN").
    pub what: String,
    /// Stop after this epoch (0-based), as a run killed right after its
    /// checkpoint would (for tests).
    pub stop_after: Option<u64>,
    pub progress: &'a dyn Fn(&str),
}

impl<'a> FitSettings<'a> {
    /// `what` ("touch CNN") trained with `fit` as `job` asks, its curves
    /// titled `title`, the training loss shown as it is.
    pub fn new(
        fit: FitConfig,
        what: impl Into<String>,
        title: impl Into<String>,
        job: &RunOptions<'a>,
    ) -> Self {
        FitSettings {
            fit,
            title: title.into(),
            train_loss_shown: std::convert::identity,
            what: what.into(),
            stop_after: job.stop_after,
            progress: job.progress,
        }
    }
}

/// What a caller asks of a training run: its folder, whether to resume it,
/// where to stop, and where progress lines go.
#[derive(Clone, Copy)]
pub struct RunOptions<'a> {
    /// The run folder.
    pub out: &'a Path,
    /// Continue the run in `out` from its last checkpoint.
    pub resume: bool,
    /// Stop after this epoch (0-based), as a run killed right after that
    /// epoch's checkpoint would (`resume` continues it).
    pub stop_after: Option<u64>,
    pub progress: &'a dyn Fn(&str),
}

impl<'a> RunOptions<'a> {
    /// A whole run into `out`.
    pub fn new(out: &'a Path, resume: bool, progress: &'a dyn Fn(&str)) -> Self {
        RunOptions {
            out,
            resume,
            stop_after: None,
            progress,
        }
    }

    /// The same run, stopping after `epoch` (0-based).
    pub fn stopping_after(self, epoch: u64) -> Self {
        RunOptions {
            stop_after: Some(epoch),
            ..self
        }
    }
}

/// A run folder opened for training, with the state of the checkpoint it
/// resumes from (none for a fresh run).
pub struct OpenedRun {
    pub folder: RunFolder,
    pub resumed: Option<TrainState>,
}

/// The training loop every trainer shares: Adam; per epoch the batches of
/// `epoch_batches(epoch)`, each a step on the mean of `loss` (per-example
/// losses [B]); then `validate`; the best model by validation loss saved as
/// `best.safetensors` (+ `best.json`); patience; a checkpoint (model and
/// optimizer) that a resumed run (the state of [`OpenedRun`]) continues
/// from; metrics and curves. Returns the last model, the state and whether
/// it stopped at `stop_after`.
pub fn fit<M, B, I>(
    opened: &OpenedRun,
    mut model: M,
    settings: &FitSettings,
    mut epoch_batches: impl FnMut(u64) -> Result<I>,
    loss: impl Fn(&M, &B, u64) -> burn::tensor::Tensor<1>,
    mut validate: impl FnMut(&M) -> Result<f64>,
) -> Result<(M, TrainState, bool)>
where
    M: burn::module::Module + ModuleSnapshot,
    I: Iterator<Item = Result<B>>,
{
    use burn::optim::GradientsParams;
    let run = &opened.folder;
    let progress = settings.progress;
    let mut optimizer = adam(settings.fit.adam_epsilon);
    let mut state = match opened.resumed.clone() {
        Some(s) => {
            let checkpoint = run.path("checkpoint");
            model = load_checkpoint_model(model, &checkpoint.join("model.bpk"), &settings.what)?;
            optimizer = load_optimizer(optimizer, &checkpoint.join("optimizer.bin"))?;
            progress(&format!(
                "resuming after epoch {} ({} of {} epochs done, best validation {:.4e} at epoch {})",
                s.epochs_done.saturating_sub(1),
                s.epochs_done,
                settings.fit.epochs,
                s.best_validation_loss,
                s.best_epoch
            ));
            s
        }
        None => TrainState {
            epochs_done: 0,
            best_validation_loss: f64::INFINITY,
            best_epoch: 0,
            epochs_since_best: 0,
            steps_done: 0,
        },
    };
    // A line at least every 20 s, whatever the work (a large batch's step
    // or a validation pass can take minutes on a CPU).
    let heartbeat = Heartbeat::start(&settings.what, std::time::Duration::from_secs(20));
    interrupt::training(&run.dir, &settings.what);
    if state.epochs_done > 0 {
        interrupt::checkpointed(epochs(state.epochs_done));
    }
    let mut ran_an_epoch = false;
    while state.epochs_done < settings.fit.epochs && state.epochs_since_best < settings.fit.patience
    {
        ran_an_epoch = true;
        let epoch = state.epochs_done;
        let start = std::time::Instant::now();
        let (mut sum, mut n) = (0.0f64, 0usize);
        let mut batches = epoch_batches(epoch)?;
        // (Exact for the trainers' in-memory batch lists; 0 otherwise, and
        // the decay then moves once per epoch.)
        let steps_in_epoch = match batches.size_hint() {
            (low, Some(high)) if low == high => low as u64,
            _ => 0,
        };
        let mut learning_rate = settings.fit.learning_rate;
        let mut data_wait_seconds = 0.0;
        let point = |step| TrainingPoint {
            what: &settings.what,
            epoch,
            step,
            unit: "epoch",
            learning_rate: settings.fit.learning_rate,
        };
        let mut step = 0;
        heartbeat.at(format!("epoch {epoch}, step 0"));
        loop {
            let waiting = std::time::Instant::now();
            let Some(batch) = batches.next() else { break };
            data_wait_seconds += waiting.elapsed().as_secs_f64();
            let losses = loss(&model, &batch?, epoch);
            let [examples] = losses.dims();
            let mean = losses.mean();
            let value: f32 = mean.clone().into_scalar();
            point(step).check_loss(value as f64)?;
            step += 1;
            let grads = GradientsParams::from_grads(mean.backward(), &model);
            learning_rate = settings.fit.learning_rate_at(StepPosition {
                steps_done: state.steps_done,
                epoch,
                step_in_epoch: step - 1,
                steps_in_epoch,
            });
            model = optimizer.step(learning_rate, model, grads);
            state.steps_done += 1;
            sum += value as f64 * examples as f64;
            n += examples;
            heartbeat.at(format!("epoch {epoch}, step {step} ({n} examples)"));
            interrupt::crash_point("step");
        }
        heartbeat.at(format!("epoch {epoch}'s validation"));
        let train_seconds = start.elapsed().as_secs_f64();
        // Nothing of an epoch whose weights or losses are not finite is
        // written: the run keeps its last good checkpoint.
        point(step).check_weights(&model)?;
        let validation = validate(&model)?;
        point(step).check_validation(validation)?;
        interrupt::crash_point("validated");
        let train_loss = (settings.train_loss_shown)(sum / n.max(1) as f64);
        let improved = validation < state.best_validation_loss;
        // The order of the writes: best weights, the epoch's metrics line,
        // then the checkpoint. A kill before the checkpoint is in place
        // leaves the previous one, and the resumed run does this epoch
        // again (the same batches, so the same bytes): it writes the same
        // best weights again, and the line of this epoch is dropped.
        if improved {
            state.best_validation_loss = validation;
            state.best_epoch = epoch;
            state.epochs_since_best = 0;
            save_weights(&model, &run.path("best.safetensors"))?;
            interrupt::crash_point("best-weights");
            durable::write_file(
                &run.path("best.json"),
                serde_json::to_string_pretty(
                    &serde_json::json!({"epoch": epoch, "validation_loss": validation}),
                )?
                .as_bytes(),
            )?;
        } else {
            state.epochs_since_best += 1;
        }
        state.epochs_done = epoch + 1;
        let metrics = EpochMetrics {
            epoch,
            train_loss,
            validation_loss: validation,
            best_validation_loss: state.best_validation_loss,
            // (The epoch's last step's.)
            learning_rate,
            batch_size: settings.fit.batch_size,
            train_examples: n,
            seconds: start.elapsed().as_secs_f64(),
            examples_per_second: n as f64 / train_seconds,
            data_wait_seconds,
        };
        run.log(&metrics)?;
        interrupt::crash_point("logged");
        run.checkpoint(&state, |dir| {
            save_checkpoint_model(&model, &dir.join("model.bpk"))?;
            save_optimizer(&optimizer, &dir.join("optimizer.bin"))
        })?;
        interrupt::checkpointed(epochs(state.epochs_done));
        crate::plot::loss_curves(&run.path("curves.png"), &settings.title, &run.metrics()?)?;
        interrupt::crash_point("curves");
        heartbeat.printed();
        progress(&format!(
            "epoch {epoch}: train {train_loss:.4e}, validation {validation:.4e}{} ({:.1} s, {:.1} examples/s, {:.1}% of training waiting for data)",
            if improved { " (best)" } else { "" },
            metrics.seconds,
            metrics.examples_per_second,
            100.0 * data_wait_seconds / train_seconds.max(1e-9)
        ));
        if settings.stop_after == Some(epoch) {
            return Ok((model, state, true));
        }
    }
    // A run killed after its last checkpoint but before its picture
    // resumes straight here: draw it.
    if !ran_an_epoch {
        crate::plot::loss_curves(&run.path("curves.png"), &settings.title, &run.metrics()?)?;
    }
    Ok((model, state, false))
}

/// "1 epoch", "3 epochs".
fn epochs(n: u64) -> String {
    format!("{n} epoch{}", if n == 1 { "" } else { "s" })
}

/// The mean of per-example losses [B] over `batches` (no gradients are
/// needed; evaluate on a plain device); NaN when there is no example.
pub fn mean_loss<B>(
    batches: impl IntoIterator<Item = Result<B>>,
    loss: impl Fn(&B) -> burn::tensor::Tensor<1>,
) -> Result<f64> {
    let (mut sum, mut n) = (0.0f64, 0usize);
    for batch in batches {
        let losses: Vec<f32> = loss(&batch?)
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32 losses");
        sum += losses.iter().map(|&l| l as f64).sum::<f64>();
        n += losses.len();
    }
    Ok(if n == 0 { f64::NAN } else { sum / n as f64 })
}

/// The mean of per-example losses [B] of `model` over `batches` without
/// gradients ([`mean_loss`]): `loss` gets the model's validation snapshot
/// (`valid`) and the plain device of the autodiff device `device`.
pub fn validation_loss<M: burn::module::Module, B>(
    model: &M,
    device: &burn::tensor::Device,
    batches: impl IntoIterator<Item = Result<B>>,
    loss: impl Fn(&M, &B, &burn::tensor::Device) -> burn::tensor::Tensor<1>,
) -> Result<f64> {
    let (model, plain) = (model.valid(), device.clone().inner());
    mean_loss(batches, |batch| loss(&model, batch, &plain))
}

/// Refuses a run whose training or validation split holds no objects,
/// naming the dataset and the split (the best epoch is chosen on the
/// validation split, so a trainer needs both).
pub fn check_split_sizes(
    dataset: &Path,
    train_split: activetouch_config::protocol::Split,
    train_objects: usize,
    validation_objects: usize,
) -> Result<()> {
    if train_objects == 0 {
        bail!(
            "{}: the {train_split} split has no objects",
            dataset.display()
        );
    }
    if validation_objects == 0 {
        bail!(
            "{}: the validation split has no objects (the best epoch is chosen on it)",
            dataset.display()
        );
    }
    Ok(())
}
