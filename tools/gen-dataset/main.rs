//! `gen-dataset`: objects → ground truth (→ renders, grasps, … in later stages).

use std::path::PathBuf;
use std::process::ExitCode;

use activetouch_dataset::progress::Progress;
use activetouch_dataset::recipe::load_recipe;
use activetouch_dataset::stages;
use anyhow::Result;
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "gen-dataset",
    version,
    about = "Generate activetouch datasets from a recipe"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Objects stage: each object's closed, normalised mesh and its
    /// ground-truth point cloud.
    Objects {
        /// The dataset recipe (TOML), e.g. datasets/quickstart.toml.
        #[arg(long)]
        recipe: PathBuf,
        /// Output folder [default: output/<recipe name>].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Worker threads [default: all cores].
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Simulates one object's 50 grasps and writes them as an MCAP file of
    /// Foxglove SceneUpdate and FrameTransforms messages (hand links, object,
    /// sensor frames) to scrub through in Foxglove.
    GraspViewer {
        /// The dataset recipe (TOML).
        #[arg(long)]
        recipe: PathBuf,
        /// The object's id.
        #[arg(long, default_value_t = 0)]
        object: u64,
        /// Output file [default: output/<recipe name>/viewer/object_<id>_grasps.mcap].
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Writes PNG pictures to check: a contact sheet of 16 objects' vision
    /// images and one object's 50 middle-finger touch images.
    Preview {
        /// The dataset recipe (TOML).
        #[arg(long)]
        recipe: PathBuf,
        /// The object whose touches are shown.
        #[arg(long, default_value_t = 0)]
        object: u64,
        /// Output folder [default: output/<recipe name>/preview].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Render on the CPU even when a GPU adapter exists.
        #[arg(long)]
        cpu: bool,
    },
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Objects {
            recipe,
            out,
            threads,
        } => {
            if let Some(n) = threads {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n)
                    .build_global()?;
            }
            let recipe = load_recipe(&recipe)?;
            let out = out.unwrap_or_else(|| PathBuf::from("output").join(&recipe.recipe.name));
            let progress = Progress::new("objects", "objects", recipe.recipe.objects.count as u64);
            let report = stages::objects::run(&recipe, &out, &progress)?;
            println!("{}", report.summary());
        }
        Command::GraspViewer {
            recipe,
            object,
            out,
        } => {
            let recipe = load_recipe(&recipe)?;
            let out = out.unwrap_or_else(|| {
                PathBuf::from("output")
                    .join(&recipe.recipe.name)
                    .join("viewer")
                    .join(format!("object_{object:05}_grasps.mcap"))
            });
            let report = stages::grasp_viewer::run(&recipe, object, &out)?;
            println!("{}", report.summary());
        }
        Command::Preview {
            recipe,
            object,
            out,
            cpu,
        } => {
            let recipe = load_recipe(&recipe)?;
            let out = out.unwrap_or_else(|| {
                PathBuf::from("output")
                    .join(&recipe.recipe.name)
                    .join("preview")
            });
            let report = stages::preview::run(&recipe, object, &out, !cpu)?;
            println!(
                "preview ({}): {}, {} and {} ({} of 50 middle-finger readings are touches; \
                 sensor touch = physics contact for {} of {} fingers)",
                report.renderer,
                report.vision_sheet.display(),
                report.touch_sheet.display(),
                report.depth_sheet.display(),
                report.touches,
                report.sensor_physics_agreement.0,
                report.sensor_physics_agreement.1
            );
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("gen-dataset: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
