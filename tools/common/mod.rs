//! What every tool shares (each binary includes this module): the
//! allocator, the `--threads` and `--device` arguments, and how an error
//! ends the process.

use std::path::PathBuf;
use std::process::ExitCode;

use activetouch_training::burn::tensor::Device;

// mimalloc: the model stages allocate and free buffers of megabytes per
// operation; the system allocator hands them back to the kernel each time
// (page faults were a third of the oracle stage's time).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// `--threads N`.
#[derive(clap::Args, Debug, Clone, Copy)]
pub struct Threads {
    /// Worker threads [default: all cores].
    #[arg(long)]
    pub threads: Option<usize>,
}

#[allow(dead_code)] // not every tool takes --threads
impl Threads {
    /// Sizes rayon's global pool (before any parallel work).
    pub fn apply(self) -> anyhow::Result<()> {
        if let Some(n) = self.threads {
            rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build_global()?;
        }
        Ok(())
    }
}

/// The arguments every trainer (train-touch, train-recon, train-ae) takes
/// besides its config.
#[derive(clap::Args, Debug, Clone)]
pub struct TrainerArgs {
    /// The dataset folder [default: the config's `dataset`].
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// Continue the run in --out from its last checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Where the model trains [default: the config's `device`].
    #[arg(long, value_enum)]
    pub device: Option<DeviceArg>,
}

#[allow(dead_code)] // not every tool is a trainer
impl TrainerArgs {
    /// A config's dataset and device, replaced by those given.
    pub fn override_config(&self, dataset: &mut PathBuf, device: &mut String) {
        if let Some(d) = &self.dataset {
            *dataset = d.clone();
        }
        if let Some(d) = self.device {
            *device = d.name().into();
        }
    }
}

/// Where a model runs (`--device`).
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeviceArg {
    /// burn's CPU backend (flex).
    #[value(alias = "flex")]
    Cpu,
    /// burn's wgpu backend: any Vulkan GPU, or lavapipe (a build with
    /// `--features gpu`).
    Wgpu,
}

#[allow(dead_code)] // not every tool uses both
impl DeviceArg {
    /// The name a config's `device` field takes.
    pub fn name(self) -> &'static str {
        match self {
            DeviceArg::Cpu => "cpu",
            DeviceArg::Wgpu => "wgpu",
        }
    }

    /// The device (an error in a build without the GPU backend).
    pub fn device(self) -> anyhow::Result<Device> {
        activetouch_training::device::device(self.name())
    }
}

/// `--grid`: one run folder per combination under `out`
/// ([`run_grid`](activetouch_training::run::run_grid)), then the summary
/// line naming the best run and `grid.tsv`.
#[allow(dead_code)] // not every tool has a grid
pub fn train_grid<T>(
    tool: &str,
    out: &std::path::Path,
    combinations: &[T],
    name: impl Fn(&T) -> String,
    train: impl FnMut(&T, &std::path::Path) -> anyhow::Result<f64>,
    log: &dyn Fn(&str),
) -> anyhow::Result<()> {
    let (best, loss) = activetouch_training::run::run_grid(out, combinations, name, train, log)?;
    println!(
        "{tool}: grid of {} runs; best {} (validation {loss:.4e}); {}",
        combinations.len(),
        best.display(),
        out.join("grid.tsv").display()
    );
    Ok(())
}

/// The process's exit: success, or the error (with its causes) printed as
/// `TOOL: error: …` and status 1.
pub fn exit(tool: &str, result: anyhow::Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{tool}: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
