//! The layers of assets/paper.md §5: the Zero-Neighbour GCN stack of Table 7, the
//! positional embedding (the release's frequencies), the mask embedding.

use burn::module::Module;
use burn::nn::{Embedding, EmbeddingConfig, Linear, LinearConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Int, Tensor};
use serde::{Deserialize, Serialize};

mod gcn;
mod positional;
pub use gcn::{GcnBlocks, GcnInit, GcnStart, LayerGraphs, ZnGcn};

/// Table 7's hyper-parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct GcnShape {
    /// K: layers in all (the last a plain GCN layer).
    pub layers: usize,
    /// H: hidden features per vertex.
    pub hidden: usize,
    /// C: the share of a layer's output features aggregated over
    /// neighbours (the rest stay the vertex's own).
    pub shared: f64,
}

/// A grid search over Table 7's hyper-parameters (`--grid`): every
/// combination of the listed values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct GcnGrid {
    /// K values tried.
    pub layers: Vec<usize>,
    /// H values tried.
    pub hidden: Vec<usize>,
    /// C values tried.
    pub shared: Vec<f64>,
}

impl GcnGrid {
    /// The reconstruction model's grid (appendix C.2).
    pub fn reconstruction() -> Self {
        GcnGrid {
            layers: vec![8, 10, 12, 15],
            hidden: vec![300, 350, 400],
            shared: vec![0.33, 0.35],
        }
    }

    /// The autoencoder's grid (appendix C.3).
    pub fn autoencoder() -> Self {
        GcnGrid {
            shared: vec![0.08, 0.15],
            ..Self::reconstruction()
        }
    }

    /// Every combination, the last field varying fastest.
    pub fn combinations(&self) -> Vec<GcnShape> {
        itertools::iproduct!(&self.layers, &self.hidden, &self.shared)
            .map(|(&layers, &hidden, &shared)| GcnShape {
                layers,
                hidden,
                shared,
            })
            .collect()
    }

    /// The most memory a training step of any of the grid's shapes, or of
    /// `shape` (the config's own), takes ([`GcnShape::training_bytes`]).
    pub fn widest_training_bytes(&self, shape: GcnShape, batch: usize, vertices: usize) -> f64 {
        self.combinations()
            .into_iter()
            .chain([shape])
            .map(|g| g.training_bytes(batch, vertices))
            .fold(0.0, f64::max)
    }
}

impl Default for GcnGrid {
    fn default() -> Self {
        Self::reconstruction()
    }
}

/// Whether a ZN-GCN layer of `hidden` features with share `shared` (valid:
/// 0 < shared ≤ 1) would aggregate none of them: round(shared·hidden) = 0.
/// (Invalid values are reported by their own checks.)
pub fn shares_no_feature(shared: f64, hidden: usize) -> bool {
    hidden >= 1 && shared > 0.0 && (shared * hidden as f64).round() < 1.0
}

use activetouch_config::limits::{MAX_LAYERS, MAX_WIDTH};

impl activetouch_config::Validate for GcnShape {
    fn validate(&self, c: &mut activetouch_config::Checks) {
        c.between("layers", self.layers, 1, MAX_LAYERS);
        c.between("hidden", self.hidden, 1, MAX_WIDTH);
        c.positive_fraction("shared", self.shared);
        c.rule(
            "shared",
            "must share at least one feature: round(shared × hidden) ≥ 1",
        );
        if self.hidden >= 1 && self.shared > 0.0 && (self.shared * self.hidden as f64).round() < 1.0
        {
            c.fail(
                "shared",
                self.shared,
                &format!(
                    "shares round({} × hidden {}) = 0 features: must share at least one",
                    self.shared, self.hidden
                ),
            );
        }
    }
}

