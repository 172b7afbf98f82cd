//! `Â · y` as one operation on burn's flex CPU backend, forward and
//! backward on the host: what [`BatchGraph::aggregate_local`] computes with
//! a gather, a scatter-add, the border joins' sums and the locality's
//! product — a dozen tensors and as many autodiff nodes per GCN layer —
//! in one pass over the rows. The backward pass is the transposed
//! operator, `Âᵀ · g`, in one pass too (the locality's weights and the
//! degrees hold no gradient: they come from detached positions).
//!
//! The same sums as the tensor path, in an order that may differ in the
//! last bits (a test compares both, values and gradients).

use std::sync::Arc;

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

/// The operator of one batch on the host: per instance the same edges,
/// its own centres, degrees and locality.
#[derive(Debug)]
pub struct HostOperator {
    pub batch: usize,
    pub vertices: usize,
    /// One instance's edges (source, target), as `neighbour_sums` adds them.
    pub edges: Vec<(u32, u32)>,
    /// [B·N]: 1 / degree, or with the locality 1 / (degree + row sum).
    pub scale: Vec<f32>,
    /// The border joins: [B·N] centres (1 at filled slots' centres) and
    /// [N] borders; none for the vision charts' graph.
    pub joins: Option<(Vec<f32>, Vec<f32>)>,
    /// The locality: [B·N·K] weights and the K centres' vertex indices.
    pub local: Option<(Vec<f32>, Vec<usize>)>,
}

/// A shared [`HostOperator`] (cloned into each operation and its backward
/// state without copying it).
#[derive(Clone, Debug)]
pub struct Aggregation(pub Arc<HostOperator>);

#[backend_extension(Flex, Autodiff)]
pub trait FusedAggregation: burn::backend::Backend {
    /// `y [B, N, F]` → `[B, N, F]`: `Â · y` on the first `shared` columns,
    /// the others as they are.
    fn fused_aggregate(y: FloatTensor<Self>, op: Aggregation, shared: usize) -> FloatTensor<Self>;
}

fn width(t: &FlexTensor, op: &HostOperator) -> usize {
    let shape = t.layout().shape();
    assert_eq!(shape.num_dims(), 3, "fused_aggregate: y must be [B, N, F]");
    assert_eq!(
        (shape[0], shape[1]),
        (op.batch, op.vertices),
        "fused_aggregate: y's batch and vertices differ from the graph's"
    );
    shape[2]
}

impl HostOperator {
    /// `Â · y` (`transposed`: `Âᵀ · y`) of every instance, `[B, N, F]`, on
    /// the first `shared` columns of each row; the others pass through.
    pub fn apply(&self, y: &[f32], f: usize, shared: usize, transposed: bool) -> Vec<f32> {
        let n = self.vertices;
        let mut out = vec![0.0f32; y.len()];
        out.par_chunks_mut(n * f)
            .zip(y.par_chunks(n * f))
            .enumerate()
            .for_each(|(b, (out, y))| self.instance(b, y, out, [f, shared], transposed));
        out
    }

