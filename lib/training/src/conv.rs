//! 2D convolution with a fast CPU path: on burn's flex backend, kernels of
//! our own with their own backward pass (a burn backend extension); on any
//! other device, burn's `conv2d`.
//!
//! Why: burn 0.22's flex computes a convolution's input gradient as a
//! transposed convolution and its weight gradient as a convolution whose
//! kernel is the whole output-gradient map; for the touch CNN's 5 × 5
//! convolutions with 8–128 channels those two took two thirds of a training
//! step. Here ([`computation`] says which serves a geometry):
//!
//! - stride 1, kernels up to 5 × 5: the direct convolution
//!   (`conv/direct.rs`, register tiles, no patch matrix);
//! - stride 2: the same over the input's four phase planes
//!   (`conv/phases.rs`);
//! - anything else, and everything with `ACTIVETOUCH_UNFUSED=1`: every
//!   image lowered once to its patch matrix `cols [C_in·k_h·k_w,
//!   H_out·W_out]` and three plain matrix products on the `gemm` crate
//!   (AVX-512 kernels where the CPU has them): forward `y = W · cols + b`,
//!   weight gradient `dW = Σ_images dy · colsᵀ`, input gradient
//!   `dx = col2im(Wᵀ · dy)`.
//!
//! Layout NCHW, weights `[C_out, C_in, k_h, k_w]` as PyTorch's, so a
//! `Conv2d` module's parameters are used as they are. Images are processed
//! in parallel in groups whose size depends only on the geometry and the
//! batch; sums run in fixed orders, so results do not depend on the thread
//! count.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, DispatchDevice, Flex, backend_extension};
use burn::nn::PaddingConfig2d;
use burn::nn::conv::Conv2d;
use burn::tensor::{Tensor, TensorData};
use rayon::prelude::*;

use crate::device::host_f32;

mod direct;
mod lowering;
mod phases;
use Operand::{Rows, StridedRows, Transposed};
pub use lowering::*;

/// Output positions per block of the patch matrix (see `blocks`).
pub const BLOCK_POSITIONS: usize = 256;

/// Geometry of one convolution: square stride, symmetric zero padding,
/// no dilation, one group.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvGeometry {
    pub in_channels: usize,
    pub out_channels: usize,
    pub kernel: [usize; 2],
    pub stride: usize,
    pub padding: usize,
    pub height: usize,
    pub width: usize,
}

impl ConvGeometry {
    pub fn out_height(&self) -> usize {
        (self.height + 2 * self.padding - self.kernel[0]) / self.stride + 1
    }
    pub fn out_width(&self) -> usize {
        (self.width + 2 * self.padding - self.kernel[1]) / self.stride + 1
    }
    /// Rows of the patch matrix: C_in·k_h·k_w.
    pub fn patch_len(&self) -> usize {
        self.in_channels * self.kernel[0] * self.kernel[1]
    }
    /// Columns of the patch matrix: H_out·W_out.
    pub fn positions(&self) -> usize {
        self.out_height() * self.out_width()
    }
}

#[backend_extension(Flex, Autodiff)]
pub trait FastConvBackend: burn::backend::Backend {
    /// `x [B, C_in, H, W]`, `weight [C_out, C_in, k_h, k_w]`, `bias [C_out]`
    /// → `[B, C_out, H_out, W_out]`.
    fn fast_conv2d(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        stride: usize,
        padding: usize,
    ) -> FloatTensor<Self>;
}

/// A flex tensor of `shape` holding `values` (no copy).
pub(crate) fn flex_tensor(values: Vec<f32>, shape: Vec<usize>) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, shape))
}

fn geometry(
    x: &FlexTensor,
    weight: &FlexTensor,
    stride: usize,
    padding: usize,
) -> (usize, ConvGeometry) {
    let xs = x.layout().shape().clone();
    let ws = weight.layout().shape().clone();
    assert_eq!(xs.num_dims(), 4, "fast_conv2d: input must be [B, C, H, W]");
    assert_eq!(
        ws.num_dims(),
        4,
        "fast_conv2d: weight must be [C_out, C_in, k_h, k_w]"
    );
    assert_eq!(
        xs[1], ws[1],
        "fast_conv2d: input channels differ from the weight's"
    );
    (
        xs[0],
        ConvGeometry {
            in_channels: xs[1],
            out_channels: ws[0],
            kernel: [ws[2], ws[3]],
            stride,
            padding,
            height: xs[2],
            width: xs[3],
        },
    )
}

