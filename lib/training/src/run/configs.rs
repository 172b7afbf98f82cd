//! A trainer's config on disk: loaded and checked, stored in its run folder
//! with paths relative to it, read back on --resume; and the part every
//! trainer's config shares (its `[fit]` table, [`FitConfig`]; the one
//! Adam, [`adam`]).

use anyhow::{Context, Result, bail};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Reads a trainer's TOML config file (every missing field takes its
/// default) and checks every field (one error naming the file and each bad
/// field; [`activetouch_config::parse`]), in this layout or in the one
/// before `[fit]` (its six fields at the top level: run folders of earlier
/// versions hold it). `note` is told of a file in the old layout.
fn load_trainer_config<T>(path: &Path, note: &dyn Fn(String)) -> Result<T>
where
    T: serde::de::DeserializeOwned + Serialize + Default + activetouch_config::Validate,
{
    let text = activetouch_config::read(path)?;
    Ok(activetouch_config::parse_migrated(&text, path, |table| {
        let moved = fit_table_from_top_level(table)?;
        if !moved.is_empty() {
            note(format!(
                "note: {}: {} at the top level (the layout before [fit]): read as [fit]",
                path.display(),
                moved.join(", ")
            ));
        }
        Ok(!moved.is_empty())
    })?)
}

/// Moves [`FitConfig`]'s fields found at the top level of a config into its
/// `[fit]` table (the layout before it); the names moved. A field given in
/// both places is refused.
fn fit_table_from_top_level(table: &mut toml::Table) -> std::result::Result<Vec<String>, String> {
    let names = toml::Table::try_from(FitConfig::example()).expect("FitConfig serialises");
    let mut moved = Vec::new();
    for name in names.keys() {
        let Some(value) = table.remove(name) else {
            continue;
        };
        let fit = table
            .entry("fit")
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        let Some(fit) = fit.as_table_mut() else {
            return Err("fit must be a table".into());
        };
        if fit.contains_key(name) {
            return Err(format!(
                "{name} is given both at the top level and in [fit]"
            ));
        }
        fit.insert(name.clone(), value);
        moved.push(name.clone());
    }
    Ok(moved)
}

/// Checks a config built in code or changed by command-line flags (a
/// trainer checks its config before any work).
pub fn check_config<T: activetouch_config::Validate>(config: &T) -> Result<()> {
    Ok(activetouch_config::check(
        config,
        Path::new("(the configuration with its command-line overrides)"),
    )?)
}

/// A config's fields that name other folders (the dataset, an upstream
/// run). A run folder stores them relative to itself, so it works from any
/// directory and after being moved together with its siblings.
pub trait FolderPaths {
    fn folder_paths(&mut self) -> Vec<&mut PathBuf>;
}

/// `path` made absolute (against the current directory) and lexically
/// normalised (`.` and `..` resolved without following links).
pub fn absolute(path: &Path) -> Result<PathBuf> {
    use std::path::Component;
    let abs = std::path::absolute(path)
        .with_context(|| format!("cannot make {} absolute", path.display()))?;
    let mut out = PathBuf::new();
    for c in abs.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                out.pop();
            }
            other => out.push(other),
        }
    }
    Ok(out)
}

/// `path` relative to the folder `base` (both made absolute first).
pub fn relative_to(path: &Path, base: &Path) -> Result<PathBuf> {
    let (path, base) = (absolute(path)?, absolute(base)?);
    let (p, b): (Vec<_>, Vec<_>) = (path.components().collect(), base.components().collect());
    let common = p.iter().zip(&b).take_while(|(x, y)| x == y).count();
    if common == 0 {
        return Ok(path);
    }
    let mut out = PathBuf::new();
    for _ in common..b.len() {
        out.push("..");
    }
    for c in &p[common..] {
        out.push(c);
    }
    if out.as_os_str().is_empty() {
        out.push(".");
    }
    Ok(out)
}

/// The config text a run folder stores: `config` with its folder paths
/// relative to `run_dir`.
pub fn stored_config<T: Clone + Serialize + FolderPaths>(
    config: &T,
    run_dir: &Path,
) -> Result<String> {
    let mut stored = config.clone();
    for p in stored.folder_paths() {
        *p = relative_to(p, run_dir)?;
    }
    Ok(config_toml(&stored))
}

/// The config of the run folder `run_dir` (`run_dir/config.toml`), its
/// folder paths resolved against `run_dir`. A run folder of an earlier
/// version (the layout before `[fit]`) reads the same.
pub fn load_run_config<T>(run_dir: &Path) -> Result<T>
where
    T: serde::de::DeserializeOwned
        + Serialize
        + Default
        + activetouch_config::Validate
        + FolderPaths,
{
    let path = run_dir.join("config.toml");
    if !path.exists() {
        bail!(
            "{}: no such file ({} is not a run folder of this trainer)",
            path.display(),
            run_dir.display()
        );
    }
    let mut config: T = load_trainer_config(&path, &|_| {})?;
    for p in config.folder_paths() {
        if p.is_relative() {
            *p = run_dir.join(&*p);
        }
    }
    Ok(config)
}

