//! The supervised policy (appendix C.5): one network per step t = 1..5
//! predicting, for every action, the improvement CD_{t}/CD_{t−1} it would
//! bring from the current belief. The k-hot mask → 2 FC (hidden 100) → 50,
//! concatenated with the current and initial latents → L FC layers of
//! width H → 50. Networks are trained in sequence: step t's examples follow
//! the actions chosen by networks 1..t−1 on each training object; MSE over
//! the unused actions; Adam; early stopping on the validation objects.
//! The policy takes the unused action of the lowest predicted ratio (the
//! largest improvement).

use activetouch_geometry::rng::{derive_seed_path, rng, shuffle};
use activetouch_training::burn;
use activetouch_training::burn::module::Module;
use activetouch_training::burn::nn::Linear;
use activetouch_training::burn::optim::GradientsParams;
use activetouch_training::burn::tensor::activation::relu;
use activetouch_training::burn::tensor::{Device, Tensor, TensorData};
use activetouch_training::mlp::forward_mlp;
use anyhow::Result;
use serde::{Deserialize, Serialize};

use crate::ddqn::TrainingRun;
use crate::environment::{ChamferSource, LatentFn};
use crate::policy::{ACTIONS, BUDGET, Policy, PolicyKind, State};
use activetouch_training::device::seeded;
use activetouch_training::run::{TrainState, TrainingPoint, interrupt, load_weights, save_weights};

/// Hyper-parameters (appendix C.5 defaults; grid L {2, 3, 4}, H {50, 100,
/// 200}, learning rate {1e-3, 3e-4}).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisedConfig {
    /// Most passes over the policy training split's examples.
    pub epochs: u64,
    /// Epochs without a better validation loss before stopping.
    pub patience: u64,
    /// Examples per training step.
    pub batch_size: usize,
    /// Hidden layers L of the network (appendix grid {2, 3, 4}).
    pub layers: usize,
    /// Hidden width H (appendix grid {50, 100, 200}).
    pub hidden: usize,
    /// Adam's learning rate (appendix grid {1e-3, 3e-4}).
    pub learning_rate: f64,
    /// Adam's ε (PyTorch's and the release's 1e-8).
    pub adam_epsilon: f64,
    /// Where the networks (and the reconstruction model the policy plays
    /// against) run; `--device` overrides it.
    #[serde(default)]
    pub device: activetouch_training::device::DeviceKind,
    /// The seed of the initial weights, the shuffles and every draw.
    pub seed: u64,
}

impl Default for SupervisedConfig {
    fn default() -> Self {
        SupervisedConfig {
            epochs: 300,
            patience: 20,
            batch_size: 64,
            layers: 3,
            hidden: 100,
            learning_rate: 1e-3,
            adam_epsilon: activetouch_training::run::ADAM_EPSILON,
            device: Default::default(),
            seed: 0,
        }
    }
}

impl activetouch_config::Validate for SupervisedConfig {
    fn validate(&self, c: &mut activetouch_config::Checks) {
        use activetouch_config::limits::{MAX_BATCH, MAX_LAYERS, MAX_WIDTH};
        c.at_least("epochs", self.epochs, 1);
        c.at_least("patience", self.patience, 1);
        activetouch_training::device::check(c, "device", self.device);
        c.between("batch_size", self.batch_size, 1, MAX_BATCH);
        c.between("layers", self.layers, 1, MAX_LAYERS);
        c.between("hidden", self.hidden, 1, MAX_WIDTH);
        c.positive_fraction("learning_rate", self.learning_rate);
        c.positive_fraction("adam_epsilon", self.adam_epsilon);
        // seed: any.
        // Five networks, each with gradients and Adam's moments while it
        // trains.
        let (h, l) = (self.hidden as f64, self.layers as f64);
        c.fits_in_memory(
            &format!("the five {} × {} wide networks", self.layers, self.hidden),
            (BUDGET as f64 + 3.0) * 4.0 * l * h * h,
        );
    }
}

#[derive(Module, Debug)]
pub struct ImprovementNetwork {
    action: Vec<Linear>,
    value: Vec<Linear>,
}