impl activetouch_config::Validate for GcnGrid {
    fn validate(&self, c: &mut activetouch_config::Checks) {
        c.each_between("layers", &self.layers, 1, MAX_LAYERS);
        c.each_between("hidden", &self.hidden, 1, MAX_WIDTH);
        c.each_positive_fraction("shared", &self.shared);
        c.rule(
            "shared",
            "must share at least one feature with every hidden value: round(shared × hidden) ≥ 1",
        );
        for &shared in &self.shared {
            for &hidden in &self.hidden {
                if shares_no_feature(shared, hidden) {
                    c.fail(
                        "shared",
                        shared,
                        &format!(
                            "with hidden {hidden} it shares 0 features: must share at least one"
                        ),
                    );
                }
            }
        }
    }
}

impl GcnShape {
    /// The least bytes a training step of this GCN holds for `batch`
    /// meshes of `vertices` vertices: one activation per layer and vertex
    /// (f32), and the weights with their gradients and Adam's two moments.
    pub fn training_bytes(&self, batch: usize, vertices: usize) -> f64 {
        let (layers, hidden) = (self.layers as f64, self.hidden as f64);
        let activations = batch as f64 * vertices as f64 * hidden * layers * 4.0;
        let weights = (layers - 1.0).max(0.0) * hidden * hidden * 4.0 * 4.0;
        activations + weights
    }

    /// A run folder's name for this shape.
    pub fn label(&self) -> String {
        format!(
            "layers{}_hidden{}_shared{}",
            self.layers, self.hidden, self.shared
        )
    }
}

/// Frequencies of the positional embedding (length 10, appendix C.2).
pub const FREQUENCIES: usize = 10;
/// Width of γ(p) for 3-D p.
pub const POSITIONAL_WIDTH: usize = 3 + 3 * 2 * FREQUENCIES;

/// The i-th frequency (rad per metre) as the authors' release has it
/// (`reconstruction/vision/model.py`, `Positional_Encoder`): π, then 2πi for
/// i = 1..9 (up to 18π). NeRF's 2^i·π reaches 512π rad/m, where a 2.6 mm
/// shift moved the features by half their spread across touches and
/// finite differences at 1 mm disagreed with the gradient: on objects of
/// 0.32–0.5 m the release's frequencies are the usable ones (assets/paper.md §5).
pub fn frequency(i: usize) -> f64 {
    if i == 0 {
        std::f64::consts::PI
    } else {
        2.0 * std::f64::consts::PI * i as f64
    }
}

/// γ(p) = (p, sin(f_i p), cos(f_i p)) of `points [B, N, 3]` → `[B, N, 63]`.
/// At inference on the CPU backend, one pass over the points on the host
/// (the same products and the same `sin`/`cos`, so the same digits as the
/// 21 tensors concatenated; a test checks it).
/// In training on the CPU backend, one operation with its own backward
/// (`positional.rs`).
pub fn nerf_embedding(points: Tensor<3>) -> Tensor<3> {
    let device = points.device();
    if activetouch_training::device::is_plain_cpu(&device) {
        return nerf_embedding_host(points);
    }
    if FUSED_POSITIONAL.load(std::sync::atomic::Ordering::Relaxed)
        && activetouch_training::device::fused_host_operations()
        && activetouch_training::conv::is_flex(&device)
        && points.dtype() == burn::tensor::DType::F32
    {
        return positional::positional(points);
    }
    nerf_embedding_tensors(points)
}

static FUSED_POSITIONAL: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(true);

/// Turns the fused positional code of training on or off (on by default):
/// off, γ is built from tensor operations, for comparisons.
pub fn set_fused_positional(on: bool) {
    FUSED_POSITIONAL.store(on, std::sync::atomic::Ordering::Relaxed);
}

fn nerf_embedding_tensors(points: Tensor<3>) -> Tensor<3> {
    let mut parts = vec![points.clone()];
    for i in 0..FREQUENCIES {
        let scaled = points.clone().mul_scalar(frequency(i));
        parts.push(scaled.clone().sin());
        parts.push(scaled.cos());
    }
    Tensor::cat(parts, 2)
}

fn nerf_embedding_host(points: Tensor<3>) -> Tensor<3> {
    let [b, n, _] = points.dims();
    let device = points.device();
    let p: Vec<f32> = points.into_data().try_to_vec::<f32>().expect("f32 points");
    Tensor::from_data(
        burn::tensor::TensorData::new(nerf_values(&p), [b, n, POSITIONAL_WIDTH]),
        &device,
    )
}

