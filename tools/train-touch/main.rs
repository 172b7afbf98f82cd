//! `train-touch`: trains the touch CNN (appendix C.1) from a dataset's
//! shards into a run folder; `--grid` runs the appendix's grid search.

use std::path::PathBuf;
use std::process::ExitCode;

use activetouch_learning::run::run_grid;
use activetouch_learning::touch_train::{TouchConfig, train};
use anyhow::Result;
use clap::Parser;

// mimalloc: the model stages allocate and free buffers of megabytes per
// operation; the system allocator hands them back to the kernel each time
// (page faults were a third of the oracle stage's time).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(
    name = "train-touch",
    version,
    about = "Train the touch CNN from dataset shards"
)]
struct Cli {
    /// The config (TOML); every field defaults to the appendix's value.
    /// Presets: assets/configs/touch_quickstart.toml, touch_paper.toml.
    #[arg(long)]
    config: PathBuf,
    /// The dataset folder [default: the config's `dataset`].
    #[arg(long)]
    dataset: Option<PathBuf>,
    /// Run folder [default: runs/touch].
    #[arg(long, default_value = "runs/touch")]
    out: PathBuf,
    /// Continue the run in --out from its last checkpoint.
    #[arg(long)]
    resume: bool,
    /// "cpu" or "wgpu" [default: the config's].
    #[arg(long)]
    device: Option<String>,
    /// Run every combination of the config's [grid] (one run folder each
    /// under --out) and report the best by validation loss.
    #[arg(long)]
    grid: bool,
    /// Worker threads [default: all cores].
    #[arg(long)]
    threads: Option<usize>,
}

fn run(cli: Cli) -> Result<()> {
    if let Some(n) = cli.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()?;
    }
    let mut config = TouchConfig::load(&cli.config)?;
    if let Some(d) = cli.dataset {
        config.dataset = d;
    }
    if let Some(d) = cli.device {
        config.device = d;
    }
    let log = |line: &str| eprintln!("train-touch: {line}");
    if !cli.grid {
        let report = train(&config, &cli.out, cli.resume, &log)?;
        println!(
            "train-touch: {} epochs, best validation loss {:.4e} at epoch {}, test loss {} → {}",
            report.epochs_done,
            report.best_validation_loss,
            report.best_epoch,
            report
                .test_loss
                .map_or("n/a".into(), |t| format!("{t:.4e}")),
            cli.out.display()
        );
        return Ok(());
    }
    let mut combinations = Vec::new();
    for &lr in &config.grid.learning_rate {
        for &batch in &config.grid.batch_size {
            combinations.push((lr, batch));
        }
    }
    let (best, best_loss) = run_grid(
        &cli.out,
        &combinations,
        |&(lr, batch)| format!("lr{lr:e}_batch{batch}"),
        |&(lr, batch), dir| {
            let mut c = config.clone();
            c.learning_rate = lr;
            c.batch_size = batch;
            Ok(train(&c, dir, cli.resume, &log)?.best_validation_loss)
        },
        &log,
    )?;
    println!(
        "train-touch: grid of {} runs; best {} (validation {best_loss:.4e}); {}",
        combinations.len(),
        best.display(),
        cli.out.join("grid.tsv").display()
    );
    Ok(())
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("train-touch: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
