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
    /// Seconds of the epoch's training pass spent waiting for its next
    /// batch: the data loading the previous step did not hide (all of the
    /// first batch's). 0 in runs logged before it was measured.
    #[serde(default)]
    pub data_wait_seconds: f64,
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
            let state = read_checkpoint_state(&dir.join("checkpoint"))?;
            // Metrics of epochs after the checkpoint (a kill between the two
            // writes) are dropped so the log matches the state; the lines
            // kept are kept byte for byte.
            run.truncate_metrics(state.epochs_done)?;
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

    /// Writes what the run found, `report.json` (pretty JSON).
    pub fn write_report(&self, report: &impl Serialize) -> Result<()> {
        let path = self.path("report.json");
        std::fs::write(&path, serde_json::to_string_pretty(report)?)
            .with_context(|| format!("cannot write {}", path.display()))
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
    /// another run, is refused).
    fn truncate_metrics(&self, epochs_done: u64) -> Result<()> {
        let path = self.path("metrics.jsonl");
        if !path.exists() {
            return Ok(());
        }
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let mut kept = String::new();
        let mut epochs = Vec::new();
        for (i, line) in text.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let m: EpochMetrics = serde_json::from_str(line).with_context(|| {
                format!("{}: line {}: not a metrics record", path.display(), i + 1)
            })?;
            if m.epoch < epochs_done {
                kept.push_str(line);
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
            std::fs::write(&path, kept)
                .with_context(|| format!("cannot write {}", path.display()))?;
        }
        Ok(())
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
        let record = CheckpointRecord::new(state.clone(), &tmp)?;
        std::fs::write(
            tmp.join("state.json"),
            serde_json::to_string_pretty(&record)?,
        )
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

/// `checkpoint/state.json`: the state, the SHA-256 of every file of the
/// checkpoint, and a digest over both, so a state edited by hand or paired
/// with other weights is refused on `--resume` instead of being believed.
#[derive(Debug, Clone, Serialize, Deserialize)]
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
                "resuming after epoch {} (best validation {:.4e})",
                s.epochs_done, s.best_validation_loss
            ));
            s
        }
        None => TrainState {
            epochs_done: 0,
            best_validation_loss: f64::INFINITY,
            best_epoch: 0,
            epochs_since_best: 0,
        },
    };
    // A line at least every 20 s, whatever the work (a large batch's step
    // or a validation pass can take minutes on a CPU).
    let heartbeat = Heartbeat::start(&settings.what, std::time::Duration::from_secs(20));
    while state.epochs_done < settings.fit.epochs && state.epochs_since_best < settings.fit.patience
    {
        let epoch = state.epochs_done;
        let start = std::time::Instant::now();
        let (mut sum, mut n) = (0.0f64, 0usize);
        let mut batches = epoch_batches(epoch)?;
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
            model = optimizer.step(settings.fit.learning_rate, model, grads);
            sum += value as f64 * examples as f64;
            n += examples;
            heartbeat.at(format!("epoch {epoch}, step {step} ({n} examples)"));
        }
        heartbeat.at(format!("epoch {epoch}'s validation"));
        let train_seconds = start.elapsed().as_secs_f64();
        // Nothing of an epoch whose weights or losses are not finite is
        // written: the run keeps its last good checkpoint.
        point(step).check_weights(&model)?;
        let validation = validate(&model)?;
        point(step).check_validation(validation)?;
        let train_loss = (settings.train_loss_shown)(sum / n.max(1) as f64);
        let improved = validation < state.best_validation_loss;
        if improved {
            state.best_validation_loss = validation;
            state.best_epoch = epoch;
            state.epochs_since_best = 0;
            save_weights(&model, &run.path("best.safetensors"))?;
            std::fs::write(
                run.path("best.json"),
                serde_json::to_string_pretty(
                    &serde_json::json!({"epoch": epoch, "validation_loss": validation}),
                )?,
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
            learning_rate: settings.fit.learning_rate,
            batch_size: settings.fit.batch_size,
            train_examples: n,
            seconds: start.elapsed().as_secs_f64(),
            examples_per_second: n as f64 / train_seconds,
            data_wait_seconds,
        };
        run.checkpoint(&state, |dir| {
            save_checkpoint_model(&model, &dir.join("model.bpk"))?;
            save_optimizer(&optimizer, &dir.join("optimizer.bin"))
        })?;
        run.log(&metrics)?;
        crate::plot::loss_curves(&run.path("curves.png"), &settings.title, &run.metrics()?)?;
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
    Ok((model, state, false))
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
