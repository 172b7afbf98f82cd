//! Fitting a policy of any kind and playing it on a split: what
//! `train-policy` runs. The baselines of assets/paper.md §8 (random, even and oracle
//! need no fitting; mfba, leba, nn), DDQN_l, DDQN_m and the supervised
//! policy, all from shards and checkpoints (the environment is a trained
//! reconstruction run; no simulator). A run folder holds `config.toml`,
//! the weights, `policy.json` (what was fitted) and `report.json` (the
//! test row, every test episode and the validation row when asked).

use activetouch_config::protocol::Split;
use activetouch_training::run::TrainerConfig;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use activetouch_autoencoder::model::LATENT;
use activetouch_autoencoder::train::{Shapes, latents, load_run as load_ae};
use activetouch_recon::data::{Instance, load_object};
use activetouch_recon::layers::GcnShape;
use activetouch_recon::train::ReconConfig;
use activetouch_shards::Dataset;
use activetouch_training::burn::tensor::Device;
use activetouch_training::run::{RunFolder, config_toml, durable, save_weights};
use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

use crate::baselines::{
    EvenPolicy, NearestNeighbourPolicy, RandomPolicy, StoredGreedy, fit_leba, fit_mfba,
};
use crate::ddqn::{
    DdqnConfig, DdqnPolicy, DdqnReport, LatentQNetwork, MeshQNetwork, QNetwork, TrainingRun,
    mesh_state, train_ddqn,
};
use crate::environment::Episode;
use crate::environment::{LatentFn, ReconEnvironment};
use crate::evaluate::{PolicyResult, evaluate_policy};
use crate::policy::{Policy, PolicyKind};
use crate::supervised::{SupervisedConfig, network_file, train_supervised};

mod grid;
pub use grid::*;

mod config;
pub use config::*;

impl PolicyKind {
    /// The policies that train networks (they have checkpoints, `--resume`
    /// and a grid).
    pub const LEARNED: [PolicyKind; 3] =
        [PolicyKind::DdqnL, PolicyKind::DdqnM, PolicyKind::Supervised];

    pub fn is_learned(self) -> bool {
        PolicyKind::LEARNED.contains(&self)
    }

    /// Whether it reads the autoencoder's latents (needs `--ae`).
    pub fn reads_latents(self) -> bool {
        matches!(
            self,
            PolicyKind::Nn | PolicyKind::DdqnL | PolicyKind::Supervised
        )
    }

    /// Fields of the shared DDQN config (and its `[grid]`) this policy
    /// does not read, each with why: a config that sets one is refused
    /// rather than silently ignored.
    pub fn unread_fields(self) -> &'static [(&'static str, &'static str)] {
        match self {
            PolicyKind::DdqnM => &[(
                "layers",
                "DDQN_m has no fully connected layers of its own (its depth is gcn_layers)",
            )],
            PolicyKind::DdqnL => &[
                (
                    "gcn_layers",
                    "DDQN_l reads latents, not meshes: it has no GCN",
                ),
                (
                    "gcn_shared",
                    "DDQN_l reads latents, not meshes: it has no GCN",
                ),
            ],
            _ => &[],
        }
    }

    /// The learned policies' names, for messages.
    pub fn learned_names() -> String {
        PolicyKind::LEARNED.map(PolicyKind::name).join(", ")
    }
}

/// One policy run: what to fit, on what, and where to write it.
#[derive(Clone, Debug)]
pub struct PolicyJob {
    pub policy: PolicyKind,
    /// The train-recon run (the environment; its setting is the policy's).
    pub recon: PathBuf,
    /// The train-ae run (nn, ddqn_l and supervised read latents).
    pub ae: Option<PathBuf>,
    /// The dataset [default: the reconstruction run's].
    pub dataset: Option<PathBuf>,
    pub out: PathBuf,
    pub ddqn: DdqnConfig,
    pub supervised: SupervisedConfig,
    /// Most policy-train / validation / test objects used (0 = all).
    pub max_train_objects: usize,
    pub max_test_objects: usize,
    /// The seed of Random and Even.
    pub seed: u64,
    /// Continue a learned policy's run in `out` from its checkpoint.
    pub resume: bool,
    /// Also play the policy on the validation split (the grid's criterion).
    pub validate: bool,
    /// Stop a learned policy's training after this many episodes (DDQN) or
    /// networks (supervised), as a killed run would (for tests).
    pub stop_after: Option<u64>,
    /// Where the reconstruction model, the autoencoder and the policy's
    /// networks run.
    pub device: Device,
}

