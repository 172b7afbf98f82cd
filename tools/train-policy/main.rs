//! `train-policy`: fits a policy on the policy-train split and plays it on
//! the test split, all from shards and checkpoints (the environment is the
//! trained reconstruction model; no simulator). The work is
//! `activetouch_policies::fit`; this parses arguments and prints the row.

use activetouch_training::run::TrainerConfig;
use std::path::PathBuf;
use std::process::ExitCode;

use activetouch_policies::ddqn::DdqnConfig;
use activetouch_policies::fit::{
    DdqnGrid, PolicyJob, PolicyReport, SupervisedGrid, load_policy_config, train_policy,
    train_policy_grid,
};
use activetouch_policies::policy::PolicyKind;
use activetouch_policies::supervised::SupervisedConfig;
use anyhow::{Result, bail};
use clap::Parser;

#[path = "../common/mod.rs"]
mod common;

/// Fit and evaluate an active-touch policy from shards.
#[derive(Parser)]
#[command(name = "train-policy", version)]
struct Cli {
    /// The policy.
    #[arg(long, value_enum)]
    policy: PolicyKind,
    /// The train-recon run (the environment; its setting is the policy's).
    #[arg(long)]
    recon: PathBuf,
    /// The train-ae run of the same setting (for nn, ddqn_l and supervised).
    #[arg(long)]
    ae: Option<PathBuf>,
    /// The policy's hyper-parameters (TOML; a [grid] table for --grid)
    /// [default: the appendix's; presets: assets/configs/ddqn_*.toml,
    /// ddqn_m_*.toml, supervised_*.toml, each _quickstart, _mid, _paper].
    #[arg(long)]
    config: Option<PathBuf>,
    /// The dataset [default: the reconstruction run's].
    #[arg(long)]
    dataset: Option<PathBuf>,
    /// Run folder [default: `policy_POLICY_SETTING_seedSEED` beside the
    /// reconstruction run].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Continue the learned policy's run in --out from its last checkpoint.
    #[arg(long)]
    resume: bool,
    /// Grid search over the config's [grid] (one run per combination under
    /// --out, chosen by the validation CD after 5 actions).
    #[arg(long)]
    grid: bool,
    /// Also play the policy on the validation split.
    #[arg(long)]
    validate: bool,
    /// Most policy-train objects used (0 = all).
    #[arg(long, default_value_t = 0)]
    max_train_objects: usize,
    /// Most test objects played (0 = all).
    #[arg(long, default_value_t = 0)]
    max_test_objects: usize,
    /// The seed of random and even.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Where the models run [default: the config's `device`, else cpu].
    #[arg(long, value_enum)]
    device: Option<common::DeviceKind>,
    #[command(flatten)]
    threads: common::Threads,
}

fn run(cli: Cli) -> Result<()> {
    cli.threads.apply()?;
    // The hyper-parameters first: a bad field is reported before anything
    // else is read.
    let (mut ddqn_grid, mut supervised_grid) = (DdqnGrid::default(), SupervisedGrid::default());
    let (mut ddqn, mut supervised) = (DdqnConfig::default(), SupervisedConfig::default());
    match cli.policy {
        PolicyKind::DdqnL | PolicyKind::DdqnM => {
            (ddqn, ddqn_grid) =
                load_policy_config::<DdqnConfig, DdqnGrid>(cli.config.as_deref(), cli.policy)?;
        }
        PolicyKind::Supervised => {
            (supervised, supervised_grid) = load_policy_config::<SupervisedConfig, SupervisedGrid>(
                cli.config.as_deref(),
                cli.policy,
            )?;
        }
        other => {
            if let Some(p) = &cli.config {
                bail!(
                    "--config {}: policy {} has no hyper-parameters to read (only {} do)",
                    p.display(),
                    other.name(),
                    PolicyKind::learned_names()
                );
            }
        }
    }
    let setting = activetouch_recon::train::ReconConfig::from_run(&cli.recon)?.setting;
    let out = cli.out.clone().unwrap_or_else(|| {
        common::beside(
            &cli.recon,
            &format!(
                "policy_{}_{}_seed{}",
                cli.policy.name(),
                setting.name(),
                cli.seed
            ),
        )
    });
    let configured = match cli.policy {
        PolicyKind::DdqnL | PolicyKind::DdqnM => ddqn.device,
        PolicyKind::Supervised => supervised.device,
        _ => common::DeviceKind::Cpu,
    };
    let mut job = PolicyJob::new(cli.policy, &cli.recon, &out);
    job.ae = cli.ae.clone();
    job.dataset = cli.dataset.clone();
    job.max_train_objects = cli.max_train_objects;
    job.max_test_objects = cli.max_test_objects;
    job.seed = cli.seed;
    job.resume = cli.resume;
    job.validate = cli.validate;
    job.ddqn = ddqn;
    job.supervised = supervised;
    job.device = cli.device.unwrap_or(configured).device()?;
    let progress = |line: &str| eprintln!("train-policy: {line}");
    let report = if cli.grid {
        let (best, report) = train_policy_grid(&job, &ddqn_grid, &supervised_grid, &progress)?;
        eprintln!("train-policy: best run {}", best.display());
        report
    } else {
        train_policy(&job, &progress)?
    };
    print_row(&report, &out);
    Ok(())
}

fn print_row(report: &PolicyReport, out: &std::path::Path) {
    let cells: Vec<String> = report
        .test
        .percent_of_initial
        .iter()
        .map(|p| format!("{p:.2}"))
        .collect();
    println!(
        "train-policy {} {}: test ({} objects) CD after 0..5 actions, % of 0: {}",
        report.policy.label(),
        report.setting,
        report.test.objects,
        cells.join(" | ")
    );
    println!(
        "  {} reconstructions computed ({:.1}/s), {} from the cache, {:.1} s; {}",
        report.reconstructions_computed,
        report.reconstructions_per_second,
        report.reconstructions_cached,
        report.seconds,
        out.display()
    );
}

fn main() -> ExitCode {
    activetouch_training::host::keep_freed_memory();
    activetouch_training::run::interrupt::install("train-policy");
    common::exit("train-policy", run(Cli::parse()))
}
