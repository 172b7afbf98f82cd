//! `train-policy`: fits a policy on the policy-train split and plays it on
//! the test split, all from shards and checkpoints (the environment is the
//! trained reconstruction model; no simulator): the baselines of facts §8
//! (random, even and oracle need no fitting; mfba, leba, nn), DDQN_l,
//! DDQN_m and the supervised policy.

use std::collections::HashMap;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use activetouch_learning::autoencoder::model::LATENT;
use activetouch_learning::autoencoder::train::{Shapes, latents, load_run as load_ae};
use activetouch_learning::burn::tensor::Device;
use activetouch_learning::recon::data::{Instance, load_object};
use activetouch_learning::recon::layers::GcnShape;
use activetouch_policies::baselines::{
    EvenPolicy, NearestNeighbourPolicy, RandomPolicy, StoredGreedy, fit_leba, fit_mfba,
};
use activetouch_policies::ddqn::{
    DdqnConfig, DdqnReport, LatentQNetwork, MeshQNetwork, mesh_state, train_ddqn,
};
use activetouch_policies::environment::{Episode, LatentFn, ReconEnvironment};
use activetouch_policies::evaluate::{PolicyResult, evaluate_policy};
use activetouch_policies::policy::Policy;
use activetouch_policies::supervised::{SupervisedConfig, train_supervised};
use anyhow::{Context, Result, bail};
use clap::Parser;