impl ImprovementNetwork {
    pub fn new(latent: usize, config: &SupervisedConfig, device: &Device) -> Self {
        let (action, value) = crate::ddqn::networks::mask_and_latent_mlps(
            &[100],
            latent,
            config.hidden,
            config.layers,
            device,
        );
        ImprovementNetwork { action, value }
    }

    /// Predicted ratios [B, 50] of masks [B, 50] and latents [B, 2·L].
    pub fn forward(&self, masks: Tensor<2>, latents: Tensor<2>) -> Tensor<2> {
        forward_mlp(
            &self.value,
            Tensor::cat(vec![relu(forward_mlp(&self.action, masks)), latents], 1),
        )
    }
}

/// One example: the state and, per action, the target ratio and whether
/// it counts (unused actions only).
#[derive(Clone, Debug, PartialEq)]
pub struct Example {
    pub mask: [bool; ACTIONS],
    pub latents: Vec<f32>,
    pub targets: [f32; ACTIONS],
    pub valid: [bool; ACTIONS],
}

/// The improvement targets of `object` after `prefix`: CD(prefix + a) /
/// CD(prefix) for every unused action a (the 50 candidates in one batch).
pub fn improvement_targets(
    source: &mut dyn ChamferSource,
    object: u64,
    prefix: &[usize],
) -> Result<([f32; ACTIONS], [bool; ACTIONS])> {
    let state = State {
        object,
        actions: prefix.to_vec(),
        ..Default::default()
    };
    let unused = state.unused();
    let before = source.chamfer(object, prefix)?;
    let sets: Vec<Vec<usize>> = unused
        .iter()
        .map(|&a| prefix.iter().copied().chain([a]).collect())
        .collect();
    let after = source.chamfers(object, &sets)?;
    let mut targets = [0.0f32; ACTIONS];
    let mut valid = [false; ACTIONS];
    for (&a, cd) in unused.iter().zip(after) {
        targets[a] = (cd / before) as f32;
        valid[a] = true;
    }
    Ok((targets, valid))
}

fn tensors(examples: &[&Example], device: &Device) -> (Tensor<2>, Tensor<2>, Tensor<2>, Tensor<2>) {
    let b = examples.len();
    let width = examples[0].latents.len();
    let f = |it: Vec<f32>, w: usize| Tensor::<2>::from_data(TensorData::new(it, [b, w]), device);
    (
        f(
            examples
                .iter()
                .flat_map(|e| e.mask.map(|m| m as u8 as f32))
                .collect(),
            ACTIONS,
        ),
        f(
            examples
                .iter()
                .flat_map(|e| e.latents.iter().copied())
                .collect(),
            width,
        ),
        f(examples.iter().flat_map(|e| e.targets).collect(), ACTIONS),
        f(
            examples
                .iter()
                .flat_map(|e| e.valid.map(|v| v as u8 as f32))
                .collect(),
            ACTIONS,
        ),
    )
}

/// Mean squared error over the valid entries, per batch.
fn loss(net: &ImprovementNetwork, examples: &[&Example], device: &Device) -> Tensor<1> {
    let (m, l, t, v) = tensors(examples, device);
    let count = v.clone().sum();
    ((net.forward(m, l) - t).powf_scalar(2.0) * v).sum() / count
}

/// The trained networks, one per step.
pub struct SupervisedPolicy {
    pub networks: Vec<ImprovementNetwork>,
    pub device: Device,
}

impl SupervisedPolicy {
    fn predict(&self, state: &State) -> Vec<f32> {
        let t = state.actions.len().min(self.networks.len() - 1);
        let latents: Vec<f32> = state
            .latent
            .iter()
            .chain(state.initial_latent.iter())
            .flatten()
            .copied()
            .collect();
        let e = Example {
            mask: state.taken_mask(),
            latents,
            targets: [0.0; ACTIONS],
            valid: [false; ACTIONS],
        };
        let (m, l, _, _) = tensors(&[&e], &self.device);
        self.networks[t]
            .forward(m, l)
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32")
    }
}

