//! `evaluate --run DIR`: the paper's tables and figures for a folder of
//! trained runs and a dataset (see `activetouch_evaluation`).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

#[path = "../common/mod.rs"]
mod common;

/// The paper's tables and figures (report.md, results.json, PNGs) for a folder
/// of trained runs and a dataset.
#[derive(Parser)]
#[command(name = "evaluate", version)]
struct Cli {
    /// The folder holding the dataset and the runs (as `quickstart.sh` makes).
    #[arg(long)]
    run: PathBuf,
    /// The policy whose shapes Figure 4 shows [default: DDQN_l, else Oracle].
    #[arg(long)]
    figure_policy: Option<String>,
    /// Where Figure 4's reconstructions run.
    #[arg(long, value_enum, default_value_t = common::DeviceArg::Cpu)]
    device: common::DeviceArg,
}

fn run(cli: Cli) -> anyhow::Result<()> {
    let device = cli.device.device()?;
    let (out, results) =
        activetouch_evaluation::evaluate(&cli.run, cli.figure_policy.as_deref(), &device)?;
    eprintln!(
        "evaluate: {} policy cells, {} settings, {} figures",
        results.policies.len(),
        results.random.len(),
        results.figures.len()
    );
    println!("{}", out.join("report.md").display());
    Ok(())
}

fn main() -> ExitCode {
    common::exit("evaluate", run(Cli::parse()))
}
