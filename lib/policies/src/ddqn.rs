//! DDQN over latents (DDQN_l, appendix C.4) and over meshes (DDQN_m). DDQN_l: the k-hot mask of taken
//! actions → 3 FC (ReLU) → 50, concatenated with the latents of the current
//! and of the initial prediction → L FC layers of width H (ReLU) → the 50
//! action values. Trained with a replay memory, a target network copied
//! every `target_every` updates, ε-greedy exploration with a per-step
//! decay, and the double-Q target
//! y = r + γ·(1 − done)·Q_target(s′, argmax over unused a′ of Q_online(s′, a′)).
//! DDQN_m (`MeshQNetwork`) reads the predicted mesh instead, through the
//! GCN of Table 7 (appendix C.4); both train with [`train_ddqn`].

use std::collections::VecDeque;

use activetouch_geometry::rng::{Rng, derive_seed_path, rng};
use activetouch_training::burn::optim::GradientsParams;
use activetouch_training::burn::store::ModuleSnapshot;
use activetouch_training::burn::tensor::{Device, Int, Tensor, TensorData};
use activetouch_training::device::seeded;
use activetouch_training::run::{
    RunFolder, TrainState, TrainingPoint, interrupt, load_checkpoint_model, load_optimizer,
    load_weights, save_checkpoint_model, save_optimizer, save_weights,
};
use anyhow::Result;
use rand::RngExt;
use serde::{Deserialize, Serialize};

use activetouch_recon::layers::{GcnShape, shares_no_feature};

use crate::environment::{ChamferSource, LatentFn, RewardNormalisation, reward};
use crate::policy::{BUDGET, Policy, PolicyKind, State};

pub(crate) mod networks;
pub use networks::*;

mod memory;
pub use memory::*;

/// DDQN_l's hyper-parameters (appendix C.4 defaults where it gives them).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct DdqnConfig {
    /// Training episodes (appendix: 500k).
    pub episodes: u64,
    /// Adam's learning rate.
    pub learning_rate: f64,
    /// Adam's ε (PyTorch's and the release's 1e-8).
    pub adam_epsilon: f64,
    /// Transitions per update (appendix, DDQN_l: 12).
    pub batch_size: usize,
    /// ε's factor per step, from 1 down to `epsilon_min` (appendix grid
    /// {0.999993, 0.999996}).
    pub epsilon_decay: f64,
    /// The floor ε decays to: exploration never falls below it.
    pub epsilon_min: f64,
    /// Discount γ (appendix grid {0.9, 0.99}).
    pub discount: f64,
    /// Hidden width H (appendix grid {35, 75, 100, 200}; DDQN_m's GCN:
    /// {100, 200}).
    pub hidden: usize,
    /// DDQN_l's hidden layers L (appendix grid {2, 3}).
    pub layers: usize,
    /// Replay memory size in transitions (appendix grid {100k, 300k}).
    pub memory: usize,
    /// Updates between copies of the online network into the target.
    pub target_every: u64,
    /// How a step's reward (the CD it removed) is normalised (appendix grid: by the initial CD or not).
    pub reward: RewardNormalisation,
    /// DDQN_m's GCN layers K (the appendix gives only its hidden width,
    /// `hidden`).
    pub gcn_layers: usize,
    /// C of DDQN_m's GCN: the share of a layer's features aggregated over neighbours.
    pub gcn_shared: f64,
    /// Episodes between checkpoints (networks, optimizer, replay memory,
    /// ε): a killed run resumed with `--resume` continues from the last one
    /// and ends with the same weights as an uninterrupted run.
    pub checkpoint_every: u64,
    /// Where the networks (and the reconstruction model the policy plays
    /// against) run; `--device` overrides it.
    #[serde(default)]
    pub device: activetouch_training::device::DeviceKind,
    /// The seed of the initial weights, the shuffles and every draw.
    pub seed: u64,
}

impl Default for DdqnConfig {
    fn default() -> Self {
        DdqnConfig {
            episodes: 500_000,
            learning_rate: 1e-3,
            adam_epsilon: activetouch_training::run::ADAM_EPSILON,
            batch_size: 12,
            epsilon_decay: 0.999993,
            epsilon_min: 0.05,
            discount: 0.99,
            hidden: 100,
            layers: 2,
            memory: 100_000,
            target_every: 1000,
            reward: RewardNormalisation::Initial,
            gcn_layers: 8,
            gcn_shared: 0.33,
            checkpoint_every: 5000,
            device: Default::default(),
            seed: 0,
        }
    }
}