/// Which computation serves a geometry on the CPU.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Computation {
    /// The direct convolution (`conv/direct.rs`): stride 1, kernels up to
    /// 5 × 5.
    Direct,
    /// The direct convolution over the input's four phase planes
    /// (`conv/phases.rs`): stride 2.
    Phases,
    /// im2col and gemm: any other geometry, and every one with
    /// `ACTIVETOUCH_UNFUSED=1`.
    Lowering,
}

/// The computation [`forward_values`] and [`backward_values`] use for `g`.
pub fn computation(g: &ConvGeometry) -> Computation {
    if direct::suits(g) {
        Computation::Direct
    } else if phases::suits(g) {
        Computation::Phases
    } else {
        Computation::Lowering
    }
}

/// The convolution's output `[B, C_out, H_out, W_out]` on host values:
/// `x [B, C_in, H, W]`, weights `[C_out, C_in, k_h, k_w]`, bias `[C_out]`
/// (what the fast path runs; public for the benches).
pub fn forward_values(batch: usize, g: &ConvGeometry, x: &[f32], w: &[f32], b: &[f32]) -> Vec<f32> {
    if direct::suits(g) {
        return direct::forward(batch, g, direct::Input::Maps(x), w, b);
    }
    if phases::suits(g) {
        return phases::forward(batch, g, x, w, b);
    }
    let (k, n, co) = (g.patch_len(), g.positions(), g.out_channels);
    let per_task = images_per_task(g, batch);
    let mut y = vec![0.0f32; batch * co * n];
    y.par_chunks_mut(per_task * co * n)
        .enumerate()
        .for_each(|(task, y_task)| {
            let first = task * per_task;
            let images = first..first + y_task.len() / (co * n);
            let mut cols = Vec::new();
            let mut block = Vec::new();
            for (width, segments) in blocks(g, images) {
                cols.resize(k * width, 0.0);
                gather_columns(g, x, &segments, &mut cols, width);
                if let [seg] = &segments[..] {
                    // One image's rows: straight into its map [co, n].
                    let start = (seg.image - first) * co * n + seg.rows.start * g.out_width();
                    let map = &mut y_task[start..];
                    for o in 0..co {
                        map[o * n..o * n + width].fill(b[o]);
                    }
                    matmul_strided(map, n, [co, width, k], true, Rows(w), Rows(&cols));
                    continue;
                }
                block.resize(co * width, 0.0);
                for (o, row) in block.chunks_mut(width).enumerate() {
                    row.fill(b[o]);
                }
                // block [co, width] += W [co, k] · cols [k, width]
                matmul(&mut block, [co, width, k], true, Rows(w), Rows(&cols));
                for seg in &segments {
                    let map = &mut y_task[(seg.image - first) * co * n..][..co * n];
                    for (in_map, in_block) in seg.channel_rows(g, width) {
                        map[in_map].copy_from_slice(&block[in_block]);
                    }
                }
            }
        });
    y
}

/// Gradients of x (empty unless `input_gradient`), the weight and the
/// bias, given the output gradient `dy [B, C_out, H_out, W_out]` (what
/// the fast path's backward runs; public for the benches).
pub fn backward_values(
    batch: usize,
    g: &ConvGeometry,
    x: &[f32],
    w: &[f32],
    dy: &[f32],
    input_gradient: bool,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    // A stride-1 layer: every gradient by the direct convolution, no
    // patch matrix.
    if direct::suits(g) {
        let (dw, db) = direct::weight_gradient(batch, g, direct::Input::Maps(x), dy);
        let dx = if input_gradient {
            direct::input_gradient(batch, g, w, dy)
        } else {
            Vec::new()
        };
        return (dx, dw, db);
    }
    if phases::suits(g) {
        return phases::backward(batch, g, x, w, dy, input_gradient);
    }
    lowered_backward(batch, g, x, w, dy, input_gradient)
}