#[derive(Parser)]
#[command(
    name = "train-policy",
    version,
    about = "Fit and evaluate an active-touch policy from shards"
)]
struct Cli {
    /// random, even, oracle, mfba, leba or nn.
    #[arg(long)]
    policy: String,
    /// The train-recon run (the environment; its setting is the policy's).
    #[arg(long)]
    recon: PathBuf,
    /// The train-ae run (for nn and ddqn_l).
    #[arg(long)]
    ae: Option<PathBuf>,
    /// DDQN hyper-parameters (TOML) [default: the appendix's; preset:
    /// assets/configs/ddqn_quickstart.toml].
    #[arg(long)]
    ddqn_config: Option<PathBuf>,
    /// Supervised-policy hyper-parameters (TOML) [default: the appendix's;
    /// preset: assets/configs/supervised_quickstart.toml].
    #[arg(long)]
    supervised_config: Option<PathBuf>,
    /// The dataset [default: the reconstruction run's].
    #[arg(long)]
    dataset: Option<PathBuf>,
    /// Run folder [default: runs/policy_POLICY_SETTING].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Most policy-train / test objects used (0 = all).
    #[arg(long, default_value_t = 0)]
    max_train_objects: usize,
    #[arg(long, default_value_t = 0)]
    max_test_objects: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

fn ids(dataset: &activetouch_shards::Dataset, split: &str, max: usize) -> Result<Vec<u64>> {
    let mut v = dataset.split(split)?.to_vec();
    if max > 0 {
        v.truncate(max);
    }
    Ok(v)
}

fn run(cli: Cli) -> Result<()> {
    let recon_config =
        activetouch_learning::recon::train::ReconConfig::load(&cli.recon.join("config.toml"))?;
    let setting = recon_config.setting;
    let dataset_dir = cli.dataset.clone().unwrap_or(recon_config.dataset.clone());
    let out = cli
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("runs/policy_{}_{}", cli.policy, setting.name())));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let dataset = activetouch_shards::Dataset::open(&dataset_dir)?;
    let train = ids(&dataset, "policy_train", cli.max_train_objects)?;
    let test = ids(&dataset, "test", cli.max_test_objects)?;
    let mut env = ReconEnvironment::open(&dataset_dir, &cli.recon)?;
    let greedy = |objects: &[u64]| -> Result<HashMap<u64, Vec<usize>>> {
        objects
            .iter()
            .map(|&o| {
                let t = dataset.oracle(setting.name(), o).with_context(|| {
                    format!(
                        "the oracle stage of {} (run `gen-dataset oracle {} --recon {}`)",
                        setting.name(),
                        dataset_dir.display(),
                        cli.recon.display()
                    )
                })?;
                Ok((
                    o,
                    t.steps.iter().map(|s| s.chosen_action as usize).collect(),
                ))
            })
            .collect()
    };
    let start = Instant::now();
    let device = Device::flex();
    let ae = match &cli.ae {
        Some(run) => {
            let (config, ae) = load_ae(run, &device)?;
            Some((Shapes::load(&config.recon, &device)?, ae))
        }
        None => None,
    };
    // Latents of predictions, cached by (object, action set) like the CDs.
    let mut latent_cache: HashMap<(u64, Vec<usize>), Vec<f32>> = HashMap::new();
    let mut latent_of = |object: u64, actions: &[usize]| -> Result<Vec<f32>> {
        let (shapes, ae) = ae.as_ref().expect("checked: the policy has --ae");
        let mut key = actions.to_vec();
        key.sort_unstable();
        if let Some(z) = latent_cache.get(&(object, key.clone())) {
            return Ok(z.clone());
        }
        let data = load_object(&dataset, object, setting)?;
        let instance = Instance {
            object: 0,
            actions: actions.to_vec(),
        };
        let z = latents(ae, shapes, &[data], &[instance], &device).remove(0);
        latent_cache.insert((object, key), z.clone());
        Ok(z)
    };
    let (mut policy, fitted): (Box<dyn Policy>, serde_json::Value) = match cli.policy.as_str() {
        "random" => (Box::new(RandomPolicy::new(cli.seed)), serde_json::json!({})),
        "even" => (Box::new(EvenPolicy::new(cli.seed)), serde_json::json!({})),
        "oracle" => (
            Box::new(StoredGreedy {
                sequences: greedy(&test)?,
            }),
            serde_json::json!({}),
        ),
        "mfba" => {
            let p = fit_mfba(&mut env, &train)?;
            let v = serde_json::json!({ "sequence": p.sequence });
            (Box::new(p), v)
        }
        "leba" => {
            let p = fit_leba(&mut env, &train)?;
            let v = serde_json::json!({ "sequence": p.sequence });
            (Box::new(p), v)
        }
        "nn" => {
            if ae.is_none() {
                bail!("--policy nn needs --ae RUN (a train-ae run)");
            }
            let p = NearestNeighbourPolicy::fit(&greedy(&train)?, &mut latent_of)?;
            let v = serde_json::json!({ "memory": p.memory });
            (Box::new(p), v)
        }
        "ddqn_l" => {
            if ae.is_none() {
                bail!("--policy ddqn_l needs --ae RUN (a train-ae run)");
            }
            let config: DdqnConfig = run_config(&cli.ddqn_config, &out)?;
            let (hidden, layers) = (config.hidden, config.layers);
            let (p, report) = train_ddqn(
                &config,
                &mut env,
                &train,
                &mut latent_of,
                |d| LatentQNetwork::new(LATENT, hidden, layers, d),
                "DDQN_l",
                &device,
            )?;
            activetouch_learning::run::save_weights(&p.network, &out.join("network.safetensors"))?;
            report_ddqn(&report);
            (Box::new(p), serde_json::to_value(&report)?)
        }
        "ddqn_m" => {
            let config: DdqnConfig = run_config(&cli.ddqn_config, &out)?;
            // A second environment gives the states (predicted meshes) while
            // the first gives the CDs.
            let mut meshes = ReconEnvironment::open(&dataset_dir, &cli.recon)?;
            let graph = meshes.graph().clone();
            let mut mesh_of = |object: u64, actions: &[usize]| -> Result<Vec<f32>> {
                let (v, c) = meshes.prediction(object, actions)?;
                Ok(mesh_state(&v, &c))
            };
            let shape = GcnShape {
                layers: config.gcn_layers,
                hidden: config.hidden,
                shared: config.gcn_shared,
            };
            let (p, report) = train_ddqn(
                &config,
                &mut env,
                &train,
                &mut mesh_of,
                |d| MeshQNetwork::new(graph.clone(), shape, d),
                "DDQN_m",
                &device,
            )?;
            activetouch_learning::run::save_weights(&p.network, &out.join("network.safetensors"))?;
            report_ddqn(&report);
            let mut p = p;
            let (result, episodes) = evaluate_policy(&mut p, &mut env, &test, Some(&mut mesh_of))?;
            let seconds = start.elapsed().as_secs_f64();
            return finish(
                &out,
                &cli,
                setting.name(),
                serde_json::to_value(&report)?,
                result,
                &episodes,
                &env,
                seconds,
            );
        }
        "supervised" => {
            if ae.is_none() {
                bail!("--policy supervised needs --ae RUN (a train-ae run)");
            }
            let config: SupervisedConfig = run_config(&cli.supervised_config, &out)?;
            let validation = ids(&dataset, "validation", cli.max_test_objects)?;
            let p = train_supervised(
                &config,
                &mut env,
                &train,
                &validation,
                &mut latent_of,
                LATENT,
                &device,
            )?;
            for (t, net) in p.networks.iter().enumerate() {
                activetouch_learning::run::save_weights(
                    net,
                    &out.join(format!("network_step{}.safetensors", t + 1)),
                )?;
            }
            (Box::new(p), serde_json::json!({}))
        }
        other => bail!(
            "unknown policy {other:?}: random, even, oracle, mfba, leba, nn, ddqn_l, ddqn_m or supervised"
        ),
    };
    let fit_seconds = start.elapsed().as_secs_f64();
    let start = Instant::now();
    let latent: Option<&mut LatentFn> =
        if ["nn", "ddqn_l", "supervised"].contains(&cli.policy.as_str()) {
            Some(&mut latent_of)
        } else {
            None
        };
    let (result, episodes) = evaluate_policy(policy.as_mut(), &mut env, &test, latent)?;
    let seconds = fit_seconds + start.elapsed().as_secs_f64();
    finish(
        &out,
        &cli,
        setting.name(),
        fitted,
        result,
        &episodes,
        &env,
        seconds,
    )
}

