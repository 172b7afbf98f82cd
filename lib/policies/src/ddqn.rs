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
use activetouch_learning::burn;
use activetouch_learning::burn::module::Module;
use activetouch_learning::burn::nn::Linear;
use activetouch_learning::burn::optim::GradientsParams;
use activetouch_learning::burn::store::ModuleSnapshot;
use activetouch_learning::burn::tensor::activation::relu;
use activetouch_learning::burn::tensor::{Device, Int, Tensor, TensorData};
use activetouch_learning::device::seeded;
use activetouch_learning::mlp::{forward_mlp, mlp};
use activetouch_learning::run::{
    RunFolder, TrainState, load_checkpoint_model, load_optimizer, load_weights,
    save_checkpoint_model, save_optimizer, save_weights,
};
use anyhow::{Context, Result};
use rand::RngExt;
use serde::{Deserialize, Serialize};

use activetouch_learning::recon::graph::{BatchGraph, MeshGraph, SLOT_VERTICES};
use activetouch_learning::recon::layers::{
    GcnShape, MASK_EMPTY, MASK_TOUCH, MaskEmbedding, PositionalEmbedding, ZnGcn, shares_no_feature,
};
use activetouch_learning::recon::model::mask_classes;

use crate::environment::{ChamferSource, LatentFn, RewardNormalisation, reward};
use crate::policy::{ACTIONS, BUDGET, Policy, State};

/// DDQN_l's hyper-parameters (appendix C.4 defaults where it gives them).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DdqnConfig {
    /// Appendix: 500k.
    pub episodes: u64,
    pub learning_rate: f64,
    /// Adam's ε (PyTorch's and the release's 1e-8).
    pub adam_epsilon: f64,
    /// Appendix (DDQN_l): 12.
    pub batch_size: usize,
    /// Appendix grid {0.999993, 0.999996}, per step.
    pub epsilon_decay: f64,
    pub epsilon_min: f64,
    /// Appendix grid {0.9, 0.99}.
    pub discount: f64,
    /// Appendix grid H {35, 75, 100, 200}, L {2, 3}.
    pub hidden: usize,
    pub layers: usize,
    /// Appendix grid {100k, 300k} transitions.
    pub memory: usize,
    /// Updates between copies of the online network into the target.
    pub target_every: u64,
    pub reward: RewardNormalisation,
    /// DDQN_m's GCN: layers and shared share (the appendix gives only the
    /// hidden width, `hidden`, grid {100, 200}).
    pub gcn_layers: usize,
    pub gcn_shared: f64,
    /// Episodes between checkpoints (networks, optimizer, replay memory,
    /// ε): a killed run resumed with `--resume` continues from the last one
    /// and ends with the same weights as an uninterrupted run.
    pub checkpoint_every: u64,
    pub seed: u64,
}

impl Default for DdqnConfig {
    fn default() -> Self {
        DdqnConfig {
            episodes: 500_000,
            learning_rate: 1e-3,
            adam_epsilon: activetouch_learning::run::ADAM_EPSILON,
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
            seed: 0,
        }
    }
}

impl activetouch_config::Validate for DdqnConfig {
    fn validate(&self, c: &mut activetouch_config::Checks) {
        c.at_least("episodes", self.episodes, 1);
        c.positive("learning_rate", self.learning_rate);
        c.positive("adam_epsilon", self.adam_epsilon);
        c.at_least("batch_size", self.batch_size, 1);
        c.within_open_below("epsilon_decay", self.epsilon_decay, 0.0, 1.0);
        c.within("epsilon_min", self.epsilon_min, 0.0, 1.0);
        c.within("discount", self.discount, 0.0, 1.0);
        c.at_least("hidden", self.hidden, 1);
        c.at_least("layers", self.layers, 1);
        // The memory holds at least one batch (no value means "unlimited").
        c.at_least("memory", self.memory, self.batch_size.max(1));
        c.at_least("target_every", self.target_every, 1);
        // reward: an enum, checked by the parser.
        c.at_least("gcn_layers", self.gcn_layers, 1);
        // DDQN_m's GCN is `hidden` wide: `gcn_shared` must keep at least one
        // of its features aggregated.
        c.within_open_below("gcn_shared", self.gcn_shared, 0.0, 1.0);
        if shares_no_feature(self.gcn_shared, self.hidden) {
            c.fail(
                "gcn_shared",
                self.gcn_shared,
                &format!("must share at least one of the {} features", self.hidden),
            );
        }
        c.at_least("checkpoint_every", self.checkpoint_every, 1);
    }
}

