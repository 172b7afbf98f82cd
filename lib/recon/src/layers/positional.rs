//! γ(p) as one operation on burn's flex backend with autodiff (training):
//! the forward is [`nerf_values`] (the host path's digits), the backward
//! reads the sines and cosines back from the output,
//! `dp = g_p + Σ_i f_i·(cos(f_i p)·g_sin,i − sin(f_i p)·g_cos,i)`, in one
//! pass: instead of the 31 tensors (products, sines, cosines, the
//! concatenation) and their 31 backward nodes of the tensor path.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Flex, backend_extension};
use burn::tensor::{Tensor, TensorData};
use rayon::prelude::*;

use activetouch_training::device::host_f32;

use super::{FREQUENCIES, POSITIONAL_WIDTH, frequency, nerf_values};

#[backend_extension(Flex, Autodiff)]
pub trait FusedPositional: burn::backend::Backend {
    /// `points [B, N, 3]` → γ(points) `[B, N, 63]`.
    fn fused_positional(points: FloatTensor<Self>) -> FloatTensor<Self>;
}

/// Points per parallel task (fixed: the same digits whatever the threads).
const CHUNK: usize = 256;

fn forward(points: &FlexTensor) -> FlexTensor {
    let shape = points.layout().shape();
    assert!(
        shape.num_dims() == 3 && shape[2] == 3,
        "fused_positional: points must be [B, N, 3]"
    );
    let (b, n) = (shape[0], shape[1]);
    let p = host_f32(points, "fused_positional");
    let out: Vec<f32> = p.par_chunks(3 * CHUNK).flat_map_iter(nerf_values).collect();
    FlexTensor::from_data(TensorData::new(out, [b, n, POSITIONAL_WIDTH]))
}

/// `dp [points, 3]` of the gradient `g [points, 63]` given γ `[points, 63]`.
fn backward_values(embedding: &[f32], g: &[f32]) -> Vec<f32> {
    let frequencies: Vec<f32> = (0..FREQUENCIES).map(|i| frequency(i) as f32).collect();
    let mut dp = vec![0.0f32; g.len() / POSITIONAL_WIDTH * 3];
    dp.par_chunks_mut(3 * CHUNK)
        .zip(
            embedding
                .par_chunks(POSITIONAL_WIDTH * CHUNK)
                .zip(g.par_chunks(POSITIONAL_WIDTH * CHUNK)),
        )
        .for_each(|(dp, (e, g))| {
            for ((dp, e), g) in dp
                .chunks_exact_mut(3)
                .zip(e.chunks_exact(POSITIONAL_WIDTH))
                .zip(g.chunks_exact(POSITIONAL_WIDTH))
            {
                dp.copy_from_slice(&g[..3]);
                for (i, &w) in frequencies.iter().enumerate() {
                    let at = 3 + 6 * i;
                    for j in 0..3 {
                        let (sin, cos) = (e[at + j], e[at + 3 + j]);
                        dp[j] += w * (cos * g[at + j] - sin * g[at + 3 + j]);
                    }
                }
            }
        });
    dp
}

impl FusedPositional for Flex {
    fn fused_positional(points: FlexTensor) -> FlexTensor {
        forward(&points)
    }
}

#[derive(Debug)]
struct FusedPositionalBackward;

impl Backward<Flex, 1> for FusedPositionalBackward {
    /// The output γ.
    type State = FlexTensor;

    fn backward(self, ops: Ops<FlexTensor, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node] = ops.parents;
        let g = grads.consume::<Flex>(&ops.node);
        if let Some(node) = node {
            let shape = ops.state.layout().shape();
            let (b, n) = (shape[0], shape[1]);
            let dp = backward_values(
                &host_f32(&ops.state, "fused_positional"),
                &host_f32(&g, "fused_positional"),
            );
            grads.register::<Flex>(
                node.id,
                FlexTensor::from_data(TensorData::new(dp, [b, n, 3])),
            );
        }
    }
}

impl<C: CheckpointStrategy> FusedPositional for Autodiff<Flex, C> {
    fn fused_positional(points: FloatTensor<Self>) -> FloatTensor<Self> {
        let output = forward(points.primitive());
        match FusedPositionalBackward
            .prepare::<C>([points.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish(output.clone(), output),
            OpsKind::UnTracked(prep) => prep.finish(output),
        }
    }
}

/// γ(points) through the fused operation.
pub fn positional(points: Tensor<3>) -> Tensor<3> {
    Tensor::from_dispatch(
        <burn::backend::Dispatch as FusedPositional>::fused_positional(points.into_dispatch()),
    )
}
