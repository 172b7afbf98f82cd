//! `train-ae`: trains the autoencoder of one setting's predicted shapes
//! (appendix C.3) into a run folder and evaluates it on the test split;
//! `--grid` runs the appendix's grid. `train-ae latent RUN --object ID
//! [--actions A,B,…]` prints the latent of a predicted mesh.

use activetouch_config::protocol::ACTIONS;
use activetouch_training::run::TrainerConfig;
use std::path::PathBuf;
use std::process::ExitCode;

use activetouch_autoencoder::train::{AeConfig, AeReport, Shapes, latents, load_run, train};
use activetouch_recon::data::{Instance, load_object};
use activetouch_training::burn::tensor::Device;
use anyhow::{Result, bail};
use clap::{Parser, Subcommand};

#[path = "../common/mod.rs"]
mod common;

/// Train the shape autoencoder from dataset shards and a reconstruction run.
#[derive(Parser)]
#[command(name = "train-ae", version)]
struct Cli {
    /// The config (TOML) [default: every field the appendix's value]. Presets:
    /// assets/configs/ae_quickstart.toml, ae_mid.toml, ae_paper.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// The train-recon run whose predictions are encoded [default: the config's].
    #[arg(long)]
    recon: Option<PathBuf>,
    #[command(flatten)]
    trainer: common::TrainerArgs,
    /// Run folder [default: `ae_SETTING` beside the reconstruction run].
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    threads: common::Threads,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Prints the latent (JSON) of the predicted mesh of an object after
    /// the given actions, from a trained autoencoder run.
    Latent {
        run: PathBuf,
        #[arg(long)]
        object: u64,
        /// Comma-separated actions (0..50) [default: none].
        #[arg(long, value_delimiter = ',')]
        actions: Vec<usize>,
    },
}

fn print_report(r: &AeReport) {
    common::print_best!(format!("train-ae {}", r.setting.name()), r);
    if let Some(t) = &r.test {
        let n = t.objects;
        let row = common::row(&t.chamfer_by_grasps, |c| format!("{c:.4e}"));
        println!("  test ({n} objects): autoencoder CD after 0..5 grasps: {row}");
        for (object, near) in &t.neighbours {
            println!("  object {object}: nearest in latent space {near:?}");
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    cli.threads.apply()?;
    if matches!(cli.command, Some(Command::Latent { .. })) {
        let given = [
            ("--config", cli.config.is_some()),
            ("--recon", cli.recon.is_some()),
            ("--out", cli.out.is_some()),
            ("--dataset", cli.trainer.dataset.is_some()),
            ("--resume", cli.trainer.resume),
            ("--grid", cli.trainer.grid),
            ("--device", cli.trainer.device.is_some()),
        ];
        let ignored: Vec<&str> = given.iter().filter(|(_, g)| *g).map(|(n, _)| *n).collect();
        if !ignored.is_empty() {
            bail!(
                "`train-ae latent` reads everything from its RUN folder; {} would be ignored \
                 (leave {} out)",
                ignored.join(", "),
                if ignored.len() == 1 { "it" } else { "them" }
            );
        }
    }
    if let Some(Command::Latent {
        run,
        object,
        actions,
    }) = cli.command
    {
        if let Some(&a) = actions.iter().find(|&&a| a >= ACTIONS) {
            bail!("action {a}: actions are 0..{ACTIONS}");
        }
        let device = Device::flex();
        let (config, ae) = load_run(&run, &device)?;
        let shapes = Shapes::load(&config.recon, &device)?;
        let dataset = activetouch_shards::Dataset::open(&config.dataset)?;
        let data = load_object(&dataset, object, shapes.setting())?;
        let z = latents(
            &ae,
            &shapes,
            &[data],
            &[Instance { object: 0, actions }],
            &device,
        );
        let values: Vec<String> = z[0].iter().map(|v| v.to_string()).collect();
        println!("[{}]", values.join(", "));
        return Ok(());
    }
    let mut config: AeConfig = common::load_config(cli.config.as_deref())?;
    if let Some(r) = cli.recon {
        config.recon = r;
    }
    cli.trainer
        .override_config(&mut config.dataset, &mut config.fit.device);
    let runs = common::gcn_runs(cli.trainer.grid, &config, &config.grid, |gcn| AeConfig {
        gcn,
        ..config.clone()
    });
    let setting = activetouch_recon::train::ReconConfig::from_run(&config.recon)?.setting;
    let out = cli
        .out
        .unwrap_or_else(|| common::beside(&config.recon, &format!("ae_{}", setting.name())));
    common::train_runs("train-ae", &out, cli.trainer.resume, runs, |c, job| {
        let report = train(c, job)?;
        print_report(&report);
        if let Some(t) = &report.test {
            let dataset = activetouch_shards::Dataset::open(&c.dataset)?;
            let png = job.out.join("latent_neighbours.png");
            activetouch_dataset::figures::latent_neighbours(&dataset, &t.neighbours, &png)?;
            println!("  {}", png.display());
        }
        Ok(report.best_validation_loss)
    })
}

fn main() -> ExitCode {
    activetouch_training::host::keep_freed_memory();
    activetouch_training::run::interrupt::install("train-ae");
    common::exit("train-ae", run(Cli::parse()))
}