#[derive(Module, Debug)]
pub struct LatentQNetwork {
    action: Vec<Linear>,
    value: Vec<Linear>,
}

impl LatentQNetwork {
    pub fn new(latent: usize, hidden: usize, layers: usize, device: &Device) -> Self {
        let action = mlp(&[ACTIONS, 50, 50, 50], device);
        let mut widths = vec![50 + 2 * latent];
        widths.extend(std::iter::repeat_n(hidden, layers));
        widths.push(ACTIONS);
        let value = mlp(&widths, device);
        LatentQNetwork { action, value }
    }

    /// Values [B, 50] of masks [B, 50] (1 = taken) and latents [B, 2·L]
    /// (current ∥ initial).
    pub fn forward(&self, masks: Tensor<2>, latents: Tensor<2>) -> Tensor<2> {
        let a = relu(forward_mlp(&self.action, masks));
        forward_mlp(&self.value, Tensor::cat(vec![a, latents], 1))
    }
}

/// A Q-network over states given as float vectors (the state's `latent`
/// ∥ `initial_latent`, whatever a network reads from them).
pub trait QNetwork: Module + Clone {
    /// Values [B, 50] of masks [B, 50] (1 = taken) and states.
    fn values(&self, masks: Tensor<2>, states: &[&[f32]]) -> Tensor<2>;
}

impl QNetwork for LatentQNetwork {
    fn values(&self, masks: Tensor<2>, states: &[&[f32]]) -> Tensor<2> {
        let device = masks.device();
        let width = states[0].len();
        let l: Vec<f32> = states.iter().flat_map(|s| s.iter().copied()).collect();
        let latents = Tensor::<2>::from_data(TensorData::new(l, [states.len(), width]), &device);
        self.forward(masks, latents)
    }
}

/// DDQN_m's network (appendix C.4): the k-hot mask → 3 FC → 100 (the
/// action embedding, given to every vertex), the mask embedding (100) and
/// the positional embedding (γ(p) → 3 FC → 100) concatenated per vertex →
/// the GCN of Table 7 → 50 per vertex → max over the mesh's vertices → the
/// 50 action values. Its state vector is the predicted mesh (see
/// [`mesh_state`]).
#[derive(Module, Debug)]
pub struct MeshQNetwork {
    action: Vec<Linear>,
    mask: MaskEmbedding,
    positional: PositionalEmbedding,
    gcn: ZnGcn,
    #[module(skip)]
    graph: MeshGraph,
}

/// DDQN_m's state vector: the predicted vertices (V × 3) followed by the
/// slot classes (K, as floats), then the same for the initial prediction.
pub fn mesh_state(vertices: &[f32], slot_classes: &[i64]) -> Vec<f32> {
    vertices
        .iter()
        .copied()
        .chain(slot_classes.iter().map(|&c| c as f32))
        .collect()
}

impl MeshQNetwork {
    pub fn new(graph: MeshGraph, gcn: GcnShape, device: &Device) -> Self {
        MeshQNetwork {
            action: mlp(&[ACTIONS, 100, 100, 100], device),
            mask: MaskEmbedding::new(100, device),
            positional: PositionalEmbedding::new(100, device),
            gcn: ZnGcn::new(300, 50, gcn, device),
            graph,
        }
    }
}

