use super::*;
use crate::environment::play_with_latents;
use crate::policy::ACTIONS;
use activetouch_recon::graph::MeshGraph;
use activetouch_recon::layers::{GcnShape, MASK_EMPTY, MASK_TOUCH};
use activetouch_training::burn::tensor::Device;
use activetouch_training::device::seeded;
use activetouch_training::run::{RunFolder, save_weights};
use anyhow::Result;
use std::collections::VecDeque;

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
    use activetouch_recon::sphere::ChartSphere;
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
    let mut latent = |o: u64, _: &[usize]| -> Result<Vec<f32>> { Ok(vec![o as f32 * 0.1, 1.0]) };
    let (mut policy, report) = train_ddqn(
        &config,
        &mut Toy,
        &[0, 1, 2],
        &[],
        &mut latent,
        |d| LatentQNetwork::new(2, 32, 2, d),
        PolicyKind::DdqnL,
        &Device::flex(),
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
    use activetouch_recon::sphere::ChartSphere;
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
        PolicyKind::DdqnM,
        &Device::flex(),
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
        let mut latent =
            |o: u64, a: &[usize]| -> Result<Vec<f32>> { Ok(vec![o as f32 * 0.1, a.len() as f32]) };
        // Validated on two objects: the best network and its score are
        // kept across the cut too.
        let (policy, report) = train_ddqn(
            &config,
            &mut Toy,
            &[0, 1, 2],
            &[1, 2],
            &mut latent,
            |d| LatentQNetwork::new(2, 8, 2, d),
            PolicyKind::DdqnL,
            &Device::flex(),
            Some(TrainingRun {
                folder: &folder,
                state,
                stop_after,
                progress: &|_| {},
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