/// [`backward_values`] through the patch matrix.
fn lowered_backward(
    batch: usize,
    g: &ConvGeometry,
    x: &[f32],
    w: &[f32],
    dy: &[f32],
    input_gradient: bool,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let (k, n, co) = (g.patch_len(), g.positions(), g.out_channels);
    let image_len = g.in_channels * g.height * g.width;
    let per_task = images_per_task(g, batch);
    let mut dx = vec![0.0f32; batch * image_len];
    let partials: Vec<(Vec<f32>, Vec<f64>)> = dx
        .par_chunks_mut(per_task * image_len)
        .enumerate()
        .map(|(task, dx_task)| {
            let first = task * per_task;
            let images = first..first + dx_task.len() / image_len;
            let mut cols = Vec::new();
            let mut dcols = Vec::new();
            let mut block = Vec::new();
            let mut dw = vec![0.0f32; co * k];
            let mut db = vec![0.0f64; co];
            for (b, (width, segments)) in blocks(g, images.clone()).into_iter().enumerate() {
                cols.resize(k * width, 0.0);
                dcols.resize(k * width, 0.0);
                block.resize(co * width, 0.0);
                gather_columns(g, x, &segments, &mut cols, width);
                // dy of the block [co, width]: read in place when the block
                // is one image's rows, gathered otherwise.
                let dy_block = if let [seg] = &segments[..] {
                    let start = seg.image * co * n + seg.rows.start * g.out_width();
                    StridedRows(&dy[start..], n)
                } else {
                    for seg in &segments {
                        let map = &dy[seg.image * co * n..][..co * n];
                        for (in_map, in_block) in seg.channel_rows(g, width) {
                            block[in_block].copy_from_slice(&map[in_map]);
                        }
                    }
                    Rows(&block)
                };
                // dW [co, k] += dy [co, width] · colsᵀ [width, k]
                matmul(&mut dw, [co, k, width], b > 0, dy_block, Transposed(&cols));
                if input_gradient {
                    // dcols [k, width] = Wᵀ [k, co] · dy [co, width]
                    matmul(&mut dcols, [k, width, co], false, Transposed(w), dy_block);
                    for seg in &segments {
                        let dx_img = &mut dx_task[(seg.image - first) * image_len..][..image_len];
                        col2im(g, &dcols, seg, width, dx_img);
                    }
                }
                let (values, stride) = match dy_block {
                    StridedRows(v, stride) => (v, stride),
                    _ => (&block[..], width),
                };
                for (o, db) in db.iter_mut().enumerate() {
                    *db += values[o * stride..o * stride + width]
                        .iter()
                        .map(|&v| v as f64)
                        .sum::<f64>();
                }
            }
            (dw, db)
        })
        .collect();
    let mut dw = vec![0.0f32; co * k];
    let mut db = vec![0.0f64; co];
    for (pw, pb) in &partials {
        dw.iter_mut().zip(pw).for_each(|(a, b)| *a += b);
        db.iter_mut().zip(pb).for_each(|(a, b)| *a += b);
    }
    let dx = if input_gradient { dx } else { Vec::new() };
    (dx, dw, db.into_iter().map(|v| v as f32).collect())
}

fn flex_forward(
    x: &FlexTensor,
    weight: &FlexTensor,
    bias: &FlexTensor,
    stride: usize,
    padding: usize,
) -> FlexTensor {
    let (batch, g) = geometry(x, weight, stride, padding);
    let y = forward_values(
        batch,
        &g,
        &host_f32(x, "fast_conv2d"),
        &host_f32(weight, "fast_conv2d"),
        &host_f32(bias, "fast_conv2d"),
    );
    flex_tensor(
        y,
        vec![batch, g.out_channels, g.out_height(), g.out_width()],
    )
}

impl FastConvBackend for Flex {
    fn fast_conv2d(
        x: FlexTensor,
        weight: FlexTensor,
        bias: FlexTensor,
        stride: usize,
        padding: usize,
    ) -> FlexTensor {
        flex_forward(&x, &weight, &bias, stride, padding)
    }
}

#[derive(Debug)]
struct FastConvBackward;

impl Backward<Flex, 3> for FastConvBackward {
    /// The input, the weight, the stride and the padding.
    type State = (FlexTensor, FlexTensor, usize, usize);

    fn backward(
        self,
        ops: Ops<Self::State, 3>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let [node_x, node_w, node_b] = ops.parents;
        let dy = grads.consume::<Flex>(&ops.node);
        let (x, weight, stride, padding) = ops.state;
        let (batch, g) = geometry(&x, &weight, stride, padding);
        let (dx, dw, db) = backward_values(
            batch,
            &g,
            &host_f32(&x, "fast_conv2d"),
            &host_f32(&weight, "fast_conv2d"),
            &host_f32(&dy, "fast_conv2d"),
            node_x.is_some(),
        );
        if let Some(node) = node_x {
            grads.register::<Flex>(
                node.id,
                flex_tensor(dx, vec![batch, g.in_channels, g.height, g.width]),
            );
        }
        if let Some(node) = node_w {
            grads.register::<Flex>(
                node.id,
                flex_tensor(
                    dw,
                    vec![g.out_channels, g.in_channels, g.kernel[0], g.kernel[1]],
                ),
            );
        }
        if let Some(node) = node_b {
            grads.register::<Flex>(node.id, flex_tensor(db, vec![g.out_channels]));
        }
    }
}