impl QNetwork for MeshQNetwork {
    fn values(&self, masks: Tensor<2>, states: &[&[f32]]) -> Tensor<2> {
        let device = masks.device();
        let (v, k) = (self.graph.vertices(), self.graph.slots);
        let b = states.len();
        let mut vertices = Vec::with_capacity(b * v * 3);
        let mut classes = Vec::with_capacity(b);
        let mut present = vec![0.0f32; b * v];
        for (i, s) in states.iter().enumerate() {
            vertices.extend_from_slice(&s[..v * 3]);
            let c: Vec<i64> = s[v * 3..v * 3 + k].iter().map(|&x| x as i64).collect();
            present[i * v..i * v + self.graph.vision_vertices].fill(1.0);
            for (slot, &class) in c.iter().enumerate() {
                if class == MASK_TOUCH {
                    let at = i * v + self.graph.vision_vertices + slot * SLOT_VERTICES;
                    present[at..at + SLOT_VERTICES].fill(1.0);
                }
            }
            classes.push(c);
        }
        let filled: Vec<Vec<bool>> = classes
            .iter()
            .map(|c| c.iter().map(|&x| x != MASK_EMPTY).collect())
            .collect();
        let graph = BatchGraph::new(&self.graph, &filled, false, &device);
        let points = Tensor::<3>::from_data(TensorData::new(vertices, [b, v, 3]), &device);
        let action: Tensor<3> = relu(forward_mlp(&self.action, masks))
            .unsqueeze_dim::<3>(1)
            .repeat_dim(1, v);
        let features = Tensor::cat(
            vec![
                action,
                self.mask
                    .forward(mask_classes(&self.graph, &classes, &device)),
                self.positional.forward(points),
            ],
            2,
        );
        let per_vertex = self.gcn.forward(features, &graph);
        let present = Tensor::<3>::from_data(TensorData::new(present, [b, v, 1]), &device);
        let pooled: Tensor<3> = (per_vertex + (present - 1.0).mul_scalar(1e6)).max_dim(1);
        pooled.reshape([b, ACTIONS])
    }
}

/// One stored step.
#[derive(Clone, Debug, PartialEq)]
pub struct Transition {
    pub mask: [bool; ACTIONS],
    pub latents: Vec<f32>,
    pub action: usize,
    pub reward: f32,
    pub next_mask: [bool; ACTIONS],
    pub next_latents: Vec<f32>,
    pub done: bool,
}

/// Double-Q targets: for each transition, r + γ·(1 − done)·Q_target(s′, a*)
/// with a* the unused action of the highest online value at s′.
pub fn double_q_targets(
    transitions: &[&Transition],
    online_next: &[f32],
    target_next: &[f32],
    discount: f64,
) -> Vec<f32> {
    transitions
        .iter()
        .enumerate()
        .map(|(i, t)| {
            if t.done {
                return t.reward;
            }
            let row = &online_next[i * ACTIONS..(i + 1) * ACTIONS];
            let best = (0..ACTIONS)
                .filter(|&a| !t.next_mask[a])
                .max_by(|&a, &b| row[a].total_cmp(&row[b]).then(b.cmp(&a)))
                .expect("an unused action");
            t.reward + (discount as f32) * target_next[i * ACTIONS + best]
        })
        .collect()
}

fn mask_values(mask: &[bool; ACTIONS]) -> impl Iterator<Item = f32> + '_ {
    mask.iter().map(|&m| m as u8 as f32)
}

fn mask_tensor(masks: &[&[bool; ACTIONS]], device: &Device) -> Tensor<2> {
    let m: Vec<f32> = masks.iter().flat_map(|m| mask_values(m)).collect();
    Tensor::<2>::from_data(TensorData::new(m, [masks.len(), ACTIONS]), device)
}