/// Writes `policy.json` and `report.json` and prints the test row.
#[allow(clippy::too_many_arguments)]
fn finish(
    out: &std::path::Path,
    cli: &Cli,
    setting: &str,
    fitted: serde_json::Value,
    result: PolicyResult,
    episodes: &[Episode],
    env: &ReconEnvironment,
    seconds: f64,
) -> Result<()> {
    std::fs::write(
        out.join("policy.json"),
        serde_json::to_string_pretty(&fitted)?,
    )?;
    let report = serde_json::json!({
        "policy": result.policy,
        "setting": setting,
        "recon": cli.recon,
        "test": result,
        "episodes": episodes.iter().map(|e| serde_json::json!({"object": e.object, "actions": e.actions, "chamfer": e.chamfer})).collect::<Vec<_>>(),
        "reconstructions_computed": env.computed,
        "reconstructions_cached": env.cached,
        "seconds": seconds,
    });
    std::fs::write(
        out.join("report.json"),
        serde_json::to_string_pretty(&report)?,
    )?;
    let cells: Vec<String> = result
        .percent_of_initial
        .iter()
        .map(|p| format!("{p:.2}"))
        .collect();
    println!(
        "train-policy {} {}: test ({} objects) CD after 0..5 actions, % of 0: {}",
        result.policy,
        setting,
        result.objects,
        cells.join(" | ")
    );
    println!(
        "  {} reconstructions computed ({:.1}/s), {} from the cache; {}",
        env.computed,
        env.computed as f64 / seconds.max(1e-9),
        env.cached,
        out.display()
    );
    Ok(())
}

/// The hyper-parameters from `path` (the appendix's defaults without
/// one), written beside the run as `config.toml`.
fn run_config<T: Default + serde::Serialize + serde::de::DeserializeOwned>(
    path: &Option<PathBuf>,
    out: &std::path::Path,
) -> Result<T> {
    let config = match path {
        Some(p) => activetouch_learning::run::load_config(p)?,
        None => T::default(),
    };
    std::fs::write(
        out.join("config.toml"),
        activetouch_learning::run::config_toml(&config),
    )?;
    Ok(config)
}

fn report_ddqn(report: &DdqnReport) {
    eprintln!(
        "train-policy: DDQN {} episodes, {} updates, final ε {:.3}, late mean return {:.4}",
        report.episodes, report.updates, report.final_epsilon, report.late_return
    );
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("train-policy: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