/// A config as TOML text (written beside every run).
pub fn config_toml<T: Serialize>(config: &T) -> String {
    toml::to_string(config).expect("a config serialises")
}

/// A trainer's config: a TOML file checked field by field at load, stored
/// in its run folder (`config.toml`, paths relative to the folder) and
/// read back from there.
pub trait TrainerConfig:
    Clone
    + Default
    + Serialize
    + serde::de::DeserializeOwned
    + activetouch_config::Validate
    + FolderPaths
{
    /// Reads and checks a config file; relative paths in it are relative
    /// to the current directory. A file in the layout before `[fit]` is
    /// read, with a note on standard error.
    fn load(path: &Path) -> Result<Self> {
        load_trainer_config(path, &|note| eprintln!("{note}"))
    }

    /// The config of the run folder `run_dir` (its paths resolved against
    /// it).
    fn from_run(run_dir: &Path) -> Result<Self> {
        load_run_config(run_dir)
    }

    /// The config as TOML.
    fn to_toml(&self) -> String {
        config_toml(self)
    }

    /// A training's start: the config checked, then the run folder
    /// `job.out` opened with the config stored in it (created, or resumed
    /// when `job.resume` is set: see
    /// [`RunFolder::open`](super::RunFolder::open)). A folder of an earlier
    /// version that holds this config in the layout before `[fit]` is
    /// resumed as it is (its `config.toml` left unchanged).
    fn open_run(&self, job: &super::RunOptions) -> Result<super::OpenedRun> {
        check_config(self)?;
        let mut stored = stored_config(self, job.out)?;
        let existing = job.out.join("config.toml");
        if let Ok(text) = std::fs::read_to_string(&existing)
            && text != stored
            && Self::from_run(job.out)
                .and_then(|old| stored_config(&old, job.out))
                .is_ok_and(|old| old == stored)
        {
            stored = text;
        }
        let (folder, resumed) = super::RunFolder::open(job.out, &stored, job.resume)?;
        Ok(super::OpenedRun { folder, resumed })
    }
}

/// PyTorch's (and the authors' release's) Adam ε. burn's default is
/// 1e-5, which is above the gradients' RMS of our raw m² losses (a touch
/// CD is about 1e-5–1e-4) and shrinks Adam's steps several-fold.
pub const ADAM_EPSILON: f64 = 1e-8;

/// The one Adam every trainer uses: β = (0.9, 0.999), the given ε (a
/// config field of every trainer, [`ADAM_EPSILON`] by default).
pub fn adam(epsilon: f64) -> burn::optim::ModuleOptimizer {
    crate::adam::FusedAdam::new(epsilon as f32).into()
}

/// What every trainer's config has for [`fit`](super::fit): its `[fit]`
/// table. Each trainer's defaults are the appendix's for it; a `[fit]`
/// given in part keeps them for the fields it leaves out.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FitConfig {
    /// Adam's learning rate.
    pub learning_rate: f64,
    /// Adam's ε (PyTorch's and the release's 1e-8, [`ADAM_EPSILON`]).
    pub adam_epsilon: f64,
    /// Most passes over the training split.
    pub epochs: u64,
    /// Examples per training step.
    pub batch_size: usize,
    /// Epochs without a better validation loss before stopping.
    pub patience: u64,
    /// Where the model trains: "cpu" (burn's flex backend) or "wgpu"
    /// (built with `--features wgpu`).
    pub device: crate::device::DeviceKind,
    /// Steps over which the learning rate rises linearly from
    /// `learning_rate / warmup_steps` to `learning_rate` (0: none, the
    /// appendix's constant rate).
    #[serde(default)]
    pub warmup_steps: u64,
    /// How the learning rate falls over the `epochs` (after the warm-up):
    /// "none" (the appendix's constant rate) or "cosine".
    #[serde(default)]
    pub decay: LearningRateDecay,
    /// With a decay: the rate at the end of the last epoch as a fraction
    /// of `learning_rate`.
    #[serde(default = "default_final_fraction")]
    pub final_learning_rate_fraction: f64,
}

/// How a [`FitConfig`]'s learning rate falls over the epochs.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, serde::Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum LearningRateDecay {
    /// A constant rate (the appendix's).
    #[default]
    None,
    /// Half a cosine from `learning_rate` to `learning_rate ×
    /// final_learning_rate_fraction` over the epochs.
    Cosine,
}

fn default_final_fraction() -> f64 {
    0.01
}

/// Where a training step stands, for its learning rate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StepPosition {
    /// Steps taken before this one, since the run began (resumes included).
    pub steps_done: u64,
    /// The epoch (0-based) and the step's place in it.
    pub epoch: u64,
    pub step_in_epoch: u64,
    /// Steps in this epoch (0 when not known: the decay then moves once
    /// per epoch).
    pub steps_in_epoch: u64,
}

