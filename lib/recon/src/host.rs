//! Inference on the host, for the plain CPU backend: the reconstruction
//! model's deformations computed on `Vec<f32>`s with the operations burn's
//! flex backend performs (the same `gemm` calls with the same sizes and
//! strides, sums and products in the same order), so the same digits
//! (`recon::model::tests::host_forward_equals_the_tensor_forward`), without a
//! tensor allocated, filled and copied per operation. The greedy oracle
//! (246 forward passes per object) is what it is for.
//!
//! Row-major layouts throughout: `[B, N, F]` is `b·N·F + n·F + f`.

use burn::module::Param;
use burn::nn::Linear;
use burn::tensor::Tensor;

/// A tensor's values, in row-major order.
pub(crate) fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("f32 values")
}

fn param_values<const D: usize>(p: &Param<Tensor<D>>) -> Vec<f32> {
    values(p.val())
}

/// A linear layer's weight `[in, out]` and bias `[out]` on the host.
pub(crate) struct HostLinear {
    pub(crate) weight: Vec<f32>,
    pub(crate) bias: Option<Vec<f32>>,
    pub(crate) input: usize,
    pub(crate) output: usize,
}

impl HostLinear {
    pub(crate) fn new(layer: &Linear) -> HostLinear {
        let [input, output] = layer.weight.dims();
        HostLinear {
            weight: param_values(&layer.weight),
            bias: layer.bias.as_ref().map(param_values),
            input,
            output,
        }
    }

    /// `x [rows, in]` → `[rows, out]`: burn's linear on a contiguous
    /// `[B, N, in]` (the batches merged into one `rows × in · in × out`
    /// product, then the bias added row by row).
    pub(crate) fn forward(&self, x: &[f32], rows: usize) -> Vec<f32> {
        debug_assert_eq!(x.len(), rows * self.input);
        let (width, out) = (self.input, self.output);
        let mut y = vec![0.0f32; rows * out];
        use activetouch_training::conv::{Operand::Rows, matmul};
        matmul(
            &mut y,
            [rows, out, width],
            false,
            Rows(x),
            Rows(&self.weight),
        );
        if let Some(bias) = &self.bias {
            for row in y.chunks_exact_mut(out) {
                for (v, b) in row.iter_mut().zip(bias) {
                    *v += b;
                }
            }
        }
        y
    }
}

/// burn's `relu` on the host.
pub(crate) fn relu_in_place(x: &mut [f32]) {
    for v in x {
        *v = v.max(0.0);
    }
}

/// `a += b`, element by element (burn's `a + b` of equal shapes).
pub(crate) fn add_in_place(a: &mut [f32], b: &[f32]) {
    debug_assert_eq!(a.len(), b.len());
    for (x, y) in a.iter_mut().zip(b) {
        *x += y;
    }
}
