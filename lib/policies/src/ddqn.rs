//! DDQN over latents (DDQN_l, appendix C.4): the k-hot mask of taken
//! actions → 3 FC (ReLU) → 50, concatenated with the latents of the current
//! and of the initial prediction → L FC layers of width H (ReLU) → the 50
//! action values. Trained with a replay memory, a target network copied
//! every `target_every` updates, ε-greedy exploration with a per-step
//! decay, and the double-Q target
//! y = r + γ·(1 − done)·Q_target(s′, argmax over unused a′ of Q_online(s′, a′)).
//! DDQN_m (values from the mesh through a GCN) is not built yet.

use std::collections::VecDeque;

use activetouch_geometry::rng::{Rng, derive_seed_path, rng};
use activetouch_learning::burn;
use activetouch_learning::burn::module::Module;
use activetouch_learning::burn::nn::{Linear, LinearConfig};
use activetouch_learning::burn::optim::{AdamConfig, GradientsParams};
use activetouch_learning::burn::tensor::activation::relu;
use activetouch_learning::burn::tensor::{Device, Int, Tensor, TensorData};
use anyhow::Result;
use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::environment::{ChamferSource, LatentFn, RewardNormalisation, reward};
use crate::policy::{ACTIONS, BUDGET, Policy, State};

/// DDQN_l's hyper-parameters (appendix C.4 defaults where it gives them).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DdqnConfig {
    /// Appendix: 500k.
    pub episodes: u64,
    pub learning_rate: f64,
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
    pub seed: u64,
}

impl Default for DdqnConfig {
    fn default() -> Self {
        DdqnConfig {
            episodes: 500_000,
            learning_rate: 1e-3,
            batch_size: 12,
            epsilon_decay: 0.999993,
            epsilon_min: 0.05,
            discount: 0.99,
            hidden: 100,
            layers: 2,
            memory: 100_000,
            target_every: 1000,
            reward: RewardNormalisation::Initial,
            seed: 0,
        }
    }
}

#[derive(Module, Debug)]
pub struct LatentQNetwork {
    action: Vec<Linear>,
    value: Vec<Linear>,
}

fn run(layers: &[Linear], x: Tensor<2>) -> Tensor<2> {
    let mut h = x;
    for (i, l) in layers.iter().enumerate() {
        h = l.forward(h);
        if i + 1 < layers.len() {
            h = relu(h);
        }
    }
    h
}

impl LatentQNetwork {
    pub fn new(latent: usize, hidden: usize, layers: usize, device: &Device) -> Self {
        let action = [ACTIONS, 50, 50, 50]
            .windows(2)
            .map(|w| LinearConfig::new(w[0], w[1]).init(device))
            .collect();
        let mut widths = vec![50 + 2 * latent];
        widths.extend(std::iter::repeat_n(hidden, layers.max(1)));
        widths.push(ACTIONS);
        let value = widths
            .windows(2)
            .map(|w| LinearConfig::new(w[0], w[1]).init(device))
            .collect();
        LatentQNetwork { action, value }
    }

    /// Values [B, 50] of masks [B, 50] (1 = taken) and latents [B, 2·L]
    /// (current ∥ initial).
    pub fn forward(&self, masks: Tensor<2>, latents: Tensor<2>) -> Tensor<2> {
        let a = relu(run(&self.action, masks));
        run(&self.value, Tensor::cat(vec![a, latents], 1))
    }
}

/// One stored step.
#[derive(Clone, Debug)]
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
    transitions: &[Transition],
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

fn batch_tensors(
    masks: &[&[bool; ACTIONS]],
    latents: &[&[f32]],
    device: &Device,
) -> (Tensor<2>, Tensor<2>) {
    let b = masks.len();
    let width = latents[0].len();
    let m: Vec<f32> = masks.iter().flat_map(|m| mask_values(m)).collect();
    let l: Vec<f32> = latents.iter().flat_map(|l| l.iter().copied()).collect();
    (
        Tensor::<2>::from_data(TensorData::new(m, [b, ACTIONS]), device),
        Tensor::<2>::from_data(TensorData::new(l, [b, width]), device),
    )
}

/// The greedy policy of a trained network.
pub struct DdqnPolicy {
    pub network: LatentQNetwork,
    pub device: Device,
}

impl DdqnPolicy {
    fn values(&self, state: &State) -> Vec<f32> {
        let latents: Vec<f32> = state
            .latent
            .iter()
            .chain(state.initial_latent.iter())
            .flatten()
            .copied()
            .collect();
        let mask = state.taken_mask();
        let (m, l) = batch_tensors(&[&mask], &[&latents], &self.device);
        self.network
            .forward(m, l)
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32 values")
    }
}

