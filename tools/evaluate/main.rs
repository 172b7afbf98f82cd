//! `evaluate --run DIR`: the paper's tables and figures for a folder of
//! trained runs and a dataset (see `activetouch_evaluation`).

use activetouch_policies::policy::PolicyKind;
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
    /// The folder of the runs (as `quickstart.sh` makes: output/<run>/). Every
    /// run folder directly below it is read; the dataset is the sub-folder
    /// holding a dataset manifest, else the one the reconstruction runs
    /// trained on.
    #[arg(long)]
    run: PathBuf,
    /// The policy whose shapes Figure 4 shows [default: ddqn_l, else oracle].
    #[arg(long, value_enum)]
    figure_policy: Option<PolicyKind>,
    /// Adam steps of the chart sphere's direct fit to each test object's
    /// ground truth (the representation's floor in the report; 0 = none).
    #[arg(long, default_value_t = activetouch_recon::baselines::DirectFit::default().steps)]
    direct_fit_steps: usize,
    /// How many test objects' predicted meshes (after 0..5 actions, per
    /// setting) go to `report/predictions/` as PLY and MCAP (0 = none).
    #[arg(long, default_value_t = 10)]
    export_predictions: usize,
    /// Leave out a run folder whose report.json is missing or unreadable
    /// (named on stderr and in the report) instead of refusing to report.
    #[arg(long)]
    leave_out_incomplete: bool,
    /// Where Figure 4's reconstructions run.
    #[arg(long, value_enum, default_value_t = common::DeviceKind::Cpu)]
    device: common::DeviceKind,
    #[command(flatten)]
    threads: common::Threads,
}

fn run(cli: Cli) -> anyhow::Result<()> {
    cli.threads.apply()?;
    let device = cli.device.device()?;
    let options = activetouch_evaluation::EvaluateOptions {
        figure_policy: cli.figure_policy,
        direct_fit: activetouch_recon::baselines::DirectFit {
            steps: cli.direct_fit_steps,
            ..Default::default()
        },
        export_predictions: cli.export_predictions,
        incomplete: if cli.leave_out_incomplete {
            activetouch_evaluation::Incomplete::LeaveOut
        } else {
            activetouch_evaluation::Incomplete::Refuse
        },
    };
    let (out, results) = activetouch_evaluation::evaluate(&cli.run, options, &device, &|line| {
        eprintln!("evaluate: {line}")
    })?;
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
    activetouch_training::host::keep_freed_memory();
    common::exit("evaluate", run(Cli::parse()))
}