impl FitConfig {
    /// Some values, for the field names (the trainers' defaults are their
    /// own).
    fn example() -> FitConfig {
        FitConfig {
            learning_rate: 1e-4,
            adam_epsilon: ADAM_EPSILON,
            epochs: 1,
            batch_size: 1,
            patience: 1,
            device: crate::device::DeviceKind::Cpu,
            warmup_steps: 0,
            decay: LearningRateDecay::None,
            final_learning_rate_fraction: default_final_fraction(),
        }
    }

    /// The learning rate of the step at `at`: `learning_rate`, times the
    /// warm-up's ramp, times the decay's factor at the epochs' fraction
    /// done.
    pub fn learning_rate_at(&self, at: StepPosition) -> f64 {
        let warm = if self.warmup_steps > 0 {
            ((at.steps_done + 1) as f64 / self.warmup_steps as f64).min(1.0)
        } else {
            1.0
        };
        let decayed = match self.decay {
            LearningRateDecay::None => 1.0,
            LearningRateDecay::Cosine => {
                let within = if at.steps_in_epoch > 0 {
                    at.step_in_epoch as f64 / at.steps_in_epoch as f64
                } else {
                    0.0
                };
                let done = ((at.epoch as f64 + within) / self.epochs.max(1) as f64).clamp(0.0, 1.0);
                let f = self.final_learning_rate_fraction;
                f + (1.0 - f) * 0.5 * (1.0 + (std::f64::consts::PI * done).cos())
            }
        };
        self.learning_rate * warm * decayed
    }

    /// The autodiff device the model trains on.
    pub fn autodiff_device(&self) -> Result<burn::tensor::Device> {
        Ok(self.device.device()?.autodiff())
    }
}

impl activetouch_config::Validate for FitConfig {
    /// `learning_rate`, `adam_epsilon` (0 < x ≤ 1: Adam's step is about
    /// the learning rate, so a step of more than 1 m or 1 unit of weight is
    /// a typo), `epochs`, `patience` (at least 1), `batch_size` (1 ..=
    /// [`MAX_BATCH`](activetouch_config::limits::MAX_BATCH)) and `device`.
    fn validate(&self, c: &mut activetouch_config::Checks) {
        c.positive_fraction("learning_rate", self.learning_rate);
        c.positive_fraction("adam_epsilon", self.adam_epsilon);
        c.at_least("epochs", self.epochs, 1);
        c.between(
            "batch_size",
            self.batch_size,
            1,
            activetouch_config::limits::MAX_BATCH,
        );
        c.at_least("patience", self.patience, 1);
        crate::device::check(c, "device", self.device);
        // At most 10⁹ steps (a run of that many would take years).
        c.between("warmup_steps", self.warmup_steps, 0, 1_000_000_000);
        c.positive_fraction(
            "final_learning_rate_fraction",
            self.final_learning_rate_fraction,
        );
    }
}

/// Implements [`TrainerConfig`] and [`FolderPaths`] for a config struct
/// with a `fit: FitConfig` field and the folder fields named.
///
/// ```ignore
/// activetouch_training::trainer_config!(AeConfig, folders: [dataset, recon]);
/// ```
#[macro_export]
macro_rules! trainer_config {
    ($config:ty, folders: [$($folder:ident),+]) => {
        impl $config {
            /// Checks the `[fit]` table and that every folder field names a
            /// folder.
            fn check_fit_and_folders(&self, c: &mut activetouch_config::Checks) {
                c.table("fit", &self.fit);
                $(c.path(stringify!($folder), &self.$folder);)+
            }
        }

        impl $crate::run::TrainerConfig for $config {}

        impl $crate::run::FolderPaths for $config {
            fn folder_paths(&mut self) -> Vec<&mut std::path::PathBuf> {
                vec![$(&mut self.$folder),+]
            }
        }
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The schedule, hand-computed: a linear warm-up over 10 steps, then
    /// half a cosine over 4 epochs of 5 steps to 1% of the peak.
    #[test]
    fn the_learning_rate_warms_up_and_decays() {
        let fit = FitConfig {
            learning_rate: 1e-3,
            epochs: 4,
            warmup_steps: 10,
            decay: LearningRateDecay::Cosine,
            ..FitConfig::example()
        };
        let at = |steps_done: u64| StepPosition {
            steps_done,
            epoch: steps_done / 5,
            step_in_epoch: steps_done % 5,
            steps_in_epoch: 5,
        };
        let lr = |s| fit.learning_rate_at(at(s));
        let cosine = |done: f64| 0.01 + 0.99 * 0.5 * (1.0 + (std::f64::consts::PI * done).cos());
        assert!((lr(0) - 1e-4 * cosine(0.0)).abs() < 1e-12);
        assert!((lr(4) - 5e-4 * cosine(0.2)).abs() < 1e-12);
        assert!((lr(10) - 1e-3 * cosine(0.5)).abs() < 1e-12);
        assert!((lr(19) - 1e-3 * cosine(0.95)).abs() < 1e-12);
        // The appendix's constant rate.
        let constant = FitConfig {
            learning_rate: 1e-3,
            ..FitConfig::example()
        };
        assert_eq!(constant.learning_rate_at(at(7)), 1e-3);
    }
}