    fn instance(&self, b: usize, y: &[f32], out: &mut [f32], [f, k]: [usize; 2], transposed: bool) {
        let n = self.vertices;
        let scale = &self.scale[b * n..(b + 1) * n];
        // The aggregated columns of row r of a [N, F] matrix.
        let cols = |r: usize| r * f..r * f + k;
        // Âᵀ = (D⁻¹ M)ᵀ = Mᵀ D⁻¹: the rows are scaled first.
        let scaled: Vec<f32>;
        let y = if transposed {
            let mut v = y.to_vec();
            for (row, &s) in v.chunks_exact_mut(f).zip(scale) {
                row[..k].iter_mut().for_each(|x| *x *= s);
            }
            scaled = v;
            &scaled[..]
        } else {
            y
        };
        out.copy_from_slice(y);
        for &(s, t) in &self.edges {
            let (from, to) = if transposed { (t, s) } else { (s, t) };
            let source = &y[cols(from as usize)];
            for (o, v) in out[cols(to as usize)].iter_mut().zip(source) {
                *o += v;
            }
        }
        if let Some((centres, borders)) = &self.joins {
            // Symmetric: every border vertex hears the sum over centres,
            // every centre the sum over borders.
            let centres = &centres[b * n..(b + 1) * n];
            let mut over_centres = vec![0.0f32; k];
            let mut over_borders = vec![0.0f32; k];
            for ((row, &c), &border) in y.chunks_exact(f).zip(centres).zip(borders) {
                let row = &row[..k];
                if c != 0.0 {
                    over_centres
                        .iter_mut()
                        .zip(row)
                        .for_each(|(o, x)| *o += x * c);
                }
                if border != 0.0 {
                    over_borders
                        .iter_mut()
                        .zip(row)
                        .for_each(|(o, x)| *o += x * border);
                }
            }
            for ((row, &c), &border) in out.chunks_exact_mut(f).zip(centres).zip(borders) {
                for ((o, oc), ob) in row[..k].iter_mut().zip(&over_centres).zip(&over_borders) {
                    *o += border * oc + c * ob;
                }
            }
        }
        if let Some((weights, centre_index)) = &self.local {
            use activetouch_training::conv::{Operand, matmul};
            let slots = centre_index.len();
            let weights = &weights[b * n * slots..(b + 1) * n * slots];
            let mut at_centres = vec![0.0f32; slots * k];
            if transposed {
                // g[centre_j] += Σ_v w_vj · g_v: [K, k] = Wᵀ [K, N] · g [N, k].
                let g: Vec<f32> = if k == f {
                    y.to_vec()
                } else {
                    y.chunks_exact(f)
                        .flat_map(|row| &row[..k])
                        .copied()
                        .collect()
                };
                matmul(
                    &mut at_centres,
                    [slots, k, n],
                    false,
                    Operand::Transposed(weights),
                    Operand::Rows(&g),
                );
                for (row, &c) in at_centres.chunks_exact(k).zip(centre_index) {
                    let dst = &mut out[cols(c)];
                    dst.iter_mut().zip(row).for_each(|(o, x)| *o += x);
                }
            } else {
                // out += W [N, K] · y[centres] [K, k].
                for (row, &c) in at_centres.chunks_exact_mut(k).zip(centre_index) {
                    row.copy_from_slice(&y[cols(c)]);
                }
                if k == f {
                    matmul(
                        out,
                        [n, f, slots],
                        true,
                        Operand::Rows(weights),
                        Operand::Rows(&at_centres),
                    );
                } else {
                    let mut heard = vec![0.0f32; n * k];
                    matmul(
                        &mut heard,
                        [n, k, slots],
                        false,
                        Operand::Rows(weights),
                        Operand::Rows(&at_centres),
                    );
                    for (row, h) in out.chunks_exact_mut(f).zip(heard.chunks_exact(k)) {
                        row[..k].iter_mut().zip(h).for_each(|(o, x)| *o += x);
                    }
                }
            }
        }
        if !transposed {
            for (row, &s) in out.chunks_exact_mut(f).zip(scale) {
                row[..k].iter_mut().for_each(|o| *o *= s);
            }
        }
    }
}

fn forward(y: &FlexTensor, op: &Aggregation, shared: usize) -> FlexTensor {
    let f = width(y, &op.0);
    assert!(
        shared <= f,
        "fused_aggregate: {shared} shared columns of {f}"
    );
    let out =
        op.0.apply(&host_f32(y, "fused_aggregate"), f, shared, false);
    FlexTensor::from_data(TensorData::new(out, [op.0.batch, op.0.vertices, f]))
}

impl FusedAggregation for Flex {
    fn fused_aggregate(y: FloatTensor<Self>, op: Aggregation, shared: usize) -> FloatTensor<Self> {
        forward(&y, &op, shared)
    }
}

#[derive(Debug)]
struct FusedAggregationBackward;

impl Backward<Flex, 1> for FusedAggregationBackward {
    type State = (Aggregation, usize);

    fn backward(
        self,
        ops: Ops<Self::State, 1>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let [node] = ops.parents;
        let g = grads.consume::<Flex>(&ops.node);
        let (op, shared) = ops.state;
        if let Some(node) = node {
            let f = width(&g, &op.0);
            let dy =
                op.0.apply(&host_f32(&g, "fused_aggregate"), f, shared, true);
            grads.register::<Flex>(
                node.id,
                FlexTensor::from_data(TensorData::new(dy, [op.0.batch, op.0.vertices, f])),
            );
        }
    }
}