impl PolicyJob {
    pub fn new(policy: PolicyKind, recon: &Path, out: &Path) -> Self {
        PolicyJob {
            policy,
            recon: recon.into(),
            ae: None,
            dataset: None,
            out: out.into(),
            ddqn: DdqnConfig::default(),
            supervised: SupervisedConfig::default(),
            max_train_objects: 0,
            max_test_objects: 0,
            seed: 0,
            resume: false,
            validate: false,
            stop_after: None,
            device: Device::flex(),
        }
    }

    /// Checks the hyper-parameters this policy reads (every field in its
    /// range), before any work.
    pub fn check(&self) -> Result<()> {
        let source = Path::new("(the policy's hyper-parameters)");
        match self.policy {
            PolicyKind::DdqnL | PolicyKind::DdqnM => activetouch_config::check(&self.ddqn, source)?,
            PolicyKind::Supervised => activetouch_config::check(&self.supervised, source)?,
            _ => {}
        }
        Ok(())
    }

    /// The hyper-parameters this policy reads, as TOML (`config.toml`).
    pub fn config_text(&self) -> String {
        match self.policy {
            PolicyKind::DdqnL | PolicyKind::DdqnM => config_toml(&self.ddqn),
            PolicyKind::Supervised => config_toml(&self.supervised),
            _ => format!("seed = {}\n", self.seed),
        }
    }
}

/// A trained DDQN policy: its network saved in `out`, its training logged
/// and kept for the report.
fn ddqn_fitted<Q: QNetwork + activetouch_training::burn::store::ModuleSnapshot + 'static>(
    policy: DdqnPolicy<Q>,
    report: DdqnReport,
    out: &Path,
    progress: &dyn Fn(&str),
    training: &mut Option<DdqnReport>,
) -> Result<(Box<dyn Policy>, serde_json::Value)> {
    save_weights(&policy.network, &out.join("network.safetensors"))?;
    progress(&ddqn_line(&report));
    let value = serde_json::to_value(&report)?;
    *training = Some(report);
    Ok((Box::new(policy), value))
}

/// What a run wrote (also `report.json`).
#[derive(Clone, Debug, Serialize, Deserialize, schemars::JsonSchema)]
pub struct PolicyReport {
    /// The policy trained and played.
    pub policy: PolicyKind,
    /// The reconstruction run's setting.
    pub setting: activetouch_recon::model::Setting,
    /// The reconstruction run, relative to this run's folder.
    pub recon: PathBuf,
    /// The policy on the test split.
    pub test: PolicyResult,
    /// The policy on the validation split (none when it has no objects).
    pub validation: Option<PolicyResult>,
    /// Every test episode played.
    pub episodes: Vec<Episode>,
    /// What DDQN training did (none for the other policies).
    pub training: Option<DdqnReport>,
    /// Reconstructions the run computed (each a model prediction after some actions).
    pub reconstructions_computed: u64,
    /// Reconstructions read from the run's cache instead.
    pub reconstructions_cached: u64,
    /// Wall-clock seconds of the run.
    pub seconds: f64,
    /// Reconstructions computed per second of the run.
    pub reconstructions_per_second: f64,
}

fn ids(dataset: &Dataset, split: Split, max: usize) -> Result<Vec<u64>> {
    let mut v = dataset.split(split)?.to_vec();
    if max > 0 {
        v.truncate(max);
    }
    Ok(v)
}

/// Latents of predictions through a trained autoencoder, cached by
/// (object, action set) like the CDs.
struct LatentCache {
    dataset: Dataset,
    setting: activetouch_recon::model::Setting,
    shapes: Shapes,
    ae: activetouch_autoencoder::model::Autoencoder,
    device: Device,
    cache: HashMap<(u64, Vec<usize>), Vec<f32>>,
}

impl LatentCache {
    fn latent(&mut self, object: u64, actions: &[usize]) -> Result<Vec<f32>> {
        let mut key = actions.to_vec();
        key.sort_unstable();
        if let Some(z) = self.cache.get(&(object, key.clone())) {
            return Ok(z.clone());
        }
        let data = load_object(&self.dataset, object, self.setting)?;
        // From the actions in increasing order (the key): a set's latent
        // does not depend on the order it was first met in.
        let instance = Instance {
            object: 0,
            actions: key.clone(),
        };
        let z = latents(&self.ae, &self.shapes, &[data], &[instance], &self.device).remove(0);
        self.cache.insert((object, key), z.clone());
        Ok(z)
    }
}