/// The greedy policy of a trained network.
pub struct DdqnPolicy<Q: QNetwork> {
    pub network: Q,
    pub device: Device,
    pub name: String,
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
    fn name(&self) -> &str {
        &self.name
    }
    fn choose(&mut self, state: &State) -> usize {
        let v = self.values(state);
        state
            .unused()
            .into_iter()
            .max_by(|&a, &b| v[a].total_cmp(&v[b]).then(b.cmp(&a)))
            .expect("an unused action")
    }
}

/// What training did.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct DdqnReport {
    pub episodes: u64,
    pub updates: u64,
    pub final_epsilon: f64,
    /// Mean return of the last 10% of episodes.
    pub late_return: f64,
    /// With validation objects: the episode count of the network kept
    /// (the best on the validation split) and its validation CD after 5
    /// actions (% of the initial, the paper's measure).
    #[serde(default)]
    pub best_episode: Option<u64>,
    #[serde(default)]
    pub best_validation: Option<f64>,
}

/// Where training stands between episodes (`checkpoint/ddqn.json`; the
/// episode count is the run folder's `state.json`).
#[derive(Clone, Debug, Serialize, Deserialize)]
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
    device: &Device,
) -> Result<f64> {
    let mut policy = DdqnPolicy {
        network: network.clone(),
        device: device.clone(),
        name: "validation".into(),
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
    name: &str,
    device: &Device,
    run: Option<TrainingRun>,
) -> Result<(DdqnPolicy<Q>, DdqnReport)> {
    let ad = device.clone().autodiff();
    let mut online = seeded(&ad, config.seed, || network(&ad));
    let mut target = online.clone().valid();
    let mut optimizer = activetouch_learning::run::adam(config.adam_epsilon);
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
                let grads = GradientsParams::from_grads(loss.backward(), &online);
                online = optimizer.step(config.learning_rate, online, grads);
                updates += 1;
                if updates % config.target_every.max(1) == 0 {
                    target = online.clone().valid();
                }
            }
        }
        returns.push(total);
        let done = episode + 1;
        let at_checkpoint = done % config.checkpoint_every == 0 || done == config.episodes;
        if at_checkpoint && !validation.is_empty() {
            let current = online.valid();
            let score = validation_score(&current, source, features, validation, device)?;
            if best.as_ref().is_none_or(|(b, _, _)| score < *b) {
                best = Some((score, done, current));
            }
        }
        if let Some(run) = &run
            && at_checkpoint
        {
            let state = TrainState {
                epochs_done: done,
                best_validation_loss: 0.0,
                best_epoch: episode,
                epochs_since_best: 0,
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
            if run.stop_after.is_some_and(|s| done >= s) {
                break;
            }
        }
    }
    let tail = (returns.len() / 10).max(1);
    let late_return = returns[returns.len() - tail..].iter().sum::<f64>() / tail as f64;
    let (network, best_episode, best_validation) = match best {
        Some((score, episodes, network)) => (network, Some(episodes), Some(score)),
        None => (online.valid(), None, None),
    };
    Ok((
        DdqnPolicy {
            network,
            device: device.clone(),
            name: name.into(),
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

/// A trainer's run folder: where checkpoints go, the state a resumed run
/// starts from ([`RunFolder::open`]), and (for tests) where to stop as a
/// killed run would.
pub struct TrainingRun<'a> {
    pub folder: &'a RunFolder,
    pub state: Option<TrainState>,
    pub stop_after: Option<u64>,
}

pub(crate) fn write_file(path: &std::path::Path, bytes: &[u8]) -> Result<()> {
    std::fs::write(path, bytes).with_context(|| format!("cannot write {}", path.display()))
}

pub(crate) fn read_json<T: serde::de::DeserializeOwned>(path: &std::path::Path) -> Result<T> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}: not a valid state", path.display()))
}

