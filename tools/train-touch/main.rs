//! `train-touch`: trains the touch CNN (appendix C.1) from a dataset's
//! shards into a run folder; `--grid` runs the appendix's grid search.

use activetouch_training::run::FitConfig;
use std::path::PathBuf;
use std::process::ExitCode;

use activetouch_touch_cnn::train::{TouchConfig, train};
use anyhow::Result;
use clap::Parser;

#[path = "../common/mod.rs"]
mod common;

/// Train the touch CNN from dataset shards.
#[derive(Parser)]
#[command(name = "train-touch", version)]
struct Cli {
    /// The config (TOML) [default: every field the appendix's value]. Presets:
    /// assets/configs/touch_quickstart.toml, touch_mid.toml, touch_paper.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    #[command(flatten)]
    trainer: common::TrainerArgs,
    /// Run folder [default: `touch` beside the dataset].
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    threads: common::Threads,
}

fn run(cli: Cli) -> Result<()> {
    cli.threads.apply()?;
    let mut config: TouchConfig = common::load_config(cli.config.as_deref())?;
    cli.trainer
        .override_config(&mut config.dataset, &mut config.fit.device);
    let out = cli
        .out
        .unwrap_or_else(|| common::beside(&config.dataset, "touch"));
    let runs = if !cli.trainer.grid {
        common::Runs::One(config.clone())
    } else {
        let g = &config.grid;
        let lr_batch = itertools::iproduct!(
            g.learning_rate.iter().copied(),
            g.batch_size.iter().copied()
        );
        let labelled = |(learning_rate, batch_size)| {
            let c = TouchConfig {
                fit: FitConfig {
                    learning_rate,
                    batch_size,
                    ..config.fit
                },
                ..config.clone()
            };
            (format!("lr{learning_rate:e}_batch{batch_size}"), c)
        };
        common::Runs::Grid(lr_batch.map(labelled).collect())
    };
    common::train_runs("train-touch", &out, cli.trainer.resume, runs, |c, job| {
        let report = train(c, job)?;
        println!(
            "train-touch: {} epochs, best validation loss {:.4e} at epoch {}, test loss {} → {}",
            report.epochs_done,
            report.best_validation_loss,
            report.best_epoch,
            report
                .test_loss
                .map_or("n/a".into(), |t| format!("{t:.4e}")),
            job.out.display()
        );
        Ok(report.best_validation_loss)
    })
}

fn main() -> ExitCode {
    activetouch_training::host::keep_freed_memory();
    activetouch_training::run::interrupt::install("train-touch");
    common::exit("train-touch", run(Cli::parse()))
}