/// Fits the job's policy on the policy-train split, plays it on the test
/// split (and the validation split when `validate`), and writes the run
/// folder. `progress` receives one line per stage.
pub fn train_policy(job: &PolicyJob, progress: &dyn Fn(&str)) -> Result<PolicyReport> {
    job.check()?;
    let needs_ae = job.policy.reads_latents();
    if needs_ae && job.ae.is_none() {
        bail!(
            "--policy {} needs --ae RUN (a train-ae run of the same setting)",
            job.policy.name()
        );
    }
    let recon_config = ReconConfig::from_run(&job.recon)?;
    let setting = recon_config.setting;
    let dataset_dir = job.dataset.clone().unwrap_or(recon_config.dataset.clone());
    if job.dataset.is_none() && !dataset_dir.exists() {
        bail!(
            "{}: no such folder: the dataset {} was trained on has moved or is gone; pass \
             --dataset with the folder it is in now",
            dataset_dir.display(),
            job.recon.display()
        );
    }
    let learned = job.policy.is_learned();
    // Learned policies get a run folder (refusing to overwrite another
    // run, resuming with `resume`); baselines are cheap and rewritten.
    let (folder, state) = if learned {
        RunFolder::open(&job.out, &job.config_text(), job.resume)?
    } else {
        (RunFolder::rewrite(&job.out, &job.config_text())?, None)
    };
    let training_run = learned.then(|| TrainingRun {
        folder: &folder,
        state: state.clone(),
        stop_after: job.stop_after,
        progress,
    });
    let dataset = Dataset::open(&dataset_dir)?;
    let train = ids(&dataset, Split::PolicyTrain, job.max_train_objects)?;
    let validation = ids(&dataset, Split::Validation, job.max_test_objects)?;
    let test = ids(&dataset, Split::Test, job.max_test_objects)?;
    let mut env = ReconEnvironment::open(&dataset_dir, &job.recon, &job.device)?;
    let greedy = |objects: &[u64]| -> Result<HashMap<u64, Vec<usize>>> {
        objects
            .iter()
            .map(|&o| {
                let t = dataset.oracle(setting.name(), o).with_context(|| {
                    format!(
                        "the oracle stage of {} (run `gen-dataset oracle {} --recon {}`)",
                        setting.name(),
                        dataset_dir.display(),
                        job.recon.display()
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
    let device = job.device.clone();
    let mut latent_cache = match &job.ae {
        Some(run) if needs_ae => {
            let (config, ae) = load_ae(run, &device)?;
            let ae_setting = ReconConfig::from_run(&config.recon)?.setting;
            if ae_setting != setting {
                bail!(
                    "{}: an autoencoder of setting {}, but {} is {}",
                    run.display(),
                    ae_setting.name(),
                    job.recon.display(),
                    setting.name()
                );
            }
            Some(LatentCache {
                dataset: Dataset::open(&dataset_dir)?,
                setting,
                shapes: Shapes::load(&config.recon, &device)?,
                ae,
                device: device.clone(),
                cache: HashMap::new(),
            })
        }
        _ => None,
    };
    // A second environment gives DDQN_m's states (predicted meshes) while
    // the first gives the CDs.
    let mut meshes = if job.policy == PolicyKind::DdqnM {
        Some(ReconEnvironment::open(
            &dataset_dir,
            &job.recon,
            &job.device,
        )?)
    } else {
        None
    };
    let mesh_graph = meshes.as_ref().map(|m| m.graph().clone());
    let mut features = |object: u64, actions: &[usize]| -> Result<Vec<f32>> {
        if let Some(m) = meshes.as_mut() {
            let (v, c) = m.prediction(object, actions)?;
            Ok(mesh_state(&v, &c))
        } else {
            latent_cache
                .as_mut()
                .expect("checked: the policy has --ae")
                .latent(object, actions)
        }
    };
    progress(&format!(
        "fitting {} on {} policy-train objects ({})",
        job.policy.name(),
        train.len(),
        setting.name()
    ));
    let mut training = None;
    let (mut policy, fitted): (Box<dyn Policy>, serde_json::Value) = match job.policy {
        PolicyKind::Random => (Box::new(RandomPolicy::new(job.seed)), serde_json::json!({})),
        PolicyKind::Even => (Box::new(EvenPolicy::new(job.seed)), serde_json::json!({})),
        PolicyKind::Oracle => {
            let mut sequences = greedy(&test)?;
            if job.validate {
                sequences.extend(greedy(&validation)?);
            }
            (Box::new(StoredGreedy { sequences }), serde_json::json!({}))
        }
        PolicyKind::Mfba => {
            let p = fit_mfba(&mut env, &train)?;
            let v = serde_json::json!({ "sequence": p.sequence });
            (Box::new(p), v)
        }
        PolicyKind::Leba => {
            let p = fit_leba(&mut env, &train)?;
            let v = serde_json::json!({ "sequence": p.sequence });
            (Box::new(p), v)
        }
        PolicyKind::Nn => {
            let p = NearestNeighbourPolicy::fit(&greedy(&train)?, &mut features)?;
            let v = serde_json::json!({ "memory": p.memory });
            (Box::new(p), v)
        }
        PolicyKind::DdqnL => {
            let config = &job.ddqn;
            let (hidden, layers) = (config.hidden, config.layers);
            let (p, report) = train_ddqn(
                config,
                &mut env,
                &train,
                &validation,
                &mut features,
                |d| LatentQNetwork::new(LATENT, hidden, layers, d),
                PolicyKind::DdqnL,
                &device,
                training_run,
            )?;
            ddqn_fitted(p, report, &job.out, progress, &mut training)?
        }
        PolicyKind::DdqnM => {
            let config = &job.ddqn;
            let graph = mesh_graph.clone().expect("ddqn_m has a mesh environment");
            let shape = GcnShape {
                layers: config.gcn_layers,
                hidden: config.hidden,
                shared: config.gcn_shared,
            };
            let (p, report) = train_ddqn(
                config,
                &mut env,
                &train,
                &validation,
                &mut features,
                |d| MeshQNetwork::new(graph.clone(), shape, d),
                PolicyKind::DdqnM,
                &device,
                training_run,
            )?;
            ddqn_fitted(p, report, &job.out, progress, &mut training)?
        }
        PolicyKind::Supervised => {
            let p = train_supervised(
                &job.supervised,
                &mut env,
                &train,
                &validation,
                &mut features,
                LATENT,
                &device,
                training_run,
            )?;
            for (t, net) in p.networks.iter().enumerate() {
                save_weights(net, &job.out.join(network_file(t)))?;
            }
            (Box::new(p), serde_json::json!({}))
        }
    };
    // Policies whose choices read the state's latent or mesh.
    let stateful = needs_ae || job.policy == PolicyKind::DdqnM;
    let mut play = |policy: &mut dyn Policy, objects: &[u64]| {
        let f: Option<&mut LatentFn> = if stateful { Some(&mut features) } else { None };
        evaluate_policy(policy, &mut env, objects, f)
    };
    progress(&format!("playing on {} test objects", test.len()));
    let (result, episodes) = play(policy.as_mut(), &test)?;
    let validation_result = if job.validate {
        Some(play(policy.as_mut(), &validation)?.0)
    } else {
        None
    };
    let seconds = start.elapsed().as_secs_f64();
    durable::write_file(
        &job.out.join("policy.json"),
        serde_json::to_string_pretty(&fitted)?.as_bytes(),
    )?;
    let report = PolicyReport {
        policy: result.policy,
        setting,
        // Relative to the run folder, like every run folder's paths.
        recon: activetouch_training::run::relative_to(&job.recon, &job.out)?,
        test: result,
        validation: validation_result,
        episodes,
        training,
        reconstructions_computed: env.computed,
        reconstructions_cached: env.cached,
        seconds,
        reconstructions_per_second: env.computed as f64 / seconds.max(1e-9),
    };
    folder.write_report(&report)?;
    Ok(report)
}

fn ddqn_line(report: &DdqnReport) -> String {
    format!(
        "DDQN {} episodes, {} updates, final ε {:.3}, late mean return {:.4}",
        report.episodes, report.updates, report.final_epsilon, report.late_return
    )
}

#[cfg(test)]
mod tests {
    use super::PolicyKind;
    use clap::ValueEnum;

    /// `name` (run folders, messages) spells every policy as `--policy`
    /// takes it.
    #[test]
    fn policy_names_are_the_command_lines() {
        let names: Vec<&str> = PolicyKind::value_variants()
            .iter()
            .map(|k| k.name())
            .collect();
        let clap: Vec<String> = PolicyKind::value_variants()
            .iter()
            .map(|k| k.to_possible_value().unwrap().get_name().to_string())
            .collect();
        assert_eq!(names, clap);
        assert_eq!(
            names,
            [
                "random",
                "even",
                "oracle",
                "mfba",
                "leba",
                "nn",
                "ddqn_l",
                "ddqn_m",
                "supervised"
            ]
        );
    }

    /// Reports (`report.json`, `results.json`) name a policy by its label,
    /// and read it back.
    #[test]
    fn policies_serialise_as_their_labels() {
        for k in PolicyKind::value_variants() {
            let json = serde_json::to_string(k).unwrap();
            assert_eq!(json, format!("\"{}\"", k.label()));
            assert_eq!(serde_json::from_str::<PolicyKind>(&json).unwrap(), *k);
        }
        let mut table = PolicyKind::TABLE_ORDER.to_vec();
        table.sort();
        let mut all = PolicyKind::value_variants().to_vec();
        all.sort();
        assert_eq!(table, all, "the table lists every policy once");
    }
}