/// The replay memory and the episode returns as safetensors (one row per
/// transition: masks, states, actions, rewards, next masks, next states,
/// done flags).
fn write_memory(
    path: &std::path::Path,
    memory: &VecDeque<Transition>,
    returns: &[f64],
) -> Result<()> {
    use safetensors::tensor::{Dtype, TensorView};
    let n = memory.len();
    let width = memory.front().map_or(0, |t| t.latents.len());
    let masks = |f: fn(&Transition) -> &[bool; ACTIONS]| -> Vec<u8> {
        memory
            .iter()
            .flat_map(|t| f(t).iter().map(|&m| m as u8))
            .collect()
    };
    let floats = |f: fn(&Transition) -> &[f32]| -> Vec<u8> {
        memory
            .iter()
            .flat_map(|t| f(t).iter().flat_map(|x| x.to_le_bytes()))
            .collect()
    };
    let columns: Vec<(&str, Dtype, Vec<usize>, Vec<u8>)> = vec![
        ("mask", Dtype::U8, vec![n, ACTIONS], masks(|t| &t.mask)),
        ("state", Dtype::F32, vec![n, width], floats(|t| &t.latents)),
        (
            "action",
            Dtype::I64,
            vec![n],
            memory
                .iter()
                .flat_map(|t| (t.action as i64).to_le_bytes())
                .collect(),
        ),
        (
            "reward",
            Dtype::F32,
            vec![n],
            memory.iter().flat_map(|t| t.reward.to_le_bytes()).collect(),
        ),
        (
            "next_mask",
            Dtype::U8,
            vec![n, ACTIONS],
            masks(|t| &t.next_mask),
        ),
        (
            "next_state",
            Dtype::F32,
            vec![n, width],
            floats(|t| &t.next_latents),
        ),
        (
            "done",
            Dtype::U8,
            vec![n],
            memory.iter().map(|t| t.done as u8).collect(),
        ),
        (
            "returns",
            Dtype::F64,
            vec![returns.len()],
            returns.iter().flat_map(|x| x.to_le_bytes()).collect(),
        ),
    ];
    let views = columns
        .iter()
        .map(|(name, dtype, shape, bytes)| {
            Ok((*name, TensorView::new(*dtype, shape.clone(), bytes)?))
        })
        .collect::<Result<Vec<_>, safetensors::SafeTensorError>>()
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    safetensors::serialize_to_file(views, None, path)
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))
}