/// γ of the points `p` (x, y, z each): `[points, 63]` on the host.
pub(crate) fn nerf_values(p: &[f32]) -> Vec<f32> {
    // (burn multiplies by the scalar cast to f32.)
    let frequencies: Vec<f32> = (0..FREQUENCIES).map(|i| frequency(i) as f32).collect();
    let mut out = Vec::with_capacity(p.len() / 3 * POSITIONAL_WIDTH);
    for q in p.chunks_exact(3) {
        out.extend_from_slice(q);
        for &w in &frequencies {
            let (mut sines, mut cosines) = ([0.0f32; 3], [0.0f32; 3]);
            for ((s, c), &x) in sines.iter_mut().zip(&mut cosines).zip(q) {
                (*s, *c) = sin_cos(x * w);
            }
            out.extend_from_slice(&sines);
            out.extend_from_slice(&cosines);
        }
    }
    out
}

/// `(x.sin(), x.cos())`, the same digits. With glibc, one `sincosf` call:
/// its sine and cosine are those of `sinf` and `cosf` (glibc ≥ 2.28
/// computes all three with one reduction and polynomials; checked for all
/// 2³² floats against glibc 2.36), in about 3/4 of their time.
#[inline]
pub(crate) fn sin_cos(x: f32) -> (f32, f32) {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        unsafe extern "C" {
            fn sincosf(x: f32, sin: *mut f32, cos: *mut f32);
        }
        let (mut sin, mut cos) = (0.0f32, 0.0f32);
        // SAFETY: glibc's sincosf writes one f32 through each pointer.
        unsafe { sincosf(x, &mut sin, &mut cos) };
        (sin, cos)
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        (x.sin(), x.cos())
    }
}

/// γ(p) through 3 fully connected layers to `width` features, widths
/// width/4, width/2, width with ReLU between them and none after the last,
/// as the release's `Positional_Encoder`.
#[derive(Module, Debug)]
pub struct PositionalEmbedding {
    layers: Vec<Linear>,
}

impl PositionalEmbedding {
    pub fn new(width: usize, device: &Device) -> Self {
        let layers = [
            POSITIONAL_WIDTH,
            (width / 4).max(1),
            (width / 2).max(1),
            width,
        ]
        .windows(2)
        .map(|w| LinearConfig::new(w[0], w[1]).init(device))
        .collect();
        PositionalEmbedding { layers }
    }

    /// Features per point.
    pub fn width(&self) -> usize {
        self.layers.last().expect("three layers").weight.dims()[1]
    }

    /// The host path of [`forward`](Self::forward) on points `p`
    /// (x, y, z each): `[points, width]`.
    pub(crate) fn forward_values(&self, p: &[f32]) -> Vec<f32> {
        let rows = p.len() / 3;
        let mut h = nerf_values(p);
        let last = self.layers.len() - 1;
        for (i, layer) in self.layers.iter().enumerate() {
            h = super::host::HostLinear::new(layer).forward(&h, rows);
            if i < last {
                super::host::relu_in_place(&mut h);
            }
        }
        h
    }

    /// [`forward_values`](Self::forward_values) with every distinct point
    /// (by its bits) computed once and copied to each place it occurs: a
    /// row's embedding is its own product over its own inputs, so the same
    /// digits. (The oracle's candidates share most of their touch charts.)
    pub(crate) fn forward_values_distinct(&self, p: &[f32]) -> Vec<f32> {
        let mut first: std::collections::HashMap<[u32; 3], usize> = Default::default();
        let mut distinct: Vec<f32> = Vec::new();
        let which: Vec<usize> = p
            .chunks_exact(3)
            .map(|q| {
                *first
                    .entry([q[0].to_bits(), q[1].to_bits(), q[2].to_bits()])
                    .or_insert_with(|| {
                        distinct.extend_from_slice(q);
                        distinct.len() / 3 - 1
                    })
            })
            .collect();
        let rows = self.forward_values(&distinct);
        let width = self.width();
        let mut out = Vec::with_capacity(which.len() * width);
        for u in which {
            out.extend_from_slice(&rows[u * width..(u + 1) * width]);
        }
        out
    }