impl<C: CheckpointStrategy> FastConvBackend for Autodiff<Flex, C> {
    fn fast_conv2d(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        stride: usize,
        padding: usize,
    ) -> FloatTensor<Self> {
        match FastConvBackward
            .prepare::<C>([x.node(), weight.node(), bias.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let (xp, wp) = (x.primitive().clone(), weight.primitive().clone());
                let output = flex_forward(&xp, &wp, bias.primitive(), stride, padding);
                prep.finish((xp, wp, stride, padding), output)
            }
            OpsKind::UnTracked(prep) => prep.finish(flex_forward(
                x.primitive(),
                weight.primitive(),
                bias.primitive(),
                stride,
                padding,
            )),
        }
    }
}

static FAST_PATH: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(true);

/// Turns the fast path on or off (on by default): with it off every
/// convolution is burn's, for comparisons.
pub fn set_fast_path(on: bool) {
    FAST_PATH.store(on, std::sync::atomic::Ordering::Relaxed);
}

/// Whether tensors on `device` take the fast path.
pub fn is_flex(device: &burn::tensor::Device) -> bool {
    matches!(
        device.as_dispatch().clone().inner(),
        DispatchDevice::Flex(_)
    )
}

/// `conv`'s forward pass: the fast path on flex for square strides,
/// symmetric padding, no dilation and one group; burn's otherwise.
pub fn conv2d(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    let padding = match conv.padding {
        PaddingConfig2d::Explicit(a, b, c, d) if a == b && b == c && c == d => Some(a),
        PaddingConfig2d::Valid => Some(0),
        _ => None,
    };
    let simple = conv.stride[0] == conv.stride[1]
        && conv.dilation == [1, 1]
        && conv.groups == 1
        && conv.bias.is_some();
    let fast = FAST_PATH.load(std::sync::atomic::Ordering::Relaxed) && is_flex(&x.device());
    match (padding, simple && fast) {
        (Some(padding), true) => {
            let bias = conv.bias.as_ref().expect("checked above").val();
            Tensor::from_dispatch(<burn::backend::Dispatch as FastConvBackend>::fast_conv2d(
                x.into_dispatch(),
                conv.weight.val().into_dispatch(),
                bias.into_dispatch(),
                conv.stride[0],
                padding,
            ))
        }
        (Some(padding), false) if simple && !is_flex(&x.device()) => banded(conv, x, padding),
        _ => conv.forward(x),
    }
}

/// Output positions per band of [`banded`].
pub const BAND_POSITIONS: usize = 16_384;

/// burn's `conv2d` in horizontal bands of at most [`BAND_POSITIONS`] output
/// positions, concatenated: the same convolution (each band reads its input
/// rows with the kernel's halo, and the image border's zero padding only
/// where the band touches it). Why: on burn 0.22.1's wgpu backend
/// (lavapipe) the weight gradient of one convolution is wrong once its
/// output is large (right at 128 × 128 outputs, 65–93% off at 160²–256²,
/// batch 2; the input gradient stays right), and the vision CNN's first
/// layers run at 256 × 256; the sum of the bands' weight gradients is right.
fn banded(conv: &Conv2d, x: Tensor<4>, padding: usize) -> Tensor<4> {
    let [batch, channels, h, w] = x.dims();
    let [k_h, k_w] = conv.kernel_size;
    let s = conv.stride[0];
    let p = padding;
    if h + 2 * p < k_h || w + 2 * p < k_w {
        return conv.forward(x);
    }
    let h_out = (h + 2 * p - k_h) / s + 1;
    let w_out = (w + 2 * p - k_w) / s + 1;
    if h_out * w_out <= BAND_POSITIONS {
        return conv.forward(x);
    }
    let rows = (BAND_POSITIONS / w_out).max(1);
    let weight = conv.weight.val();
    let bias = conv.bias.as_ref().map(|b| b.val());
    let mut bands = Vec::new();
    let mut r0 = 0;
    while r0 < h_out {
        let r1 = (r0 + rows).min(h_out);
        // Input rows of output rows r0..r1, in unpadded coordinates.
        let start = (r0 * s) as isize - p as isize;
        let end = ((r1 - 1) * s + k_h) as isize - p as isize;
        let (top, bottom) = ((-start).max(0) as usize, (end - h as isize).max(0) as usize);
        let (a, b) = (start.max(0) as usize, (end.min(h as isize)) as usize);
        let band = x.clone().slice([0..batch, 0..channels, a..b, 0..w]);
        let options = burn::tensor::ops::ConvOptions {
            stride: [s, s],
            padding: [(top, bottom), (p, p)],
            dilation: [1, 1],
            groups: 1,
        };
        bands.push(burn::tensor::module::conv2d(
            band,
            weight.clone(),
            bias.clone(),
            options,
        ));
        r0 = r1;
    }
    Tensor::cat(bands, 2)
}

#[cfg(test)]
mod tests;