impl Policy for SupervisedPolicy {
    fn kind(&self) -> PolicyKind {
        PolicyKind::Supervised
    }
    fn choose(&mut self, state: &State) -> usize {
        let p = self.predict(state);
        state.least_cost_unused(|a| f64::from(p[a]))
    }
}

/// The examples of step t: each object's state after `prefixes[o]`.
fn examples(
    source: &mut dyn ChamferSource,
    objects: &[u64],
    prefixes: &[Vec<usize>],
    latent: &mut LatentFn,
) -> Result<Vec<Example>> {
    objects
        .iter()
        .zip(prefixes)
        .map(|(&o, prefix)| {
            let (targets, valid) = improvement_targets(source, o, prefix)?;
            let state = State {
                object: o,
                actions: prefix.clone(),
                ..Default::default()
            };
            let latents: Vec<f32> = latent(o, prefix)?
                .into_iter()
                .chain(latent(o, &[])?)
                .collect();
            Ok(Example {
                mask: state.taken_mask(),
                latents,
                targets,
                valid,
            })
        })
        .collect()
}

/// `network_step{t + 1}.safetensors`.
pub fn network_file(t: usize) -> String {
    format!("network_step{}.safetensors", t + 1)
}

/// Trains the network of step `t` on the states after the prefixes.
#[allow(clippy::too_many_arguments)]
fn train_step(
    mut net: ImprovementNetwork,
    config: &SupervisedConfig,
    source: &mut dyn ChamferSource,
    train: &[u64],
    validation: &[u64],
    train_prefixes: &[Vec<usize>],
    validation_prefixes: &[Vec<usize>],
    latent: &mut LatentFn,
    t: usize,
    ad: &Device,
    device: &Device,
) -> Result<ImprovementNetwork> {
    let train_examples = examples(source, train, train_prefixes, latent)?;
    let validation_examples = examples(source, validation, validation_prefixes, latent)?;
    let mut optimizer = activetouch_training::run::adam(config.adam_epsilon);
    let (mut best, mut best_loss, mut since) = (net.valid(), f64::INFINITY, 0);
    for epoch in 0..config.epochs {
        let mut order: Vec<&Example> = train_examples.iter().collect();
        shuffle(
            &mut order,
            &mut rng(derive_seed_path(
                config.seed,
                &[0x73757076, t as u64, epoch],
            )),
        );
        let what = format!("supervised policy's network {}", t + 1);
        let point = |step| TrainingPoint {
            what: &what,
            epoch,
            step,
            unit: "epoch",
            learning_rate: config.learning_rate,
        };
        for (step, chunk) in order.chunks(config.batch_size.max(1)).enumerate() {
            let l = loss(&net, chunk, ad);
            point(step as u64).check_loss(l.clone().into_scalar::<f32>() as f64)?;
            let grads = GradientsParams::from_grads(l.backward(), &net);
            net = optimizer.step(config.learning_rate, net, grads);
            interrupt::at(&format!("{what}, epoch {epoch}, step {}", step + 1));
            interrupt::crash_point("step");
        }
        let steps = order.len().div_ceil(config.batch_size.max(1)) as u64;
        point(steps).check_weights(&net)?;
        let check: Vec<&Example> = if validation_examples.is_empty() {
            train_examples.iter().collect()
        } else {
            validation_examples.iter().collect()
        };
        let v = loss(&net.valid(), &check, device).into_scalar::<f32>() as f64;
        point(steps).check_validation(v)?;
        if v < best_loss {
            (best, best_loss, since) = (net.valid(), v, 0);
        } else {
            since += 1;
            if since >= config.patience {
                break;
            }
        }
    }
    Ok(best)
}

