//! The Zero-Neighbour GCN of Table 7, with two optional departures that
//! are not the paper's (`[architecture] gcn_residual`, `gcn_layer_norm`):
//! identity skips around the hidden layers of equal width, and a layer
//! normalisation of each hidden layer's output before its ReLU.

use burn::module::Module;
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use super::GcnShape;
use crate::graph::BatchGraph;
use crate::locality::LocalTouch;

/// How the hidden layers of a [`ZnGcn`] are joined: the paper's plain
/// stack by default.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
pub struct GcnBlocks {
    /// h ← h + ReLU(layer(h)) for every hidden layer whose input and
    /// output widths are equal (a residual stack).
    pub residual: bool,
    /// A layer normalisation (burn's, ε = 1e-5, γ = 1, β = 0 at the start)
    /// of each hidden layer's aggregated output, before its ReLU.
    pub layer_norm: bool,
}

/// How a [`ZnGcn`]'s weights and biases start.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum GcnInit {
    /// The authors' release (`GCN_layer.reset_parameters`): weights
    /// U(±1.8/√(in + 1)), biases U(±0.1).
    #[default]
    Release,
    /// burn's (and PyTorch's `nn.Linear`) default: weights and biases
    /// U(±1/√in).
    Burn,
    /// A start at the sphere: hidden weights He-uniform U(±√(6/in)), every
    /// bias 0, the output layer's weights burn's default times
    /// [`GcnStart::output_scale`], so that the first predictions are the
    /// sphere moved by millimetres, not a uniform translation.
    Sphere,
}

/// A [`ZnGcn`]'s start: its initialisation and, for
/// [`GcnInit::Sphere`], the output layer's scale.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GcnStart {
    pub init: GcnInit,
    pub output_scale: f64,
}

/// The graphs a [`ZnGcn`]'s layers aggregate over: one for the hidden
/// layers, one for the output layer (the same graph in the paper's model).
#[derive(Clone, Copy, Debug)]
pub struct LayerGraphs<'a> {
    pub hidden: &'a BatchGraph,
    pub output: &'a BatchGraph,
}

impl<'a> LayerGraphs<'a> {
    /// Every layer over `graph`.
    pub fn same(graph: &'a BatchGraph) -> Self {
        LayerGraphs {
            hidden: graph,
            output: graph,
        }
    }
}

/// `t` as a parameter leaf: detached, and tracked again on an autodiff
/// device.
fn leaf<const D: usize>(t: Tensor<D>) -> Tensor<D> {
    let t = t.detach();
    if t.device().is_autodiff() {
        t.require_grad()
    } else {
        t
    }
}

/// The layer normalisation's ε (burn's and PyTorch's default).
const NORM_EPSILON: f64 = 1e-5;

/// Table 7: K − 1 Zero-Neighbour GCN layers of width H, then a plain GCN
/// layer to O outputs. A ZN-GCN layer: Y = XW + b, then
/// out = ReLU([Â·Y[:, :k] ∥ Y[:, k:]]) with k = round(C·H); the last layer
/// Â·(XW + b) with no activation. (Â's rows sum to one, so Â·(XW + b) =
/// Â·XW + b.) With [`GcnBlocks`], a hidden layer of equal widths adds its
/// input (residual) and normalises before the ReLU (layer norm).
#[derive(Module, Debug)]
pub struct ZnGcn {
    layers: Vec<Linear>,
    shared: Vec<usize>,
    residual: bool,
    /// One per hidden layer, when on.
    norms: Option<Vec<LayerNorm>>,
}

impl ZnGcn {
    /// The paper's stack.
    pub fn new(input: usize, output: usize, shape: GcnShape, device: &Device) -> ZnGcn {
        Self::with_blocks(input, output, shape, GcnBlocks::default(), device)
    }

    /// The stack with `blocks`' departures (the same parameters drawn in
    /// the same order as [`new`](Self::new): the norms draw nothing).
    pub fn with_blocks(
        input: usize,
        output: usize,
        shape: GcnShape,
        blocks: GcnBlocks,
        device: &Device,
    ) -> ZnGcn {
        assert!(shape.layers >= 1, "a GCN needs at least one layer");
        let mut widths = vec![input];
        widths.extend(std::iter::repeat_n(shape.hidden, shape.layers - 1));
        widths.push(output);
        let layers = widths
            .windows(2)
            .map(|w| LinearConfig::new(w[0], w[1]).init(device))
            .collect();
        // (Configs are checked at load: `shared` keeps at least one feature.)
        let k = ((shape.shared * shape.hidden as f64).round() as usize).clamp(1, shape.hidden);
        ZnGcn {
            layers,
            shared: vec![k; shape.layers - 1],
            residual: blocks.residual,
            norms: blocks.layer_norm.then(|| {
                (1..shape.layers)
                    .map(|_| {
                        LayerNormConfig::new(shape.hidden)
                            .with_epsilon(NORM_EPSILON)
                            .init(device)
                    })
                    .collect()
            }),
        }
    }

    /// The stack, drawn with burn's default (weights and biases
    /// U(±1/√in)), rescaled to `start`: every initialisation of
    /// [`GcnInit`] is burn's draw times a factor per layer, so all of them
    /// use the same random numbers.
    pub fn started(self, start: GcnStart) -> ZnGcn {
        let last = self.layers.len() - 1;
        let layers = self
            .layers
            .into_iter()
            .enumerate()
            .map(|(i, layer)| {
                let [input, _] = layer.weight.dims();
                let burn_bound = 1.0 / (input as f64).sqrt();
                let (weight, bias) = match start.init {
                    GcnInit::Burn => (1.0, 1.0),
                    GcnInit::Release => (
                        1.8 / ((input + 1) as f64).sqrt() / burn_bound,
                        0.1 / burn_bound,
                    ),
                    GcnInit::Sphere if i < last => ((6.0 / input as f64).sqrt() / burn_bound, 0.0),
                    GcnInit::Sphere => (start.output_scale, 0.0),
                };
                // (Detached, so that the rescaled values are the leaves the
                // optimiser trains, not a product on the autodiff tape.)
                Linear {
                    weight: layer.weight.map(|w| leaf(w.mul_scalar(weight))),
                    bias: layer.bias.map(|b| b.map(|t| leaf(t.mul_scalar(bias)))),
                }
            })
            .collect();
        ZnGcn { layers, ..self }
    }

