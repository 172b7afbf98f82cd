//! `train-recon`: trains the chart-based reconstruction model (appendix
//! C.2) in one of the four settings from a dataset's shards (objects,
//! vision and touch-chart stages) into a run folder, then evaluates it on
//! the test split; `--grid` runs the appendix's grid search.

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
    /// The config (TOML) [default: every field the appendix's value]. Presets:
    /// assets/configs/recon_quickstart.toml, recon_mid_SETTING.toml (t_p:
    /// recon_mid.toml), recon_paper.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// The setting [default: the config's].
    #[arg(long, value_enum)]
    setting: Option<Setting>,
    #[command(flatten)]
    trainer: common::TrainerArgs,
    /// Run folder [default: `recon_SETTING` beside the dataset;
    /// `recon_blind_SETTING` with --touch-blind].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Train a model blind to touches (no touch in training or testing):
    /// the baseline `evaluate` compares the touch model's CDs with.
    #[arg(long)]
    touch_blind: bool,
    #[command(flatten)]
    threads: common::Threads,
}

fn print_report(r: &ReconReport) {
    common::print_best!(format!("train-recon {}", r.setting.name()), r);
    if let Some(t) = &r.test {
        let row = common::row(&t.percent_of_initial, |p| format!("{p:.2}"));
        let n = t.objects;
        println!("  test ({n} objects): CD after 0..5 random actions, % of 0: {row}");
        if let (Some(a), Some(b)) = (t.f1_tau, t.f1_2tau) {
            println!("  no touch: F1^τ {a:.2}, F1^2τ {b:.2}");
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    cli.threads.apply()?;
    let mut config: ReconConfig = common::load_config(cli.config.as_deref())?;
    if let Some(s) = cli.setting {
        config.setting = s;
    }
    cli.trainer
        .override_config(&mut config.dataset, &mut config.fit.device);
    if cli.touch_blind {
        config.touch_blind = true;
    }
    let blind = if config.touch_blind { "blind_" } else { "" };
    let out = cli.out.unwrap_or_else(|| {
        common::beside(
            &config.dataset,
            &format!("recon_{blind}{}", config.setting.name()),
        )
    });
    let runs = common::gcn_runs(cli.trainer.grid, &config, &config.grid, |gcn| ReconConfig {
        gcn,
        ..config.clone()
    });
    common::train_runs("train-recon", &out, cli.trainer.resume, runs, |c, job| {
        let report = train(c, job)?;
        print_report(&report);
        Ok(report.best_validation_loss)
    })
}

fn main() -> ExitCode {
    activetouch_training::host::keep_freed_memory();
    activetouch_training::run::interrupt::install("train-recon");
    common::exit("train-recon", run(Cli::parse()))
}