/// Trains the five networks in sequence. With a `run`, a checkpoint is
/// written after each network (all networks so far); a resumed run loads
/// them, replays their choices and trains the next (each network's
/// initialisation and shuffles have their own seeds, so a resumed run
/// equals an uninterrupted one).
#[allow(clippy::too_many_arguments)]
pub fn train_supervised(
    config: &SupervisedConfig,
    source: &mut dyn ChamferSource,
    train: &[u64],
    validation: &[u64],
    latent: &mut LatentFn,
    latent_width: usize,
    device: &Device,
    run: Option<TrainingRun>,
) -> Result<SupervisedPolicy> {
    let ad = device.clone().autodiff();
    let mut networks: Vec<ImprovementNetwork> = Vec::with_capacity(BUDGET);
    let done = match &run {
        Some(TrainingRun {
            state: Some(state), ..
        }) => state.epochs_done as usize,
        _ => 0,
    };
    if let Some(run) = &run {
        interrupt::training(&run.folder.dir, "supervised policy");
        if done > 0 {
            interrupt::checkpointed(format!("{done} of its {BUDGET} networks"));
        }
    }
    let mut train_prefixes = vec![Vec::new(); train.len()];
    let mut validation_prefixes = vec![Vec::new(); validation.len()];
    for t in 0..BUDGET {
        let best = if t < done {
            let folder = run.as_ref().expect("resumed from a run").folder;
            let path = folder.path("checkpoint").join(network_file(t));
            load_weights(
                seeded(device, 0, || {
                    ImprovementNetwork::new(latent_width, config, device)
                }),
                &path,
                "supervised improvement network",
            )?
        } else {
            let seed = derive_seed_path(config.seed, &[0x73757069, t as u64]);
            let net = seeded(&ad, seed, || {
                ImprovementNetwork::new(latent_width, config, &ad)
            });
            train_step(
                net,
                config,
                source,
                train,
                validation,
                &train_prefixes,
                &validation_prefixes,
                latent,
                t,
                &ad,
                device,
            )?
        };
        // Step t + 1's examples follow this network's choices.
        let step_policy = SupervisedPolicy {
            networks: vec![best.clone()],
            device: device.clone(),
        };
        for (prefixes, objects) in [
            (&mut train_prefixes, train),
            (&mut validation_prefixes, validation),
        ] {
            for (prefix, &o) in prefixes.iter_mut().zip(objects) {
                let state = State {
                    object: o,
                    actions: prefix.clone(),
                    latent: Some(latent(o, prefix)?),
                    initial_latent: Some(latent(o, &[])?),
                };
                let values = step_policy.predict(&state);
                let next = state
                    .unused()
                    .into_iter()
                    .min_by(|&a, &b| values[a].total_cmp(&values[b]).then(a.cmp(&b)))
                    .expect("an unused action");
                prefix.push(next);
            }
        }
        networks.push(best);
        if let Some(run) = &run
            && t >= done
        {
            let state = TrainState {
                epochs_done: t as u64 + 1,
                best_validation_loss: 0.0,
                best_epoch: t as u64,
                epochs_since_best: 0,
                steps_done: 0,
            };
            run.folder.checkpoint(&state, |dir| {
                for (i, net) in networks.iter().enumerate() {
                    save_weights(net, &dir.join(network_file(i)))?;
                }
                Ok(())
            })?;
            interrupt::checkpointed(format!("{} of its {BUDGET} networks", t + 1));
            (run.progress)(&format!(
                "supervised: network {} of {BUDGET} trained",
                t + 1
            ));
            if run.stop_after.is_some_and(|s| t as u64 + 1 >= s) {
                break;
            }
        }
    }
    Ok(SupervisedPolicy {
        networks,
        device: device.clone(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::environment::TableSource;
    use std::collections::HashMap;

    /// [`train_supervised`] on a toy: objects 0–3, validation object 4,
    /// two-wide latents, on the CPU.
    fn train_toy(
        config: &SupervisedConfig,
        toy: &mut dyn ChamferSource,
        latent: &mut LatentFn,
        run: Option<TrainingRun>,
    ) -> SupervisedPolicy {
        train_supervised(
            config,
            toy,
            &[0, 1, 2, 3],
            &[4],
            latent,
            2,
            &Device::flex(),
            run,
        )
        .unwrap()
    }

    /// An oracle table (initial CD, then per greedy step the CD of every
    /// unused action) as a CD source; along the table's own sequence the
    /// supervised targets are its rows divided by the previous step's CD.
    #[test]
    fn the_targets_match_the_oracle_table_on_its_sequence() {
        let object = 4u64;
        let sequence = [12usize, 30, 7, 41, 2];
        let initial = 0.02f64;
        let mut table = HashMap::new();
        table.insert((object, vec![]), initial);
        let mut rows = Vec::new();
        let mut prefix: Vec<usize> = Vec::new();
        for (t, &chosen) in sequence.iter().enumerate() {
            let mut row = [f64::NAN; ACTIONS];
            for a in (0..ACTIONS).filter(|a| !prefix.contains(a)) {
                // Any values; the chosen action is the smallest.
                row[a] = if a == chosen {
                    0.01 - 0.001 * t as f64
                } else {
                    0.015 + 0.0001 * a as f64
                };
                let mut set: Vec<usize> = prefix.iter().copied().chain([a]).collect();
                set.sort_unstable();
                table.insert((object, set), row[a]);
            }
            rows.push(row);
            prefix.push(chosen);
        }
        let mut source = TableSource {
            table,
            default: None,
        };
        let mut before = initial;
        for (t, row) in rows.iter().enumerate() {
            let (targets, valid) =
                improvement_targets(&mut source, object, &sequence[..t]).unwrap();
            for a in 0..ACTIONS {
                assert_eq!(valid[a], !sequence[..t].contains(&a));
                if valid[a] {
                    assert!((targets[a] as f64 - row[a] / before).abs() < 1e-6);
                }
            }
            before = row[sequence[t]];
        }
    }

    /// On a table where action 17 always helps most, the trained policy
    /// takes it first.
    #[test]
    fn the_supervised_policy_learns_the_best_action() {
        use crate::toys::AlwaysBest as Toy;
        let config = SupervisedConfig {
            epochs: 300,
            patience: 300,
            batch_size: 4,
            hidden: 32,
            layers: 2,
            ..Default::default()
        };
        let mut latent =
            |o: u64, _: &[usize]| -> Result<Vec<f32>> { Ok(vec![o as f32 * 0.1, 1.0]) };
        let mut policy = train_toy(&config, &mut Toy, &mut latent, None);
        let e = crate::environment::play_with_latents(&mut policy, &mut Toy, 7, Some(&mut latent))
            .unwrap();
        assert_eq!(e.actions[0], 17, "{:?}", e.actions);
    }

    /// A run stopped after its second network and resumed ends with the
    /// same five networks as an uninterrupted run.
    #[test]
    fn a_resumed_run_equals_an_uninterrupted_one() {
        use crate::toys::Scattered as Toy;
        use activetouch_training::run::RunFolder;
        let config = SupervisedConfig {
            epochs: 20,
            patience: 5,
            batch_size: 2,
            hidden: 8,
            layers: 2,
            ..Default::default()
        };
        let tmp = tempfile::tempdir().unwrap();
        let train = |dir: &std::path::Path, resume: bool, stop_after: Option<u64>| {
            let (folder, state) = RunFolder::open(dir, "supervised", resume).unwrap();
            let mut latent = |o: u64, a: &[usize]| -> Result<Vec<f32>> {
                Ok(vec![o as f32 * 0.1, a.len() as f32])
            };
            let run = TrainingRun {
                folder: &folder,
                state,
                stop_after,
                progress: &|_| {},
            };
            train_toy(&config, &mut Toy, &mut latent, Some(run))
        };
        let whole = train(&tmp.path().join("whole"), false, None);
        let cut = train(&tmp.path().join("cut"), false, Some(2));
        assert_eq!(cut.networks.len(), 2);
        let resumed = train(&tmp.path().join("cut"), true, None);
        assert_eq!(resumed.networks.len(), 5);
        for (t, (a, b)) in whole.networks.iter().zip(&resumed.networks).enumerate() {
            let (pa, pb) = (
                tmp.path().join(format!("a{t}.safetensors")),
                tmp.path().join(format!("b{t}.safetensors")),
            );
            save_weights(a, &pa).unwrap();
            save_weights(b, &pb).unwrap();
            assert!(crate::ddqn::same_tensors(&pa, &pb), "network {t} differs");
        }
    }
}