    /// Whether hidden layer `i`'s input is added to its output.
    fn skips(&self, i: usize) -> bool {
        let [input, output] = self.layers[i].weight.dims();
        self.residual && input == output
    }

    /// `x [B, N, input]` → `[B, N, output]`.
    pub fn forward(&self, x: Tensor<3>, graph: &BatchGraph) -> Tensor<3> {
        self.forward_local(x, graph, None)
    }

    /// [`forward`](Self::forward) with the touch locality's extra
    /// neighbours in every aggregation (`recon::locality`). At inference on
    /// the CPU backend, on the host: the same matrix products (the `gemm`
    /// calls burn's flex makes, with the same sizes and strides), sums and
    /// products in the same order, so the same digits (a test checks it;
    /// with the layer norm, to rounding), without a tensor allocated and
    /// filled per operation.
    pub fn forward_local(
        &self,
        x: Tensor<3>,
        graph: &BatchGraph,
        local: Option<&LocalTouch>,
    ) -> Tensor<3> {
        self.forward_graphs(x, LayerGraphs::same(graph), local)
    }

    /// [`forward_local`](Self::forward_local) with the hidden layers and
    /// the output layer aggregating over graphs of their own.
    pub fn forward_graphs(
        &self,
        x: Tensor<3>,
        graphs: LayerGraphs,
        local: Option<&LocalTouch>,
    ) -> Tensor<3> {
        let device = x.device();
        if !activetouch_training::device::is_plain_cpu(&device) {
            return self.forward_local_tensors(x, graphs, local);
        }
        // On the host (the same digits, `forward_values`).
        let [b, n, _] = x.dims();
        let local = local.map(crate::graph::HostLocal::new);
        let (total, out) =
            self.forward_values(crate::host::values(x), b, n, graphs, local.as_ref());
        Tensor::from_data(TensorData::new(total, [b, n, out]), &device)
    }

    /// The host path of [`forward_local`](Self::forward_local) on the
    /// values of `x [B, N, input]`: the output's values and width.
    pub(crate) fn forward_values(
        &self,
        x: Vec<f32>,
        b: usize,
        n: usize,
        graphs: LayerGraphs,
        local: Option<&crate::graph::HostLocal>,
    ) -> (Vec<f32>, usize) {
        let rows = b * n;
        let mut h = x;
        let last = self.layers.len() - 1;
        for (i, layer) in self.layers.iter().enumerate() {
            let host = crate::host::HostLinear::new(layer);
            let out = host.output;
            let y = host.forward(&h, rows);
            if i == last {
                return (graphs.output.aggregate_local_host(y, b, n, out, local), out);
            }
            let k = self.shared[i];
            let mut shared_part: Vec<f32> = Vec::with_capacity(rows * k);
            for row in y.chunks_exact(out) {
                shared_part.extend_from_slice(&row[..k]);
            }
            let shared = graphs
                .hidden
                .aggregate_local_host(shared_part, b, n, k, local);
            // [shared, own], written over y; normalised; then the ReLU.
            let mut y = y;
            for (row, heard) in y.chunks_exact_mut(out).zip(shared.chunks_exact(k)) {
                row[..k].copy_from_slice(heard);
            }
            if let Some(norms) = &self.norms {
                layer_norm_host(&mut y, out, &norms[i]);
            }
            crate::host::relu_in_place(&mut y);
            if self.skips(i) {
                crate::host::add_in_place(&mut y, &h);
            }
            h = y;
        }
        unreachable!("the last layer returns")
    }

    pub(super) fn forward_local_tensors(
        &self,
        x: Tensor<3>,
        graphs: LayerGraphs,
        local: Option<&LocalTouch>,
    ) -> Tensor<3> {
        let mut h = x;
        let last = self.layers.len() - 1;
        for (i, layer) in self.layers.iter().enumerate() {
            let y = activetouch_training::linear::linear(layer, h.clone());
            if i == last {
                return graphs.output.aggregate_local(y, local);
            }
            let k = self.shared[i];
            let mut z = graphs.hidden.aggregate_local_shared(y, k, local);
            if let Some(norms) = &self.norms {
                z = norms[i].forward(z);
            }
            let a = relu(z);
            h = if self.skips(i) { h + a } else { a };
        }
        unreachable!("the last layer returns")
    }
}

/// burn's layer normalisation over rows of `width` on the host (biased
/// variance, ε inside the square root).
fn layer_norm_host(y: &mut [f32], width: usize, norm: &LayerNorm) {
    let gamma = crate::host::values(norm.gamma.val());
    let beta = norm.beta.as_ref().map(|b| crate::host::values(b.val()));
    for row in y.chunks_exact_mut(width) {
        let mean = row.iter().sum::<f32>() / width as f32;
        let var = row.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / width as f32;
        let scale = 1.0 / (var + NORM_EPSILON as f32).sqrt();
        for (j, v) in row.iter_mut().enumerate() {
            *v = (*v - mean) * scale * gamma[j] + beta.as_ref().map_or(0.0, |b| b[j]);
        }
    }
}