impl activetouch_config::Validate for DdqnConfig {
    fn validate(&self, c: &mut activetouch_config::Checks) {
        use activetouch_config::limits::{MAX_BATCH, MAX_LAYERS, MAX_MEMORY, MAX_WIDTH};
        c.at_least("episodes", self.episodes, 1);
        c.positive_fraction("learning_rate", self.learning_rate);
        c.positive_fraction("adam_epsilon", self.adam_epsilon);
        c.between("batch_size", self.batch_size, 1, MAX_BATCH);
        c.positive_fraction("epsilon_decay", self.epsilon_decay);
        c.within("epsilon_min", self.epsilon_min, 0.0, 1.0);
        c.within("discount", self.discount, 0.0, 1.0);
        c.between("hidden", self.hidden, 1, MAX_WIDTH);
        c.between("layers", self.layers, 1, MAX_LAYERS);
        // The memory holds at least one batch (no value means "unlimited").
        c.between("memory", self.memory, self.batch_size.max(1), MAX_MEMORY);
        c.at_least("target_every", self.target_every, 1);
        // reward: an enum, checked by the parser.
        c.between("gcn_layers", self.gcn_layers, 1, MAX_LAYERS);
        // DDQN_m's GCN is `hidden` wide: `gcn_shared` must keep at least one
        // of its features aggregated.
        c.positive_fraction("gcn_shared", self.gcn_shared);
        c.rule(
            "gcn_shared",
            "must share at least one of the `hidden` features: round(gcn_shared × hidden) ≥ 1",
        );
        if shares_no_feature(self.gcn_shared, self.hidden) {
            c.fail(
                "gcn_shared",
                self.gcn_shared,
                &format!("must share at least one of the {} features", self.hidden),
            );
        }
        c.at_least("checkpoint_every", self.checkpoint_every, 1);
        activetouch_training::device::check(c, "device", self.device);
        // DDQN_l's fully connected layers (online and target network, the
        // online one with gradients and Adam's moments: 6 copies); DDQN_m's
        // GCN the same way over the chart sphere's vision vertices.
        let (h, l) = (self.hidden as f64, self.layers as f64);
        let latent = 6.0 * 4.0 * (l * h * h);
        let mesh = GcnShape {
            layers: self.gcn_layers,
            hidden: self.hidden,
            shared: self.gcn_shared,
        }
        .training_bytes(
            2 * self.batch_size,
            activetouch_recon::sphere::CHARTS * activetouch_recon::graph::SLOT_VERTICES,
        );
        c.fits_in_memory(
            &format!(
                "the networks ({} × {} wide, or DDQN_m's {}-layer GCN over {} meshes)",
                self.layers, self.hidden, self.gcn_layers, self.batch_size
            ),
            latent.max(mesh),
        );
    }
}

/// The greedy policy of a trained network.
pub struct DdqnPolicy<Q: QNetwork> {
    pub network: Q,
    pub device: Device,
    /// DDQN_l or DDQN_m.
    pub kind: PolicyKind,
}

/// The state vector of a state: its `latent` ∥ `initial_latent`.
fn state_vector(state: &State) -> Vec<f32> {
    state
        .latent
        .iter()
        .chain(state.initial_latent.iter())
        .flatten()
        .copied()
        .collect()
}

impl<Q: QNetwork> DdqnPolicy<Q> {
    fn values(&self, state: &State) -> Vec<f32> {
        let mask = state.taken_mask();
        let vector = state_vector(state);
        self.network
            .values(mask_tensor(&[&mask], &self.device), &[&vector])
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32 values")
    }
}

impl<Q: QNetwork> Policy for DdqnPolicy<Q> {
    fn kind(&self) -> PolicyKind {
        self.kind
    }
    fn choose(&mut self, state: &State) -> usize {
        // The highest value: the least negated one (f64::total_cmp of
        // negated values is the reverse order, so the same choice).
        let v = self.values(state);
        state.least_cost_unused(|a| -f64::from(v[a]))
    }
}

/// What training did.
#[derive(Clone, Debug, Serialize, Deserialize, schemars::JsonSchema)]
pub struct DdqnReport {
    /// Training episodes played.
    pub episodes: u64,
    /// Network updates made.
    pub updates: u64,
    /// ε at the end of training.
    pub final_epsilon: f64,
    /// Mean return of the last 10% of episodes.
    pub late_return: f64,
    /// With validation objects: the episode count of the network kept
    /// (the best on the validation split).
    #[serde(default)]
    pub best_episode: Option<u64>,
    #[serde(default)]
    /// The kept network's validation CD after 5 actions (% of the
    /// initial, the paper's measure).
    pub best_validation: Option<f64>,
}

