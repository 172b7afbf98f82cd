//! The Q-networks of the DDQN policies: over a shape's latent (DDQN_l) and
//! over the predicted mesh (DDQN_m), with the double-Q targets and the
//! action masks.

use crate::ddqn::Transition;
use crate::policy::ACTIONS;
use activetouch_recon::graph::{BatchGraph, MeshGraph, SLOT_VERTICES};
use activetouch_recon::layers::{
    GcnShape, MASK_EMPTY, MASK_TOUCH, MaskEmbedding, PositionalEmbedding, ZnGcn,
};
use activetouch_recon::model::mask_classes;
use activetouch_training::burn;
use activetouch_training::burn::module::Module;
use activetouch_training::burn::nn::Linear;
use activetouch_training::burn::tensor::activation::relu;
use activetouch_training::burn::tensor::{Device, Tensor, TensorData};
use activetouch_training::mlp::{forward_mlp, mlp};

/// Width of the code of the taken-actions mask that the latent networks
/// concatenate with the state's latents (appendix C.4, DDQN_l; C.5, the
/// supervised policy).
pub const MASK_CODE: usize = 50;

/// The two stacks of a network over (mask, latents): the mask through
/// `mask_hidden` to a [`MASK_CODE`]-wide code, then the code and the two
/// latents (`2 · latent`) through `layers` × `hidden` to the 50 actions.
pub(crate) fn mask_and_latent_mlps(
    mask_hidden: &[usize],
    latent: usize,
    hidden: usize,
    layers: usize,
    device: &Device,
) -> (Vec<Linear>, Vec<Linear>) {
    let mut mask = vec![ACTIONS];
    mask.extend_from_slice(mask_hidden);
    mask.push(MASK_CODE);
    let mut widths = vec![MASK_CODE + 2 * latent];
    widths.extend(std::iter::repeat_n(hidden, layers));
    widths.push(ACTIONS);
    (mlp(&mask, device), mlp(&widths, device))
}

#[derive(Module, Debug)]
pub struct LatentQNetwork {
    pub(crate) action: Vec<Linear>,
    pub(crate) value: Vec<Linear>,
}

impl LatentQNetwork {
    pub fn new(latent: usize, hidden: usize, layers: usize, device: &Device) -> Self {
        let (action, value) =
            mask_and_latent_mlps(&[MASK_CODE, MASK_CODE], latent, hidden, layers, device);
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
    pub(crate) action: Vec<Linear>,
    pub(crate) mask: MaskEmbedding,
    pub(crate) positional: PositionalEmbedding,
    pub(crate) gcn: ZnGcn,
    #[module(skip)]
    pub(crate) graph: MeshGraph,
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

pub(crate) fn mask_values(mask: &[bool; ACTIONS]) -> impl Iterator<Item = f32> + '_ {
    mask.iter().map(|&m| m as u8 as f32)
}

pub(crate) fn mask_tensor(masks: &[&[bool; ACTIONS]], device: &Device) -> Tensor<2> {
    let m: Vec<f32> = masks.iter().flat_map(|m| mask_values(m)).collect();
    Tensor::<2>::from_data(TensorData::new(m, [masks.len(), ACTIONS]), device)
}
