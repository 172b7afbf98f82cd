//! A trainer's config on disk: loaded and checked, stored in its run folder
//! with paths relative to it, read back on --resume; and the part every
//! trainer's config shares (`FitFields`, gathered by `trainer_config!`;
//! the one Adam, `adam`).

use anyhow::{Context, Result, bail};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Reads a TOML config file (every missing field takes its default) and
/// checks every field (one error naming the file and each bad field).
pub fn load_config<T: serde::de::DeserializeOwned + activetouch_config::Validate>(
    path: &Path,
) -> Result<T> {
    Ok(activetouch_config::load(path)?)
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
/// folder paths resolved against `run_dir`.
pub fn load_run_config<T>(run_dir: &Path) -> Result<T>
where
    T: serde::de::DeserializeOwned + activetouch_config::Validate + FolderPaths,
{
    let path = run_dir.join("config.toml");
    if !path.exists() {
        bail!(
            "{}: no such file ({} is not a run folder of this trainer)",
            path.display(),
            run_dir.display()
        );
    }
    let mut config: T = load_config(&path)?;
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
    Clone + Serialize + serde::de::DeserializeOwned + activetouch_config::Validate + FolderPaths
{
    /// The fields of [`fit`](super::fit) (written by
    /// [`trainer_config!`](crate::trainer_config)).
    fn fit_fields(&self) -> super::FitFields;

    /// Reads and checks a config file; relative paths in it are relative
    /// to the current directory.
    fn load(path: &Path) -> Result<Self> {
        load_config(path)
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
    /// [`RunFolder::open`](super::RunFolder::open)).
    fn open_run(&self, job: &super::RunOptions) -> Result<super::OpenedRun> {
        check_config(self)?;
        let (folder, resumed) =
            super::RunFolder::open(job.out, &stored_config(self, job.out)?, job.resume)?;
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
    burn::optim::AdamConfig::new()
        .with_epsilon(epsilon as f32)
        .init()
}

/// The fields every trainer's config has for [`fit`], by their config
/// names (a config exposes them through [`trainer_config!`]).
#[derive(Debug, Clone, Copy)]
pub struct FitFields {
    pub learning_rate: f64,
    /// Adam's ε.
    pub adam_epsilon: f64,
    pub epochs: u64,
    pub batch_size: usize,
    pub patience: u64,
    pub device: crate::device::DeviceKind,
}

impl FitFields {
    /// Checks them: `learning_rate`, `adam_epsilon` (0 < x ≤ 1: Adam's
    /// step is about the learning rate, so a step of more than 1 m or 1
    /// unit of weight is a typo), `epochs`, `patience` (at least 1),
    /// `batch_size` (1 ..= [`MAX_BATCH`](activetouch_config::limits::MAX_BATCH))
    /// and `device`.
    pub fn check(&self, c: &mut activetouch_config::Checks) {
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
    }

    /// The autodiff device the model trains on.
    pub fn autodiff_device(&self) -> Result<burn::tensor::Device> {
        Ok(self.device.device()?.autodiff())
    }
}

/// Implements [`TrainerConfig`] and [`FolderPaths`] for a config struct
/// with the [`FitFields`] (`learning_rate`, `adam_epsilon`, `epochs`,
/// `batch_size`, `patience`, `device`) and the folder fields named.
///
/// ```ignore
/// activetouch_training::trainer_config!(AeConfig, folders: [dataset, recon]);
/// ```
#[macro_export]
macro_rules! trainer_config {
    ($config:ty, folders: [$($folder:ident),+]) => {
        impl $config {
            /// Checks that every folder field names a folder.
            fn check_folders(&self, c: &mut activetouch_config::Checks) {
                $(c.path(stringify!($folder), &self.$folder);)+
            }
        }

        impl $crate::run::TrainerConfig for $config {
            fn fit_fields(&self) -> $crate::run::FitFields {
                $crate::run::FitFields {
                    learning_rate: self.learning_rate,
                    adam_epsilon: self.adam_epsilon,
                    epochs: self.epochs,
                    batch_size: self.batch_size,
                    patience: self.patience,
                    device: self.device,
                }
            }
        }

        impl $crate::run::FolderPaths for $config {
            fn folder_paths(&mut self) -> Vec<&mut std::path::PathBuf> {
                vec![$(&mut self.$folder),+]
            }
        }
    };
}
