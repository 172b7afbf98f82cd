//! What every tool shares (each binary includes this module): the
//! allocator, the `--threads` and `--device` arguments, and how an error
//! ends the process.

use std::path::PathBuf;
use std::process::ExitCode;

// mimalloc: the model stages allocate and free buffers of megabytes per
// operation; the system allocator hands them back to the kernel each time
// (page faults were a third of the oracle stage's time). Each tool's main
// also tells it to keep what is freed (`host::keep_freed_memory`).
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
    /// Run every combination of the config's [grid] (one run folder each
    /// under --out) and report the best by validation loss.
    #[arg(long)]
    pub grid: bool,
    /// Where the model trains [default: the config's `device`].
    #[arg(long, value_enum)]
    pub device: Option<DeviceKind>,
}

#[allow(dead_code)] // not every tool is a trainer
impl TrainerArgs {
    /// A config's dataset and device, replaced by those given.
    pub fn override_config(&self, dataset: &mut PathBuf, device: &mut DeviceKind) {
        if let Some(d) = &self.dataset {
            *dataset = d.clone();
        }
        if let Some(d) = self.device {
            *device = d;
        }
    }
}

pub use activetouch_training::device::DeviceKind;

/// The default place of a run folder: `name` beside `anchor` (the dataset
/// or the upstream run), so that a dataset and every run made from it
/// share one folder, `output/<run>/` (as `quickstart.sh` lays them out).
#[allow(dead_code)] // not every tool writes a run folder
pub fn beside(anchor: &std::path::Path, name: &str) -> PathBuf {
    match anchor.parent() {
        Some(parent) if !parent.as_os_str().is_empty() => parent.join(name),
        _ => PathBuf::from(name),
    }
}

/// A trainer's config: the file given, or every field's default (the
/// appendix's values) without one.
#[allow(dead_code)] // not every tool is a trainer
pub fn load_config<C: activetouch_training::run::TrainerConfig>(
    path: Option<&std::path::Path>,
) -> anyhow::Result<C> {
    match path {
        Some(p) => C::load(p),
        None => Ok(C::default()),
    }
}

/// What a trainer runs: one config, or (`--grid`) a grid of configs, each
/// with the label that names its run folder.
#[allow(dead_code)] // not every tool is a trainer
pub enum Runs<C> {
    One(C),
    Grid(Vec<(String, C)>),
}

/// A trainer's runs: the one run into `out`, or each of the grid's (one
/// run folder each under `out`,
/// [`run_grid`](activetouch_training::run::run_grid)) and then the
/// summary line naming the best run and `grid.tsv`. `train` trains one
/// config as the options ask (its folder, `resume`, progress lines as
/// `TOOL: …` on stderr) and returns its best validation loss.
#[allow(dead_code)] // not every tool is a trainer
pub fn train_runs<C>(
    tool: &str,
    out: &std::path::Path,
    resume: bool,
    runs: Runs<C>,
    mut train: impl FnMut(&C, &activetouch_training::run::RunOptions) -> anyhow::Result<f64>,
) -> anyhow::Result<()> {
    use activetouch_training::run::{RunOptions, run_grid};
    let log = |line: &str| eprintln!("{tool}: {line}");
    let grid = match runs {
        Runs::One(config) => {
            return train(&config, &RunOptions::new(out, resume, &log)).map(|_| ());
        }
        Runs::Grid(grid) => grid,
    };
    let name = |(label, _): &(String, C)| label.clone();
    let train_one =
        |(_, c): &(String, C), dir: &std::path::Path| train(c, &RunOptions::new(dir, resume, &log));
    let (best, loss) = run_grid(out, &grid, name, train_one, &log)?;
    println!(
        "{tool}: grid of {} runs; best {} (validation {loss:.4e}); {}",
        grid.len(),
        best.display(),
        out.join("grid.tsv").display()
    );
    Ok(())
}

/// `config` alone, or with `--grid` one config per combination of a GCN
/// grid (Table 7's K × H × C), named by its label; `with_gcn` makes the
/// config of a GCN.
#[allow(dead_code)] // only train-recon and train-ae search a GCN grid
pub fn gcn_runs<C: Clone>(
    grid: bool,
    config: &C,
    gcns: &activetouch_recon::layers::GcnGrid,
    with_gcn: impl Fn(activetouch_recon::layers::GcnShape) -> C,
) -> Runs<C> {
    if !grid {
        return Runs::One(config.clone());
    }
    let labelled = |gcn: activetouch_recon::layers::GcnShape| (gcn.label(), with_gcn(gcn));
    Runs::Grid(gcns.combinations().into_iter().map(labelled).collect())
}

/// Prints a trainer's first report line, `WHAT: N epochs, best validation
/// CD L m² at epoch E → RUN`, from a report with those fields.
#[allow(unused_macros)] // only train-recon and train-ae report a CD
macro_rules! print_best {
    ($what:expr, $report:expr) => {{
        let r = $report;
        println!(
            "{}: {} epochs, best validation CD {:.4e} m² at epoch {} → {}",
            $what,
            r.epochs_done,
            r.best_validation_loss,
            r.best_epoch,
            r.run.display()
        )
    }};
}
#[allow(unused_imports)] // only train-recon and train-ae report a CD
pub(crate) use print_best;

/// `values`, each written by `cell`, joined by " | " (a report's row).
#[allow(dead_code)] // not every tool prints a row
pub fn row<T>(values: &[T], cell: impl Fn(&T) -> String) -> String {
    values.iter().map(cell).collect::<Vec<_>>().join(" | ")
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