    pub fn forward(&self, points: Tensor<3>) -> Tensor<3> {
        let mut h = nerf_embedding(points);
        let last = self.layers.len() - 1;
        for (i, layer) in self.layers.iter().enumerate() {
            h = activetouch_training::linear::linear(layer, h);
            if i < last {
                h = relu(h);
            }
        }
        h
    }
}

/// Mask classes (assets/paper.md §4).
pub const MASK_EMPTY: i64 = 0;
pub const MASK_NO_TOUCH: i64 = 1;
pub const MASK_TOUCH: i64 = 2;
pub const MASK_VISION: i64 = 3;

/// A learned vector per mask class.
#[derive(Module, Debug)]
pub struct MaskEmbedding {
    embedding: Embedding,
}

impl MaskEmbedding {
    pub fn new(width: usize, device: &Device) -> Self {
        Self::with_std(width, 1.0, device)
    }

    /// Initialised N(0, std²) per entry (burn's and PyTorch's default: 1).
    pub fn with_std(width: usize, std: f64, device: &Device) -> Self {
        MaskEmbedding {
            embedding: EmbeddingConfig::new(4, width)
                .with_initializer(burn::nn::Initializer::Normal { mean: 0.0, std })
                .init(device),
        }
    }

    /// `classes [B, N]` → `[B, N, width]`.
    pub fn forward(&self, classes: Tensor<2, Int>) -> Tensor<3> {
        self.embedding.forward(classes)
    }

