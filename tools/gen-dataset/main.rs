//! `gen-dataset`: a recipe → sharded MCAP datasets (objects, vision, grasps),
//! plus the tools around them: manifest, verify, inspect, preview and the
//! grasp viewer.

use std::path::PathBuf;
use std::process::ExitCode;

use activetouch_dataset::recipe::{LoadedRecipe, load_recipe};
use activetouch_dataset::stages;
use activetouch_dataset::stages::generate::GenerateOptions;
use activetouch_shards::Stage;
use activetouch_shards::shard_files::{IncompleteStages, ShardSelection, merge_manifest};
use anyhow::{Result, bail};
use clap::{Args, Parser, Subcommand, ValueEnum};

#[path = "../common/mod.rs"]
mod common;

#[derive(Parser)]
#[command(
    name = "gen-dataset",
    version,
    about = "Generate activetouch datasets from a recipe",
    long_about = "Generate activetouch datasets from a recipe.\n\n\
        With --recipe (and no subcommand) it makes the dataset's shards:\n  \
        gen-dataset --recipe datasets/quickstart.toml   (→ output/quickstart/dataset)\n\
        A cluster runs one worker per array task with --shard-index I --num-shards N,\n\
        then `gen-dataset manifest DIR` once.",
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    generate: GenerateArgs,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum StageArg {
    Objects,
    Vision,
    Grasps,
    All,
}

#[derive(Args)]
struct GenerateArgs {
    /// The dataset recipe (TOML), e.g. datasets/quickstart.toml.
    #[arg(long)]
    recipe: Option<PathBuf>,
    /// Dataset folder [default: output/<recipe name>/dataset, beside the
    /// runs that will train on it].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Which stage to make (each reads the earlier stages' shards).
    #[arg(long, value_enum, default_value = "all")]
    stage: StageArg,
    #[command(flatten)]
    worker: Worker,
    #[command(flatten)]
    threads: common::Threads,
    /// Render on the CPU (touch depths rasterised, vision images ray cast)
    /// even when a GPU adapter exists.
    #[arg(long)]
    cpu: bool,
}

/// Which shards this process makes (`--shard-index`, `--num-shards`): a
/// worker of a Slurm array or a Kubernetes indexed job, or all of them.
#[derive(Args)]
struct Worker {
    /// This worker's index (0-based), with --num-shards: it makes shards
    /// i with i mod N = I (e.g. I = $SLURM_ARRAY_TASK_ID).
    #[arg(long, requires = "num_shards")]
    shard_index: Option<u64>,
    /// Number of workers sharing the dataset.
    #[arg(long, requires = "shard_index")]
    num_shards: Option<u64>,
}

impl Worker {
    /// The shards of worker `--shard-index` of `--num-shards`, or all.
    fn selection(&self) -> Result<ShardSelection> {
        match (self.shard_index, self.num_shards) {
            (Some(index), Some(count)) if index < count => {
                Ok(ShardSelection::Worker { index, count })
            }
            (Some(index), Some(count)) => {
                bail!("--shard-index {index} must be below --num-shards {count}")
            }
            _ => Ok(ShardSelection::All),
        }
    }
}

/// One object of a recipe's dataset (`--recipe`, `--object`).
#[derive(clap::Args)]
struct RecipeObject {
    /// The dataset recipe (TOML).
    #[arg(long)]
    recipe: PathBuf,
    /// The object's id.
    #[arg(long, default_value_t = 0)]
    object: u64,
}

