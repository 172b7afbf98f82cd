//! `evaluate --run DIR`: the paper's tables and figures for a folder of
//! trained runs and a dataset (see `activetouch_evaluation`).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

// mimalloc: the model stages allocate and free buffers of megabytes per
// operation; the system allocator hands them back to the kernel each time
// (page faults were a third of the oracle stage's time).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(
    name = "evaluate",
    version,
    about = "The paper's tables and figures (report.md, results.json, PNGs) for a folder of trained runs and a dataset"
)]
struct Cli {
    /// The folder holding the dataset and the runs (as `quickstart.sh` makes).
    #[arg(long)]
    run: PathBuf,
    /// The policy whose shapes Figure 4 shows [default: DDQN_l, else Oracle].
    #[arg(long)]
    figure_policy: Option<String>,
    /// Where Figure 4's reconstructions run: "cpu" or "wgpu" (a build with
    /// `--features gpu`).
    #[arg(long, default_value = "cpu")]
    device: String,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let device = match activetouch_learning::device::device(&cli.device) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("evaluate: error: {e:#}");
            return ExitCode::FAILURE;
        }
    };
    match activetouch_evaluation::evaluate(&cli.run, cli.figure_policy.as_deref(), &device) {
        Ok((out, results)) => {
            eprintln!(
                "evaluate: {} policy cells, {} settings, {} figures",
                results.policies.len(),
                results.random.len(),
                results.figures.len()
            );
            println!("{}", out.join("report.md").display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("evaluate: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