/// Where training stands between episodes (`checkpoint/ddqn.json`; the
/// episode count is the run folder's `state.json`).
#[derive(Clone, Debug, Serialize, Deserialize, schemars::JsonSchema)]
struct DdqnProgress {
    epsilon: f64,
    updates: u64,
    /// The best validation score so far and the episode count of its
    /// network (`checkpoint/best.safetensors`).
    #[serde(default)]
    best: Option<(f64, u64)>,
}

/// The Q-network played greedily on `objects` (as the policy it will be):
/// CD after 5 actions as % of the initial CD, the paper's measure.
fn validation_score<Q: QNetwork>(
    network: &Q,
    source: &mut dyn ChamferSource,
    features: &mut LatentFn,
    objects: &[u64],
    kind: PolicyKind,
    device: &Device,
) -> Result<f64> {
    let mut policy = DdqnPolicy {
        network: network.clone(),
        device: device.clone(),
        kind,
    };
    let (result, _) =
        crate::evaluate::evaluate_policy(&mut policy, source, objects, Some(features))?;
    Ok(result.percent_of_initial[BUDGET])
}

/// Trains a DDQN on `objects` (episodes draw objects uniformly); the
/// states come from `features` (the latent for DDQN_l, [`mesh_state`] for
/// DDQN_m), the network from `network` on the training device. With a
/// `run`, a checkpoint is written every `checkpoint_every` episodes and a
/// resumed run continues from it (each episode draws from its own seeded
/// stream, so the result does not depend on where the run was cut). With
/// `validation` objects, the network is played greedily on them every
/// `checkpoint_every` episodes and at the end, and the best one is returned
/// (appendix C.4: "validation was regularly performed … to identify the
/// best models"); without, the last one.
#[allow(clippy::too_many_arguments)]
pub fn train_ddqn<Q: QNetwork + ModuleSnapshot>(
    config: &DdqnConfig,
    source: &mut dyn ChamferSource,
    objects: &[u64],
    validation: &[u64],
    features: &mut LatentFn,
    network: impl Fn(&Device) -> Q,
    kind: PolicyKind,
    device: &Device,
    run: Option<TrainingRun>,
) -> Result<(DdqnPolicy<Q>, DdqnReport)> {
    let name = kind.label();
    let ad = device.clone().autodiff();
    let mut online = seeded(&ad, config.seed, || network(&ad));
    let mut target = online.clone().valid();
    let mut optimizer = activetouch_training::run::adam(config.adam_epsilon);
    let mut memory: VecDeque<Transition> = VecDeque::with_capacity(config.memory.min(1 << 20));
    let mut epsilon = 1.0f64;
    let (mut updates, mut returns) = (0u64, Vec::new());
    let mut first_episode = 0;
    // The best network on the validation split: (score, episodes, network).
    let mut best: Option<(f64, u64, Q)> = None;
    if let Some(TrainingRun {
        folder,
        state: Some(state),
        ..
    }) = &run
    {
        let dir = folder.path("checkpoint");
        online = load_checkpoint_model(online, &dir.join("model.bpk"), name)?;
        let fresh = seeded(device, config.seed, || network(device));
        target = load_weights(fresh, &dir.join("target.safetensors"), name)?;
        optimizer = load_optimizer(optimizer, &dir.join("optimizer.bin"))?;
        let progress: DdqnProgress = read_json(&dir.join("ddqn.json"))?;
        (memory, returns) = read_memory(&dir.join("memory.safetensors"))?;
        (epsilon, updates) = (progress.epsilon, progress.updates);
        first_episode = state.epochs_done;
        if let Some((score, episodes)) = progress.best {
            let fresh = seeded(device, config.seed, || network(device));
            let network = load_weights(fresh, &dir.join("best.safetensors"), name)?;
            best = Some((score, episodes, network.valid()));
        }
    }
    let mut last_line = std::time::Instant::now();
    // (A line after 20 s without one even within one update: the paper
    // batch's first update can take longer than that on a loaded CPU.)
    let heartbeat = run.as_ref().map(|_| {
        activetouch_training::run::Heartbeat::start(name, std::time::Duration::from_secs(20))
    });
    if let Some(run) = &run {
        interrupt::training(&run.folder.dir, name);
        if first_episode > 0 {
            interrupt::checkpointed(format!("{first_episode} episodes"));
        }
    }
    for episode in first_episode..config.episodes {
        let mut r: Rng = rng(derive_seed_path(config.seed, &[0x6464716e, episode]));
        let object = objects[r.random_range(0..objects.len())];
        let initial_latent = features(object, &[])?;
        let mut state = State {
            object,
            actions: vec![],
            latent: Some(initial_latent.clone()),
            initial_latent: Some(initial_latent.clone()),
        };
        let initial = source.chamfer(object, &[])?;
        let mut current = initial;
        let mut total = 0.0;
        for step in 0..BUDGET {
            if let Some(h) = &heartbeat {
                h.at(format!(
                    "episode {} of {}, action {} of {BUDGET} ({updates} updates)",
                    episode + 1,
                    config.episodes,
                    step + 1
                ));
            }
            let latents = state_vector(&state);
            let mask = state.taken_mask();
            let unused = state.unused();
            let action = if r.random_range(0.0..1.0) < epsilon {
                unused[r.random_range(0..unused.len())]
            } else {
                let v: Vec<f32> = online
                    .valid()
                    .values(mask_tensor(&[&mask], device), &[&latents])
                    .into_data()
                    .try_to_vec::<f32>()
                    .expect("f32");
                *unused
                    .iter()
                    .max_by(|&&a, &&b| v[a].total_cmp(&v[b]).then(b.cmp(&a)))
                    .expect("unused")
            };
            state.actions.push(action);
            let next = source.chamfer(object, &state.actions)?;
            let rew = reward(initial, current, next, config.reward) as f32;
            total += rew as f64;
            current = next;
            let done = step + 1 == BUDGET;
            if !done {
                state.latent = Some(features(object, &state.actions)?);
            }
            let next_latents = state_vector(&state);
            if memory.len() == config.memory {
                memory.pop_front();
            }
            memory.push_back(Transition {
                mask,
                latents,
                action,
                reward: rew,
                next_mask: state.taken_mask(),
                next_latents,
                done,
            });
            epsilon = (epsilon * config.epsilon_decay).max(config.epsilon_min);
            if memory.len() >= config.batch_size {
                let batch: Vec<&Transition> = (0..config.batch_size)
                    .map(|_| &memory[r.random_range(0..memory.len())])
                    .collect();
                let nm = mask_tensor(
                    &batch.iter().map(|t| &t.next_mask).collect::<Vec<_>>(),
                    device,
                );
                let next_states: Vec<&[f32]> =
                    batch.iter().map(|t| t.next_latents.as_slice()).collect();
                let online_next: Vec<f32> = online
                    .valid()
                    .values(nm.clone(), &next_states)
                    .into_data()
                    .try_to_vec::<f32>()
                    .expect("f32");
                let target_next: Vec<f32> = target
                    .values(nm, &next_states)
                    .into_data()
                    .try_to_vec::<f32>()
                    .expect("f32");
                let y = double_q_targets(&batch, &online_next, &target_next, config.discount);
                let m = mask_tensor(&batch.iter().map(|t| &t.mask).collect::<Vec<_>>(), &ad);
                let states: Vec<&[f32]> = batch.iter().map(|t| t.latents.as_slice()).collect();
                let b = batch.len();
                let actions: Vec<i64> = batch.iter().map(|t| t.action as i64).collect();
                let idx = Tensor::<2, Int>::from_data(TensorData::new(actions, [b, 1]), &ad);
                let q = online.values(m, &states).gather(1, idx);
                let y = Tensor::<2>::from_data(TensorData::new(y, [b, 1]), &ad);
                let loss = (q - y).powf_scalar(2.0).mean();
                TrainingPoint {
                    what: name,
                    epoch: episode,
                    step: step as u64,
                    unit: "episode",
                    learning_rate: config.learning_rate,
                }
                .check_loss(loss.clone().into_scalar::<f32>() as f64)?;
                let grads = GradientsParams::from_grads(loss.backward(), &online);
                online = optimizer.step(config.learning_rate, online, grads);
                updates += 1;
                interrupt::crash_point("update");
                if updates % config.target_every.max(1) == 0 {
                    target = online.clone().valid();
                }
            }
        }
        returns.push(total);
        let done = episode + 1;
        let at_checkpoint = done % config.checkpoint_every == 0 || done == config.episodes;
        let point = TrainingPoint {
            what: name,
            epoch: episode,
            step: BUDGET as u64,
            unit: "episode",
            learning_rate: config.learning_rate,
        };
        if at_checkpoint {
            point.check_weights(&online)?;
        }
        if at_checkpoint && !validation.is_empty() {
            let current = online.valid();
            let score = validation_score(&current, source, features, validation, kind, device)?;
            point.check_validation(score)?;
            if best.as_ref().is_none_or(|(b, _, _)| score < *b) {
                best = Some((score, done, current));
            }
            interrupt::crash_point("validated");
        }
        if let Some(run) = &run
            && at_checkpoint
        {
            let state = TrainState {
                epochs_done: done,
                best_validation_loss: 0.0,
                best_epoch: episode,
                epochs_since_best: 0,
                steps_done: 0,
            };
            run.folder.checkpoint(&state, |dir| {
                save_checkpoint_model(&online, &dir.join("model.bpk"))?;
                save_weights(&target, &dir.join("target.safetensors"))?;
                save_optimizer(&optimizer, &dir.join("optimizer.bin"))?;
                if let Some((_, _, network)) = &best {
                    save_weights(network, &dir.join("best.safetensors"))?;
                }
                write_file(
                    &dir.join("ddqn.json"),
                    serde_json::to_string_pretty(&DdqnProgress {
                        epsilon,
                        updates,
                        best: best.as_ref().map(|(s, e, _)| (*s, *e)),
                    })?
                    .as_bytes(),
                )?;
                write_memory(&dir.join("memory.safetensors"), &memory, &returns)
            })?;
            interrupt::checkpointed(format!("{done} episodes"));
            if run.stop_after.is_some_and(|s| done >= s) {
                break;
            }
        }
        // A line at each checkpoint, and at least every 20 s between.
        if let Some(run) = &run
            && (at_checkpoint || last_line.elapsed().as_secs() >= 20)
        {
            last_line = std::time::Instant::now();
            heartbeat.iter().for_each(|h| h.printed());
            let (tail, late) = late_return(&returns);
            (run.progress)(&format!(
                "{name}: episode {done} of {}: ε {epsilon:.3}, {updates} updates, mean return of \
                 the last {tail} episodes {late:.4}{}",
                config.episodes,
                match &best {
                    Some((score, episodes, _)) => format!(
                        ", best validation CD after 5 actions {score:.2}% of none (episode {episodes})"
                    ),
                    None => String::new(),
                }
            ));
        }
    }
    let (_, late_return) = late_return(&returns);
    let (network, best_episode, best_validation) = match best {
        Some((score, episodes, network)) => (network, Some(episodes), Some(score)),
        None => (online.valid(), None, None),
    };
    Ok((
        DdqnPolicy {
            network,
            device: device.clone(),
            kind,
        },
        DdqnReport {
            episodes: returns.len() as u64,
            updates,
            final_epsilon: epsilon,
            late_return,
            best_episode,
            best_validation,
        },
    ))
}