    /// The host path of [`forward`](Self::forward): each class's row of
    /// the table, `[classes, width]`.
    pub(crate) fn forward_values(&self, classes: &[i64]) -> Vec<f32> {
        let [_, width] = self.embedding.weight.dims();
        let table = super::host::values(self.embedding.weight.val());
        let mut out = Vec::with_capacity(classes.len() * width);
        for &c in classes {
            let c = c as usize;
            out.extend_from_slice(&table[c * width..(c + 1) * width]);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graph::BatchGraph;
    use burn::tensor::TensorData;

    /// `sin_cos` gives `sin` and `cos` bit for bit, on one float in every
    /// 1,021 (all signs and exponents; the nerf embedding's whole range).
    #[test]
    fn sin_cos_is_sin_and_cos() {
        for bits in (0..=u32::MAX).step_by(1021) {
            let x = f32::from_bits(bits);
            if !x.is_finite() {
                continue;
            }
            let (s, c) = sin_cos(x);
            assert_eq!(
                (s.to_bits(), c.to_bits()),
                (x.sin().to_bits(), x.cos().to_bits()),
                "at {x:e}"
            );
        }
    }

    /// The host path gives the tensors' numbers, every bit.
    #[test]
    fn nerf_embedding_host_path_equals_the_tensor_path() {
        use burn::tensor::Distribution;
        let device = Device::flex();
        let p = Tensor::<3>::random([3, 200, 3], Distribution::Uniform(-0.6, 0.6), &device);
        activetouch_training::testing::assert_same_bits(
            nerf_embedding_host(p.clone()),
            nerf_embedding_tensors(p),
        );
    }

    /// Training: the fused γ gives the tensors' values, every bit, and
    /// their gradient within f32 rounding (different summation order).
    #[test]
    fn the_fused_positional_code_equals_the_tensor_path_values_and_gradients() {
        use burn::tensor::Distribution;
        let device = Device::flex().autodiff();
        device.seed(11);
        let p = Tensor::<3>::random([2, 300, 3], Distribution::Uniform(-0.6, 0.6), &device)
            .require_grad();
        let weights = Tensor::<3>::random(
            [2, 300, POSITIONAL_WIDTH],
            Distribution::Uniform(-1.0, 1.0),
            &device,
        );
        let fused = positional::positional(p.clone());
        let tensors = nerf_embedding_tensors(p.clone());
        activetouch_training::testing::assert_same_bits(
            fused.clone().inner(),
            tensors.clone().inner(),
        );
        let g_fused = (fused * weights.clone()).sum().backward();
        let g_tensors = (tensors * weights).sum().backward();
        let (a, b) = (p.grad(&g_fused).unwrap(), p.grad(&g_tensors).unwrap());
        let scale = b.clone().abs().max().into_scalar::<f32>();
        let d = (a - b).abs().max().into_scalar::<f32>();
        assert!(d <= 1e-5 * scale, "gradients differ by {d} of {scale}");
    }

    /// The GCN's host path gives the tensors' numbers, every bit: with and
    /// without the touch locality, and with one shared feature (burn's
    /// matrix-vector case).
    #[test]
    fn gcn_host_path_equals_the_tensor_path() {
        use super::super::graph::MeshGraph;
        use super::super::locality::local_touch;
        use super::super::sphere::ChartSphere;
        use burn::tensor::Distribution;
        let device = Device::flex();
        device.seed(3);
        let graph = MeshGraph::new(&ChartSphere::with(8, 0.25), 3);
        let (n, vv) = (graph.vertices(), graph.vision_vertices);
        let batch = BatchGraph::new(&graph, &[vec![true; 3], vec![true; 3]], false, &device);
        let mut x: Vec<f32> = Vec::new();
        let mut classes: Vec<i64> = Vec::new();
        for b in 0..2 {
            let mut p = graph.initial.clone();
            for s in 0..3 {
                p[graph.slot_centre(s)] = [0.2 * (s as f32 - 1.0), 0.1 * b as f32, 0.2];
            }
            x.extend(p.iter().flatten());
            classes.extend(std::iter::repeat_n(MASK_VISION, vv));
            for s in 0..3 {
                let class = if s == 1 && b == 0 {
                    MASK_EMPTY
                } else {
                    MASK_TOUCH
                };
                classes.extend(std::iter::repeat_n(class, 25));
            }
        }
        let local = local_touch(
            &graph,
            Tensor::<3>::from_data(TensorData::new(x, [2, n, 3]), &device),
            Tensor::<2, Int>::from_data(TensorData::new(classes, [2, n]), &device),
            0.1,
            super::super::locality::LocalityWeights::Softmax,
            false,
        );
        for shared in [0.33, 0.05] {
            let shape = GcnShape {
                layers: 3,
                hidden: 16,
                shared,
            };
            let features =
                Tensor::<3>::random([2, n, 7], Distribution::Uniform(-1.0, 1.0), &device);
            for (residual, layer_norm) in [(false, false), (true, false), (true, true)] {
                let blocks = GcnBlocks {
                    residual,
                    layer_norm,
                };
                let gcn = ZnGcn::with_blocks(7, 3, shape, blocks, &device);
                for local in [None, Some(&local)] {
                    // (`forward_local` on the plain CPU device is the host path.)
                    let host = gcn.forward_local(features.clone(), &batch, local);
                    let tensors = gcn.forward_local_tensors(
                        features.clone(),
                        LayerGraphs::same(&batch),
                        local,
                    );
                    if layer_norm {
                        // (The host's norm sums in its own order: to rounding.)
                        let gap: f32 = (host - tensors).abs().max().into_scalar();
                        assert!(gap < 1e-5, "{blocks:?}: {gap}");
                    } else {
                        activetouch_training::testing::assert_same_bits(host, tensors);
                    }
                }
            }
        }
    }

    #[test]
    fn nerf_embedding_follows_its_formula() {
        let device = Device::flex();
        let p = Tensor::<3>::from_floats([[[0.1, -0.2, 0.3]]], &device);
        let e: Vec<f32> = nerf_embedding(p).into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(e.len(), POSITIONAL_WIDTH);
        assert_eq!(&e[..3], &[0.1, -0.2, 0.3]);
        // Frequency i = 3 (6π, the release's 2πi) for the y coordinate:
        // sin(6π·(−0.2)), cos(…).
        let x = 6.0 * std::f32::consts::PI * -0.2;
        let at = 3 + 3 * 6;
        assert!((e[at + 1] - x.sin()).abs() < 1e-5);
        assert!((e[at + 4] - x.cos()).abs() < 1e-5);
    }
}
