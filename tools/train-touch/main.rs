//! `train-touch`: trains the touch CNN (appendix C.1) from a dataset's
//! shards into a run folder; `--grid` runs the appendix's grid search.

use activetouch_training::run::TrainerConfig;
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
    /// The config (TOML); every field defaults to the appendix's value.
    /// Presets: assets/configs/touch_quickstart.toml, touch_paper.toml.
    #[arg(long)]
    config: PathBuf,
    #[command(flatten)]
    trainer: common::TrainerArgs,
    /// Run folder [default: runs/touch].
    #[arg(long, default_value = "runs/touch")]
    out: PathBuf,
    /// Run every combination of the config's [grid] (one run folder each
    /// under --out) and report the best by validation loss.
    #[arg(long)]
    grid: bool,
    #[command(flatten)]
    threads: common::Threads,
}

fn run(cli: Cli) -> Result<()> {
    cli.threads.apply()?;
    let mut config = TouchConfig::load(&cli.config)?;
    cli.trainer
        .override_config(&mut config.dataset, &mut config.device);
    let log = |line: &str| eprintln!("train-touch: {line}");
    if !cli.grid {
        let report = train(&config, &cli.out, cli.trainer.resume, &log)?;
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
    common::train_grid(
        "train-touch",
        &cli.out,
        &combinations,
        |&(lr, batch)| format!("lr{lr:e}_batch{batch}"),
        |&(lr, batch), dir| {
            let mut c = config.clone();
            c.learning_rate = lr;
            c.batch_size = batch;
            Ok(train(&c, dir, cli.trainer.resume, &log)?.best_validation_loss)
        },
        &log,
    )
}

fn main() -> ExitCode {
    common::exit("train-touch", run(Cli::parse()))
}
