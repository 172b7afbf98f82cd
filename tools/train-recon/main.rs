//! `train-recon`: trains the chart-based reconstruction model (appendix
//! C.2) in one of the four settings from a dataset's shards (objects,
//! vision and touch-chart stages) into a run folder, then evaluates it on
//! the test split; `--grid` runs the appendix's grid search.

use activetouch_training::run::TrainerConfig;
use std::path::PathBuf;
use std::process::ExitCode;

use activetouch_recon::model::Setting;
use activetouch_recon::train::{ReconConfig, ReconReport, train};
use anyhow::Result;
use clap::Parser;

#[path = "../common/mod.rs"]
mod common;

/// Train the reconstruction model from dataset shards.
#[derive(Parser)]
#[command(name = "train-recon", version)]
struct Cli {
    /// The config (TOML); every field defaults to the appendix's value.
    /// Presets: assets/configs/recon_quickstart.toml, recon_paper.toml.
    #[arg(long)]
    config: PathBuf,
    /// The setting [default: the config's].
    #[arg(long, value_enum)]
    setting: Option<Setting>,
    #[command(flatten)]
    trainer: common::TrainerArgs,
    /// Run folder [default: runs/recon_SETTING].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Run every combination of the config's [grid] (layers × hidden ×
    /// shared; one run folder each under --out) and report the best.
    #[arg(long)]
    grid: bool,
    /// Train a model blind to touches (no touch in training or testing):
    /// the baseline `evaluate` compares the touch model's CDs with.
    #[arg(long)]
    touch_blind: bool,
    #[command(flatten)]
    threads: common::Threads,
}

fn print_report(report: &ReconReport) {
    println!(
        "train-recon {}: {} epochs, best validation CD {:.4e} m² at epoch {} → {}",
        report.setting.name(),
        report.epochs_done,
        report.best_validation_loss,
        report.best_epoch,
        report.run.display()
    );
    if let Some(t) = &report.test {
        let row: Vec<String> = t
            .percent_of_initial
            .iter()
            .map(|p| format!("{p:.2}"))
            .collect();
        println!(
            "  test ({} objects): CD after 0..5 random actions, % of 0: {}",
            t.objects,
            row.join(" | ")
        );
        if let (Some(a), Some(b)) = (t.f1_tau, t.f1_2tau) {
            println!("  no touch: F1^τ {a:.2}, F1^2τ {b:.2}");
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    cli.threads.apply()?;
    let mut config = ReconConfig::load(&cli.config)?;
    if let Some(s) = cli.setting {
        config.setting = s;
    }
    cli.trainer
        .override_config(&mut config.dataset, &mut config.device);
    if cli.touch_blind {
        config.touch_blind = true;
    }
    let out = cli
        .out
        .unwrap_or_else(|| PathBuf::from(format!("runs/recon_{}", config.setting.name())));
    let log = |line: &str| eprintln!("train-recon: {line}");
    if !cli.grid {
        print_report(&train(&config, &out, cli.trainer.resume, &log)?);
        return Ok(());
    }
    common::train_grid(
        "train-recon",
        &out,
        &config.grid.combinations(),
        |g| g.label(),
        |g, dir| {
            let c = ReconConfig {
                gcn: *g,
                ..config.clone()
            };
            let report = train(&c, dir, cli.trainer.resume, &log)?;
            print_report(&report);
            Ok(report.best_validation_loss)
        },
        &log,
    )
}

fn main() -> ExitCode {
    common::exit("train-recon", run(Cli::parse()))
}