#[derive(Subcommand)]
enum Command {
    /// Merges the shards' sidecars into DIR/manifest.json (after all workers).
    Manifest {
        /// The dataset folder.
        dir: PathBuf,
    },
    /// Checks every shard against the manifest (hashes, counts, decodable
    /// messages) and reports each problem with its file and position.
    Verify {
        /// The dataset folder.
        dir: PathBuf,
    },
    /// Adds the touch-charts stage: the trained touch CNN's chart of every
    /// touch (25 vertices, object frame) and each finger's status.
    TouchCharts {
        /// The dataset folder.
        dir: PathBuf,
        /// The train-touch run folder (its best.safetensors is used).
        #[arg(long)]
        touch_model: PathBuf,
        #[command(flatten)]
        worker: Worker,
        /// Where the model runs.
        #[arg(long, value_enum, default_value_t = common::DeviceKind::Cpu)]
        device: common::DeviceKind,
        #[command(flatten)]
        threads: common::Threads,
    },
    /// Adds an oracle stage: the greedy oracle's 5 × 50 table of CDs of a
    /// trained reconstruction model (one setting) for every object of the
    /// policy-train, validation, test and autoencoder-train splits; prints
    /// the test split's greedy curve (the appendix's Table 2).
    Oracle {
        /// The dataset folder.
        dir: PathBuf,
        /// The train-recon run folder (its config.toml and best.safetensors).
        #[arg(long)]
        recon: PathBuf,
        /// The splits labelled (comma-separated) [default: policy_train,
        /// validation, test, autoencoder_train].
        #[arg(long, value_delimiter = ',')]
        splits: Vec<activetouch_config::protocol::Split>,
        #[command(flatten)]
        worker: Worker,
        /// Where the model runs.
        #[arg(long, value_enum, default_value_t = common::DeviceKind::Cpu)]
        device: common::DeviceKind,
        #[command(flatten)]
        threads: common::Threads,
    },
    /// Prints one object's records and writes its vision image, touch sheet,
    /// mesh and points (PNG, PLY).
    Inspect {
        /// The dataset folder.
        dir: PathBuf,
        /// The object's id.
        #[arg(long, default_value_t = 0)]
        object: u64,
        /// Output folder [default: DIR/inspect].
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Simulates one object's 50 grasps and writes them as an MCAP file of
    /// Foxglove SceneUpdate and FrameTransforms messages (hand links, object,
    /// sensor frames) to scrub through in Foxglove.
    GraspViewer {
        #[command(flatten)]
        of: RecipeObject,
        /// Output file [default: output/<recipe name>/viewer/object_<id>_grasps.mcap].
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Random touch reads per second (image and local points of touches,
    /// as the touch trainer reads them) on one thread and on all, and where
    /// a read's time goes.
    ReadBench {
        /// The dataset folder.
        dir: PathBuf,
        /// Reads per thread count.
        #[arg(long, default_value_t = 20_000)]
        reads: usize,
        /// Threads of the second measurement [default: all cores].
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Writes PNG pictures to check: a contact sheet of 16 objects' vision
    /// images and one object's 50 middle-finger touch images.
    Preview {
        #[command(flatten)]
        of: RecipeObject,
        /// Output folder [default: output/<recipe name>/preview].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Render on the CPU even when a GPU adapter exists.
        #[arg(long)]
        cpu: bool,
    },
}

fn generate(args: GenerateArgs) -> Result<()> {
    let Some(recipe_path) = args.recipe else {
        bail!("give --recipe R to make a dataset, or a subcommand (see --help)");
    };
    args.threads.apply()?;
    let recipe = load_recipe(&recipe_path)?;
    let out = args
        .out
        .unwrap_or_else(|| recipe_output(&recipe, "dataset"));
    let stages = match args.stage {
        StageArg::Objects => vec![Stage::Objects],
        StageArg::Vision => vec![Stage::Vision],
        StageArg::Grasps => vec![Stage::Grasps],
        StageArg::All => Stage::RECIPE.to_vec(),
    };
    let selection = args.worker.selection()?;
    let options = GenerateOptions {
        out: out.clone(),
        stages,
        selection,
        allow_gpu: !args.cpu,
        progress: true,
    };
    let report = stages::generate::generate(&recipe, &options)?;
    let messages: u64 = report.made.iter().map(|e| e.message_total()).sum();
    let bytes: u64 = report.made.iter().map(|e| e.bytes).sum();
    println!(
        "gen-dataset: {} shards made ({} messages, {:.1} MB), {} kept as complete, {} redone, in {:.1} s{}",
        report.made.len(),
        messages,
        bytes as f64 / 1e6,
        report.kept,
        report.redone,
        report.elapsed.as_secs_f64(),
        report
            .renderer
            .as_ref()
            .map(|r| format!(" (renderer: {r})"))
            .unwrap_or_default()
    );
    match report.manifest {
        Some(path) => println!("gen-dataset: dataset ready: {}", path.display()),
        None => println!(
            "gen-dataset: worker done; when every worker is, run `gen-dataset manifest {}`",
            out.display()
        ),
    }
    Ok(())
}

fn run(cli: Cli) -> Result<()> {
    let Some(command) = cli.command else {
        return generate(cli.generate);
    };
    match command {
        Command::Manifest { dir } => {
            let path = merge_manifest(&dir, IncompleteStages::Refuse)?;
            println!("gen-dataset: {}", path.display());
        }
        Command::Verify { dir } => {
            let report = activetouch_shards::verify::verify(&dir)?;
            for p in &report.problems {
                println!("{p}");
            }
            println!(
                "verify: {} shards, {} messages, {:.1} MB: {}",
                report.shards,
                report.messages,
                report.bytes as f64 / 1e6,
                if report.problems.is_empty() {
                    "no problems".to_string()
                } else {
                    format!("{} problems", report.problems.len())
                }
            );
            if !report.problems.is_empty() {
                bail!(
                    "{}: the dataset has {} problems",
                    dir.display(),
                    report.problems.len()
                );
            }
        }
        Command::TouchCharts {
            dir,
            touch_model,
            worker,
            device,
            threads,
        } => {
            threads.apply()?;
            let (selection, device) = (worker.selection()?, device.device()?);
            let report =
                activetouch_labels::touch_charts::run(&dir, &touch_model, selection, 1, &device)?;
            println!(
                "touch-charts: {} shards made ({} charts), {} kept{}",
                report.made,
                report.charts,
                report.kept,
                report
                    .manifest
                    .map(|p| format!("; {}", p.display()))
                    .unwrap_or_default()
            );
        }
        Command::Oracle {
            dir,
            recon,
            splits,
            worker,
            device,
            threads,
        } => {
            threads.apply()?;
            let (selection, device) = (worker.selection()?, device.device()?);
            let splits = if splits.is_empty() {
                activetouch_labels::oracle::SPLITS.to_vec()
            } else {
                splits
            };
            let report =
                activetouch_labels::oracle::run(&dir, &recon, selection, 1, &splits, &device)?;
            println!(
                "oracle {}: {} shards made ({} objects, {:.2} objects/s), {} kept{}",
                report.setting,
                report.made,
                report.objects,
                report.objects as f64 / report.seconds.max(1e-9),
                report.kept,
                report
                    .manifest
                    .as_ref()
                    .map(|p| format!("; {}", p.display()))
                    .unwrap_or_default()
            );
            if report.manifest.is_some() {
                let dataset = activetouch_shards::Dataset::open(&dir)?;
                use activetouch_config::protocol::Split;
                if splits.contains(&Split::Test) && !dataset.split(Split::Test)?.is_empty() {
                    let row = activetouch_labels::oracle::greedy_percentages(
                        &dataset,
                        report.setting,
                        Split::Test,
                    )?;
                    let cells: Vec<String> = row.iter().map(|p| format!("{p:.2}")).collect();
                    println!(
                        "  test split, CD after 0..5 greedy actions, % of 0: {}",
                        cells.join(" | ")
                    );
                }
            }
        }
        Command::ReadBench {
            dir,
            reads,
            threads,
        } => {
            if threads == Some(0) {
                bail!("--threads 0: give at least 1 (or leave it out for all cores)");
            }
            let r = stages::read_bench::run(&dir, reads, threads.unwrap_or(0))?;
            println!(
                "read-bench {}: {} touches, {:.0} local points per touch",
                dir.display(),
                r.touches,
                r.points_per_touch
            );
            for (n, rate) in &r.rates {
                println!(
                    "random touch reads: {rate:.0}/s ({n} thread{})",
                    if *n == 1 { "" } else { "s" }
                );
            }
            print!("one read: {:.0} µs", r.micros_read);
            match r.micros_parts {
                Some([fetch, image, points]) => println!(
                    " (stored depth fetched and decoded {fetch:.0} µs, image derived {image:.0}, points derived {points:.0})"
                ),
                None => println!(),
            }
        }
        Command::Inspect { dir, object, out } => {
            let out = out.unwrap_or_else(|| dir.join("inspect"));
            let report = stages::inspect::run(&dir, object, &out)?;
            print!("{}", report.text);
            for f in &report.files {
                println!("wrote {}", f.display());
            }
        }
        Command::GraspViewer {
            of: RecipeObject { recipe, object },
            out,
        } => {
            let recipe = load_recipe(&recipe)?;
            let out = out.unwrap_or_else(|| {
                recipe_output(&recipe, "viewer").join(format!("object_{object:05}_grasps.mcap"))
            });
            let report = stages::grasp_viewer::run(&recipe, object, &out)?;
            println!("{}", report.summary());
        }
        Command::Preview {
            of: RecipeObject { recipe, object },
            out,
            cpu,
        } => {
            let recipe = load_recipe(&recipe)?;
            let out = out.unwrap_or_else(|| recipe_output(&recipe, "preview"));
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

/// `output/<recipe name>/<folder>`: where a recipe's viewer and preview
/// files go unless `--out` says otherwise.
fn recipe_output(recipe: &LoadedRecipe, folder: &str) -> PathBuf {
    PathBuf::from("output")
        .join(&recipe.recipe.name)
        .join(folder)
}

fn main() -> ExitCode {
    activetouch_training::host::keep_freed_memory();
    common::exit("gen-dataset", run(Cli::parse()))
}