/// The episodes of the last tenth of `returns` (at least one) and their
/// mean return.
fn late_return(returns: &[f64]) -> (usize, f64) {
    let tail = (returns.len() / 10).max(1).min(returns.len());
    let sum: f64 = returns[returns.len() - tail..].iter().sum();
    (tail, sum / tail.max(1) as f64)
}

/// A trainer's run folder: where checkpoints go, the state a resumed run
/// starts from ([`RunFolder::open`]), (for tests) where to stop as a
/// killed run would, and where a line goes at each checkpoint.
pub struct TrainingRun<'a> {
    pub folder: &'a RunFolder,
    pub state: Option<TrainState>,
    pub stop_after: Option<u64>,
    pub progress: &'a dyn Fn(&str),
}

/// Whether two safetensors files hold the same tensors, bit for bit (their
/// headers' metadata may be ordered differently).
#[cfg(test)]
pub(crate) fn same_tensors(a: &std::path::Path, b: &std::path::Path) -> bool {
    let (a, b) = (std::fs::read(a).unwrap(), std::fs::read(b).unwrap());
    let (a, b) = (
        safetensors::SafeTensors::deserialize(&a).unwrap(),
        safetensors::SafeTensors::deserialize(&b).unwrap(),
    );
    let mut names = a.names();
    names.sort();
    let mut other = b.names();
    other.sort();
    names == other
        && names
            .iter()
            .all(|n| a.tensor(n).unwrap().data() == b.tensor(n).unwrap().data())
}

#[cfg(test)]
mod tests;