impl<C: CheckpointStrategy> FusedAggregation for Autodiff<Flex, C> {
    fn fused_aggregate(y: FloatTensor<Self>, op: Aggregation, shared: usize) -> FloatTensor<Self> {
        match FusedAggregationBackward
            .prepare::<C>([y.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let output = forward(y.primitive(), &op, shared);
                prep.finish((op, shared), output)
            }
            OpsKind::UnTracked(prep) => prep.finish(forward(y.primitive(), &op, shared)),
        }
    }
}

/// `Â · y` through the fused operation.
pub fn aggregate(y: Tensor<3>, op: &Aggregation) -> Tensor<3> {
    let shared = y.dims()[2];
    aggregate_shared(y, op, shared)
}

/// `y [B, N, F]` with `Â` applied to its first `shared` columns, the
/// others as they are: `cat([Â · y[.., ..shared], y[.., shared..]])` in
/// one operation.
pub fn aggregate_shared(y: Tensor<3>, op: &Aggregation, shared: usize) -> Tensor<3> {
    Tensor::from_dispatch(
        <burn::backend::Dispatch as FusedAggregation>::fused_aggregate(
            y.into_dispatch(),
            op.clone(),
            shared,
        ),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graph::BatchGraph;
    use crate::locality::{LocalityWeights, local_touch};
    use crate::model::{Setting, mask_classes, setting_graph};
    use burn::tensor::{Device, Distribution};

    fn max_abs_diff(a: Tensor<3>, b: Tensor<3>) -> f32 {
        (a - b).abs().max().into_scalar::<f32>()
    }

    /// Values and gradients of the fused operation against the tensor
    /// path: with the border joins and the locality (some slots empty), the
    /// joins alone, and the vision charts' graph.
    #[test]
    fn the_fused_aggregation_equals_the_tensor_path_values_and_gradients() {
        let graph = setting_graph(Setting::TG);
        let device = Device::flex().autodiff();
        device.seed(3);
        let (b, f) = (2, 7);
        let k = graph.slots;
        let filled = vec![
            vec![true; k],
            (0..k).map(|s| s % 3 != 0).collect::<Vec<_>>(),
        ];
        let slot_classes = crate::testing::slot_classes(&filled);
        let n = graph.vertices();
        let x = Tensor::<3>::random([b, n, 3], Distribution::Uniform(-0.1, 0.1), &device);
        let classes = mask_classes(&graph, &slot_classes, &device);
        let local = local_touch(&graph, x, classes, 0.05, LocalityWeights::Softmax, false);
        for (vision_only, with_local, shared) in [
            (false, true, f),
            (false, true, 3),
            (false, false, f),
            (false, false, 3),
            (true, false, f),
        ] {
            let bg = BatchGraph::new(&graph, &filled, vision_only, &device);
            let rows = bg.vertices;
            let local = with_local.then_some(&local);
            let y = Tensor::<3>::random([b, rows, f], Distribution::Uniform(-1.0, 1.0), &device)
                .require_grad();
            // All columns aggregated, and the first 3 (a GCN layer's
            // shared features) with the others passed through.
            let (fused, tensors) = if shared == f {
                (
                    aggregate(y.clone(), &bg.host_operator(local)),
                    bg.aggregate_local_tensors(y.clone(), local),
                )
            } else {
                let own = y.clone().slice([0..b, 0..rows, shared..f]);
                let part =
                    bg.aggregate_local_tensors(y.clone().slice([0..b, 0..rows, 0..shared]), local);
                (
                    aggregate_shared(y.clone(), &bg.host_operator(local), shared),
                    Tensor::cat(vec![part, own], 2),
                )
            };
            let scale = tensors.clone().abs().max().into_scalar::<f32>();
            let dy = max_abs_diff(fused.clone(), tensors.clone());
            assert!(
                dy <= 1e-6 * scale.max(1.0),
                "{vision_only} {with_local}: values {dy}"
            );
            let weights =
                Tensor::<3>::random([b, rows, f], Distribution::Uniform(-1.0, 1.0), &device);
            let g_fused = (fused * weights.clone()).sum().backward();
            let g_tensors = (tensors * weights).sum().backward();
            let (a, t) = (y.grad(&g_fused).unwrap(), y.grad(&g_tensors).unwrap());
            let scale = t.clone().abs().max().into_scalar::<f32>();
            let dg = max_abs_diff(a, t);
            // (A slot centre sums hundreds of border terms: f32 rounding.)
            assert!(
                dg <= 1e-5 * scale.max(1.0),
                "{vision_only} {with_local}: gradients {dg} of {scale}"
            );
        }
    }
}