impl Policy for DdqnPolicy {
    fn name(&self) -> &str {
        "DDQN_l"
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
}

/// Trains DDQN_l on `objects` (episodes draw objects uniformly), with
/// latents from `latent` (width `latent_width`).
pub fn train_ddqn(
    config: &DdqnConfig,
    source: &mut dyn ChamferSource,
    objects: &[u64],
    latent: &mut LatentFn,
    latent_width: usize,
    device: &Device,
) -> Result<(DdqnPolicy, DdqnReport)> {
    let ad = device.clone().autodiff();
    ad.seed(config.seed);
    let mut online = LatentQNetwork::new(latent_width, config.hidden, config.layers, &ad);
    let mut target = online.clone().valid();
    let mut optimizer = AdamConfig::new().init();
    let mut memory: VecDeque<Transition> = VecDeque::with_capacity(config.memory.min(1 << 20));
    let mut r: Rng = rng(derive_seed_path(config.seed, &[0x6464716e]));
    let mut epsilon = 1.0f64;
    let (mut updates, mut returns) = (0u64, Vec::new());
    for _ in 0..config.episodes {
        let object = objects[r.random_range(0..objects.len())];
        let initial_latent = latent(object, &[])?;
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
            let latents: Vec<f32> = state
                .latent
                .iter()
                .chain(state.initial_latent.iter())
                .flatten()
                .copied()
                .collect();
            let mask = state.taken_mask();
            let unused = state.unused();
            let action = if r.random_range(0.0..1.0) < epsilon {
                unused[r.random_range(0..unused.len())]
            } else {
                let (m, l) = batch_tensors(&[&mask], &[&latents], device);
                let v: Vec<f32> = online
                    .valid()
                    .forward(m, l)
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
                state.latent = Some(latent(object, &state.actions)?);
            }
            let next_latents: Vec<f32> = state
                .latent
                .iter()
                .chain(state.initial_latent.iter())
                .flatten()
                .copied()
                .collect();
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
                let picks: Vec<&Transition> = (0..config.batch_size)
                    .map(|_| &memory[r.random_range(0..memory.len())])
                    .collect();
                let owned: Vec<Transition> = picks.iter().map(|t| (*t).clone()).collect();
                let (nm, nl) = batch_tensors(
                    &owned.iter().map(|t| &t.next_mask).collect::<Vec<_>>(),
                    &owned
                        .iter()
                        .map(|t| t.next_latents.as_slice())
                        .collect::<Vec<_>>(),
                    device,
                );
                let online_next: Vec<f32> = online
                    .valid()
                    .forward(nm.clone(), nl.clone())
                    .into_data()
                    .try_to_vec::<f32>()
                    .expect("f32");
                let target_next: Vec<f32> = target
                    .forward(nm, nl)
                    .into_data()
                    .try_to_vec::<f32>()
                    .expect("f32");
                let y = double_q_targets(&owned, &online_next, &target_next, config.discount);
                let (m, l) = batch_tensors(
                    &owned.iter().map(|t| &t.mask).collect::<Vec<_>>(),
                    &owned
                        .iter()
                        .map(|t| t.latents.as_slice())
                        .collect::<Vec<_>>(),
                    &ad,
                );
                let b = owned.len();
                let actions: Vec<i64> = owned.iter().map(|t| t.action as i64).collect();
                let idx = Tensor::<2, Int>::from_data(TensorData::new(actions, [b, 1]), &ad);
                let q = online.forward(m, l).gather(1, idx);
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
    }
    let tail = (returns.len() / 10).max(1);
    let late_return = returns[returns.len() - tail..].iter().sum::<f64>() / tail as f64;
    Ok((
        DdqnPolicy {
            network: online.valid(),
            device: device.clone(),
        },
        DdqnReport {
            episodes: config.episodes,
            updates,
            final_epsilon: epsilon,
            late_return,
        },
    ))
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
        let y = double_q_targets(&t, &online, &target, 0.9);
        assert!((y[0] - 0.86).abs() < 1e-6, "{}", y[0]);
        assert_eq!(y[1], -0.2);
    }

    /// A toy table where action 17 always lowers the CD most: DDQN_l learns
    /// to take it first.
    #[test]
    fn ddqn_learns_the_always_best_action() {
        struct Toy;
        impl ChamferSource for Toy {
            fn chamfer(&mut self, _object: u64, actions: &[usize]) -> Result<f64> {
                Ok(1.0
                    - actions
                        .iter()
                        .map(|&a| if a == 17 { 0.5 } else { 0.01 })
                        .sum::<f64>())
            }
        }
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
        let (mut policy, report) =
            train_ddqn(&config, &mut Toy, &[0, 1, 2], &mut latent, 2, &device).unwrap();
        assert!(report.updates > 1000);
        for object in 0..3 {
            let e = play_with_latents(&mut policy, &mut Toy, object, Some(&mut latent)).unwrap();
            assert_eq!(e.actions[0], 17, "{:?}", e.actions);
        }
    }
}
