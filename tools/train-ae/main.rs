//! `train-ae`: trains the autoencoder of one setting's predicted shapes
//! (appendix C.3) into a run folder and evaluates it on the test split;
//! `--grid` runs the appendix's grid. `train-ae latent RUN --object ID
//! [--actions A,B,…]` prints the latent of a predicted mesh.

use std::path::PathBuf;
use std::process::ExitCode;

use activetouch_learning::autoencoder::train::{
    AeConfig, AeReport, Shapes, latents, load_run, train,
};
use activetouch_learning::burn::tensor::Device;
use activetouch_learning::recon::data::{Instance, load_object};
use activetouch_learning::run::run_grid;
use anyhow::{Result, bail};
use clap::{Parser, Subcommand};

// mimalloc: the model stages allocate and free buffers of megabytes per
// operation; the system allocator hands them back to the kernel each time
// (page faults were a third of the oracle stage's time).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(
    name = "train-ae",
    version,
    about = "Train the shape autoencoder from dataset shards and a reconstruction run"
)]
struct Cli {
    /// The config (TOML); presets: assets/configs/ae_quickstart.toml, ae_paper.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// The train-recon run whose predictions are encoded [default: the config's].
    #[arg(long)]
    recon: Option<PathBuf>,
    /// The dataset folder [default: the config's].
    #[arg(long)]
    dataset: Option<PathBuf>,
    /// Run folder [default: runs/ae_SETTING].
    #[arg(long)]
    out: Option<PathBuf>,
    #[arg(long)]
    resume: bool,
    /// "cpu" or "wgpu" [default: the config's].
    #[arg(long)]
    device: Option<String>,
    /// Every combination of the config's [grid], one run folder each.
    #[arg(long)]
    grid: bool,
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
    println!(
        "train-ae {}: {} epochs, best validation CD {:.4e} m² at epoch {} → {}",
        r.setting.name(),
        r.epochs_done,
        r.best_validation_loss,
        r.best_epoch,
        r.run.display()
    );
    if let Some(t) = &r.test {
        let cells: Vec<String> = t
            .chamfer_by_grasps
            .iter()
            .map(|c| format!("{c:.4e}"))
            .collect();
        println!(
            "  test ({} objects): autoencoder CD after 0..5 grasps: {}",
            t.objects,
            cells.join(" | ")
        );
        for (object, near) in &t.neighbours {
            println!("  object {object}: nearest in latent space {near:?}");
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    if let Some(Command::Latent {
        run,
        object,
        actions,
    }) = cli.command
    {
        if let Some(&a) = actions.iter().find(|&&a| a >= 50) {
            bail!("action {a}: actions are 0..50");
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
    let Some(path) = cli.config else {
        bail!("--config is required to train (or use `train-ae latent RUN --object ID`)");
    };
    let mut config = AeConfig::load(&path)?;
    if let Some(r) = cli.recon {
        config.recon = r;
    }
    if let Some(d) = cli.dataset {
        config.dataset = d;
    }
    if let Some(d) = cli.device {
        config.device = d;
    }
    let setting = activetouch_learning::recon::train::ReconConfig::from_run(&config.recon)?.setting;
    let out = cli
        .out
        .unwrap_or_else(|| PathBuf::from(format!("runs/ae_{}", setting.name())));
    let log = |line: &str| eprintln!("train-ae: {line}");
    if !cli.grid {
        let report = train(&config, &out, cli.resume, &log)?;
        print_report(&report);
        if let Some(t) = &report.test {
            let dataset = activetouch_shards::Dataset::open(&config.dataset)?;
            let png = out.join("latent_neighbours.png");
            activetouch_dataset::figures::latent_neighbours(&dataset, &t.neighbours, &png)?;
            println!("  {}", png.display());
        }
        return Ok(());
    }
    let combinations = config.grid.combinations();
    let (best, loss) = run_grid(
        &out,
        &combinations,
        |g| g.label(),
        |g, dir| {
            let mut c = config.clone();
            c.gcn = *g;
            let report = train(&c, dir, cli.resume, &log)?;
            print_report(&report);
            Ok(report.best_validation_loss)
        },
        &log,
    )?;
    println!(
        "train-ae: grid of {} runs; best {} (validation {loss:.4e})",
        combinations.len(),
        best.display()
    );
    Ok(())
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("train-ae: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