/// Reads what [`write_memory`] wrote; a file whose columns do not have
/// the layout `write_memory` gives them (names, types, shapes, one row per
/// transition, actions below 50) is a clear error, never an out-of-bounds
/// read.
fn read_memory(path: &std::path::Path) -> Result<(VecDeque<Transition>, Vec<f64>)> {
    use safetensors::tensor::Dtype;
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let bad = |what: String| anyhow::anyhow!("{}: not a replay memory: {what}", path.display());
    let file = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| bad(e.to_string()))?;
    let column = |name: &str, dtype: Dtype, rank: usize| -> Result<(Vec<usize>, &[u8])> {
        let t = file.tensor(name).map_err(|e| bad(e.to_string()))?;
        if t.dtype() != dtype || t.shape().len() != rank {
            return Err(bad(format!(
                "column {name} is {:?} {:?}, expected {dtype:?} of rank {rank}",
                t.dtype(),
                t.shape()
            )));
        }
        Ok((t.shape().to_vec(), t.data()))
    };
    let f32s = |b: &[u8]| -> Vec<f32> {
        b.chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
            .collect()
    };
    let (shape, state) = column("state", Dtype::F32, 2)?;
    let (n, width) = (shape[0], shape[1]);
    let expect = |name: &str, got: &[usize], want: &[usize]| -> Result<()> {
        if got != want {
            return Err(bad(format!(
                "column {name} has shape {got:?}, expected {want:?} (one row per transition)"
            )));
        }
        Ok(())
    };
    let (s, next_state) = column("next_state", Dtype::F32, 2)?;
    expect("next_state", &s, &[n, width])?;
    let (s, mask) = column("mask", Dtype::U8, 2)?;
    expect("mask", &s, &[n, ACTIONS])?;
    let (s, next_mask) = column("next_mask", Dtype::U8, 2)?;
    expect("next_mask", &s, &[n, ACTIONS])?;
    let (s, action) = column("action", Dtype::I64, 1)?;
    expect("action", &s, &[n])?;
    let (s, reward) = column("reward", Dtype::F32, 1)?;
    expect("reward", &s, &[n])?;
    let (s, done) = column("done", Dtype::U8, 1)?;
    expect("done", &s, &[n])?;
    let (_, returns) = column("returns", Dtype::F64, 1)?;
    let (state, next_state, reward) = (f32s(state), f32s(next_state), f32s(reward));
    let actions: Vec<i64> = action
        .chunks_exact(8)
        .map(|c| i64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect();
    if let Some(a) = actions.iter().find(|&&a| !(0..ACTIONS as i64).contains(&a)) {
        return Err(bad(format!(
            "action {a} is not one of the {ACTIONS} actions"
        )));
    }
    let to_mask = |m: &[u8]| -> [bool; ACTIONS] { std::array::from_fn(|a| m[a] != 0) };
    let memory = (0..n)
        .map(|i| Transition {
            mask: to_mask(&mask[i * ACTIONS..]),
            latents: state[i * width..(i + 1) * width].to_vec(),
            action: actions[i] as usize,
            reward: reward[i],
            next_mask: to_mask(&next_mask[i * ACTIONS..]),
            next_latents: next_state[i * width..(i + 1) * width].to_vec(),
            done: done[i] != 0,
        })
        .collect();
    let returns = returns
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect();
    Ok((memory, returns))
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
mod tests {
    use super::*;
    use crate::environment::play_with_latents;

    fn transition(reward: f32, done: bool, taken: &[usize]) -> Transition {
        let mut next_mask = [false; ACTIONS];
        for &a in taken {
            next_mask[a] = true;
        }
        Transition {
            mask: [false; ACTIONS],
            latents: vec![],
            action: 0,
            reward,
            next_mask,
            next_latents: vec![],
            done,
        }
    }

    /// By hand: online values at s′ are highest for action 3, but 3 is
    /// taken, so a* = 5 (the next highest); the target network's value of 5
    /// is 0.4: y = 0.5 + 0.9·0.4 = 0.86. A terminal transition's target is
    /// its reward.
    /// A replay memory read back equals what was written; a truncated,
    /// garbage or inconsistent one is a clear error naming the file (never
    /// an out-of-bounds read).
    #[test]
    fn a_damaged_replay_memory_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("memory.safetensors");
        let mut memory = VecDeque::new();
        for i in 0..5 {
            let mut t = transition(i as f32, i == 4, &[i, 7]);
            t.latents = vec![i as f32; 3];
            t.next_latents = vec![-(i as f32); 3];
            t.action = i;
            memory.push_back(t);
        }
        write_memory(&path, &memory, &[1.0, 2.0]).unwrap();
        let (back, returns) = read_memory(&path).unwrap();
        assert_eq!(back, memory);
        assert_eq!(returns, [1.0, 2.0]);
        let bytes = std::fs::read(&path).unwrap();
        let damaged = dir.path().join("damaged.safetensors");
        let mut cases: Vec<(&str, Vec<u8>)> = vec![
            ("truncated", bytes[..bytes.len() / 2].to_vec()),
            ("garbage", b"not a replay memory at all".to_vec()),
            ("empty", Vec::new()),
        ];
        // Valid safetensors whose columns disagree: one row fewer of actions.
        {
            use safetensors::tensor::{Dtype, TensorView};
            let file = safetensors::SafeTensors::deserialize(&bytes).unwrap();
            let mut views = Vec::new();
            for name in file.names() {
                let t = file.tensor(name).unwrap();
                let (shape, data) = if name == "action" {
                    (vec![4], &t.data()[..32])
                } else {
                    (t.shape().to_vec(), t.data())
                };
                views.push((
                    name.to_string(),
                    TensorView::new(t.dtype(), shape, data).unwrap(),
                ));
            }
            cases.push(("short column", safetensors::serialize(views, None).unwrap()));
            let _ = Dtype::U8;
        }
        for (what, b) in cases {
            std::fs::write(&damaged, b).unwrap();
            let e = read_memory(&damaged).unwrap_err().to_string();
            assert!(
                e.contains("damaged.safetensors") && e.contains("not a replay memory"),
                "{what}: {e}"
            );
        }
    }

    #[test]
    fn the_double_q_target_equals_a_hand_computation() {
        let mut online = vec![0.0f32; 2 * ACTIONS];
        online[3] = 2.0;
        online[5] = 1.0;
        online[9] = 0.5;
        let mut target = vec![0.0f32; 2 * ACTIONS];
        target[3] = 10.0;
        target[5] = 0.4;
        target[9] = 7.0;
        let t = [transition(0.5, false, &[3]), transition(-0.2, true, &[])];
        let y = double_q_targets(&[&t[0], &t[1]], &online, &target, 0.9);
        assert!((y[0] - 0.86).abs() < 1e-6, "{}", y[0]);
        assert_eq!(y[1], -0.2);
    }

    /// DDQN_m's values: 50 per state, and vertices of empty slots (at the
    /// origin) do not take part in the max.
    #[test]
    fn the_mesh_network_gives_50_values_per_state() {
        use activetouch_learning::recon::sphere::ChartSphere;
        let device = Device::flex();
        let graph = MeshGraph::new(&ChartSphere::with(12, 0.25), 2);
        // (Seeded under the process-wide lock like every initialisation
        // here, so that it does not draw from another test's stream.)
        let net = seeded(&device, 1, || {
            MeshQNetwork::new(
                graph.clone(),
                GcnShape {
                    layers: 3,
                    hidden: 16,
                    shared: 0.33,
                },
                &device,
            )
        });
        let vertices: Vec<f32> = graph.initial.iter().flatten().copied().collect();
        let touched = mesh_state(&vertices, &[MASK_TOUCH, MASK_EMPTY]);
        let empty = mesh_state(&vertices, &[MASK_EMPTY, MASK_EMPTY]);
        let masks = mask_tensor(&[&[false; ACTIONS], &[false; ACTIONS]], &device);
        let v = net.values(masks, &[&touched, &empty]);
        assert_eq!(v.dims(), [2, ACTIONS]);
        let values: Vec<f32> = v.into_data().try_to_vec::<f32>().unwrap();
        assert!(values.iter().all(|x| x.is_finite() && x.abs() < 1e5));
    }

    /// A toy table where action 17 always lowers the CD most: DDQN_l learns
    /// to take it first.
    #[test]
    fn ddqn_learns_the_always_best_action() {
        use crate::toys::AlwaysBest as Toy;
        let config = DdqnConfig {
            episodes: 800,
            epsilon_decay: 0.995,
            batch_size: 16,
            hidden: 32,
            target_every: 50,
            memory: 2000,
            discount: 0.9,
            ..Default::default()
        };
        let device = Device::flex();
        let mut latent =
            |o: u64, _: &[usize]| -> Result<Vec<f32>> { Ok(vec![o as f32 * 0.1, 1.0]) };
        let (mut policy, report) = train_ddqn(
            &config,
            &mut Toy,
            &[0, 1, 2],
            &[],
            &mut latent,
            |d| LatentQNetwork::new(2, 32, 2, d),
            "DDQN_l",
            &device,
            None,
        )
        .unwrap();
        assert!(report.updates > 1000);
        for object in 0..3 {
            let e = play_with_latents(&mut policy, &mut Toy, object, Some(&mut latent)).unwrap();
            assert_eq!(e.actions[0], 17, "{:?}", e.actions);
        }
    }

    /// The same toy for DDQN_m: the mesh network (a small GCN over a small
    /// chart sphere, the state's mesh the sphere itself) learns to take
    /// action 17 first.
    #[test]
    fn ddqn_m_learns_the_always_best_action() {
        use crate::toys::AlwaysBest as Toy;
        use activetouch_learning::recon::sphere::ChartSphere;
        let graph = MeshGraph::new(&ChartSphere::with(6, 0.25), 1);
        let vertices: Vec<f32> = graph.initial.iter().flatten().copied().collect();
        let config = DdqnConfig {
            episodes: 300,
            epsilon_decay: 0.99,
            batch_size: 8,
            hidden: 16,
            target_every: 25,
            memory: 1000,
            discount: 0.9,
            ..Default::default()
        };
        let device = Device::flex();
        let mut mesh = |_: u64, a: &[usize]| -> Result<Vec<f32>> {
            let class = if a.is_empty() { MASK_EMPTY } else { MASK_TOUCH };
            Ok(mesh_state(&vertices, &[class]))
        };
        let shape = GcnShape {
            layers: 2,
            hidden: 16,
            shared: 0.33,
        };
        // With validation objects: the network kept is the best one there.
        let (mut policy, report) = train_ddqn(
            &config,
            &mut Toy,
            &[0, 1],
            &[0, 1],
            &mut mesh,
            |d| MeshQNetwork::new(graph.clone(), shape, d),
            "DDQN_m",
            &device,
            None,
        )
        .unwrap();
        assert!(report.best_episode.is_some() && report.best_validation.is_some());
        let e = play_with_latents(&mut policy, &mut Toy, 0, Some(&mut mesh)).unwrap();
        assert_eq!(e.actions[0], 17, "{:?}", e.actions);
    }

    /// A run stopped after 30 episodes (a checkpoint every 10) and resumed
    /// ends with the same weights as an uninterrupted run of 60.
    #[test]
    fn a_resumed_run_equals_an_uninterrupted_one() {
        use crate::toys::Scattered as Toy;
        let config = DdqnConfig {
            episodes: 60,
            epsilon_decay: 0.99,
            batch_size: 4,
            hidden: 8,
            target_every: 7,
            memory: 100,
            checkpoint_every: 10,
            ..Default::default()
        };
        let tmp = tempfile::tempdir().unwrap();
        let train = |dir: &std::path::Path, resume: bool, stop_after: Option<u64>| {
            let (folder, state) = RunFolder::open(dir, "ddqn", resume).unwrap();
            let mut latent = |o: u64, a: &[usize]| -> Result<Vec<f32>> {
                Ok(vec![o as f32 * 0.1, a.len() as f32])
            };
            // Validated on two objects: the best network and its score are
            // kept across the cut too.
            let (policy, report) = train_ddqn(
                &config,
                &mut Toy,
                &[0, 1, 2],
                &[1, 2],
                &mut latent,
                |d| LatentQNetwork::new(2, 8, 2, d),
                "DDQN_l",
                &Device::flex(),
                Some(TrainingRun {
                    folder: &folder,
                    state,
                    stop_after,
                }),
            )
            .unwrap();
            let path = dir.join("final.safetensors");
            save_weights(&policy.network, &path).unwrap();
            (path, report)
        };
        let (whole, whole_report) = train(&tmp.path().join("whole"), false, None);
        let (_, cut) = train(&tmp.path().join("cut"), false, Some(30));
        assert_eq!(cut.episodes, 30);
        let (resumed, resumed_report) = train(&tmp.path().join("cut"), true, None);
        assert_eq!(resumed_report.episodes, 60);
        assert_eq!(resumed_report.updates, whole_report.updates);
        assert_eq!(resumed_report.late_return, whole_report.late_return);
        assert_eq!(resumed_report.best_episode, whole_report.best_episode);
        assert_eq!(resumed_report.best_validation, whole_report.best_validation);
        assert!(whole_report.best_episode.is_some());
        assert!(
            same_tensors(&whole, &resumed),
            "the resumed run's weights differ"
        );
    }
}
