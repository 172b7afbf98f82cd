//! 2D convolution with a fast CPU path: on burn's flex backend, an im2col +
//! gemm kernel of our own with its own backward pass (a burn backend
//! extension); on any other device, burn's `conv2d`.
//!
//! Why: burn 0.22's flex computes a convolution's input gradient as a
//! transposed convolution and its weight gradient as a convolution whose
//! kernel is the whole output-gradient map; for the touch CNN's 5 × 5
//! convolutions with 8–128 channels those two took two thirds of a training
//! step. Here every image is lowered once to its patch matrix
//! `cols [C_in·k_h·k_w, H_out·W_out]` and the three products are plain
//! matrix products on the `gemm` crate (AVX-512 kernels where the CPU has
//! them):
//!
//! - forward `y = W · cols + b`,
//! - weight gradient `dW = Σ_images dy · colsᵀ`,
//! - input gradient `dx = col2im(Wᵀ · dy)`.
//!
//! Layout NCHW, weights `[C_out, C_in, k_h, k_w]` as PyTorch's, so a
//! `Conv2d` module's parameters are used as they are. Images are processed
//! in parallel in groups whose size depends only on the geometry and the
//! batch, and in cache-sized blocks; the weight gradient sums the groups in
//! order, so results do not depend on the thread count.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, DispatchDevice, Flex, backend_extension};
use burn::nn::PaddingConfig2d;
use burn::nn::conv::Conv2d;
use burn::tensor::{DType, Tensor, TensorData};
use rayon::prelude::*;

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

/// The output columns `ox` whose input column `ox·s + kx − p` lies inside
/// `0..w`.
fn valid_columns(kx: usize, g: &ConvGeometry) -> std::ops::Range<usize> {
    let (s, p, w, wo) = (g.stride, g.padding, g.width, g.out_width());
    let lo = p.saturating_sub(kx).div_ceil(s).min(wo);
    let hi = if w + p > kx {
        (w + p - kx - 1) / s + 1
    } else {
        0
    };
    lo..hi.clamp(lo, wo)
}

/// A part of the output: rows `rows` of image `image`, stored from column
/// `column` of a block's patch matrix.
#[derive(Clone, Debug)]
struct Segment {
    image: usize,
    rows: std::ops::Range<usize>,
    column: usize,
}

/// The blocks of output positions one task lowers at a time, for the
/// images `images`: whole images packed side by side when they are small,
/// bands of output rows of one image when it is large, so that a block has
/// about [`BLOCK_POSITIONS`] columns (a patch matrix that stays in cache,
/// and matrix products wide enough to run at speed).
fn blocks(g: &ConvGeometry, images: std::ops::Range<usize>) -> Vec<(usize, Vec<Segment>)> {
    let (ho, wo) = (g.out_height(), g.out_width());
    let mut out = Vec::new();
    if images.len() > 1 || ho * wo <= BLOCK_POSITIONS {
        let segments: Vec<Segment> = images
            .clone()
            .enumerate()
            .map(|(i, image)| Segment {
                image,
                rows: 0..ho,
                column: i * ho * wo,
            })
            .collect();
        out.push((images.len() * ho * wo, segments));
    } else {
        let band = (BLOCK_POSITIONS / wo).max(1);
        for image in images {
            for start in (0..ho).step_by(band) {
                let rows = start..(start + band).min(ho);
                out.push((
                    rows.len() * wo,
                    vec![Segment {
                        image,
                        rows,
                        column: 0,
                    }],
                ));
            }
        }
    }
    out
}

/// Images per parallel task: enough for a block of about
/// [`BLOCK_POSITIONS`] columns (a function of the geometry and the batch
/// only, never of the thread count).
fn images_per_task(g: &ConvGeometry, batch: usize) -> usize {
    BLOCK_POSITIONS
        .div_ceil(g.positions())
        .clamp(1, batch.max(1))
}

/// Lowers the output rows `seg.rows` of image `x [C_in, H, W]` into the
/// patch matrix `cols [C_in·k_h·k_w, width]` from column `seg.column`.
fn im2col(g: &ConvGeometry, x: &[f32], seg: &Segment, cols: &mut [f32], width: usize) {
    let wo = g.out_width();
    let [kh, kw] = g.kernel;
    let (s, p) = (g.stride, g.padding);
    for c in 0..g.in_channels {
        let plane = &x[c * g.height * g.width..(c + 1) * g.height * g.width];
        for ky in 0..kh {
            for kx in 0..kw {
                let row = (c * kh + ky) * kw + kx;
                let valid = valid_columns(kx, g);
                for (r, oy) in seg.rows.clone().enumerate() {
                    let at = row * width + seg.column + r * wo;
                    let dst = &mut cols[at..at + wo];
                    let iy = oy * s + ky;
                    if iy < p || iy - p >= g.height || valid.is_empty() {
                        dst.fill(0.0);
                        continue;
                    }
                    let src = &plane[(iy - p) * g.width..(iy - p + 1) * g.width];
                    dst[..valid.start].fill(0.0);
                    dst[valid.end..].fill(0.0);
                    let first = valid.start * s + kx - p;
                    if s == 1 {
                        dst[valid.clone()].copy_from_slice(&src[first..first + valid.len()]);
                    } else {
                        for (d, v) in dst[valid.clone()]
                            .iter_mut()
                            .zip(src[first..].iter().step_by(s))
                        {
                            *d = *v;
                        }
                    }
                }
            }
        }
    }
}

/// Adds the columns of `seg` in `cols [C_in·k_h·k_w, width]` back into the
/// image gradient `dx [C_in, H, W]`.
fn col2im(g: &ConvGeometry, cols: &[f32], seg: &Segment, width: usize, dx: &mut [f32]) {
    let wo = g.out_width();
    let [kh, kw] = g.kernel;
    let (s, p) = (g.stride, g.padding);
    for c in 0..g.in_channels {
        let plane = &mut dx[c * g.height * g.width..(c + 1) * g.height * g.width];
        for ky in 0..kh {
            for kx in 0..kw {
                let row = (c * kh + ky) * kw + kx;
                let valid = valid_columns(kx, g);
                if valid.is_empty() {
                    continue;
                }
                let first = valid.start * s + kx - p;
                for (r, oy) in seg.rows.clone().enumerate() {
                    let iy = oy * s + ky;
                    if iy < p || iy - p >= g.height {
                        continue;
                    }
                    let dst = &mut plane[(iy - p) * g.width..(iy - p + 1) * g.width];
                    let at = row * width + seg.column + r * wo;
                    let values = &cols[at + valid.start..at + valid.end];
                    if s == 1 {
                        for (d, v) in dst[first..first + values.len()].iter_mut().zip(values) {
                            *d += v;
                        }
                    } else {
                        for (d, v) in dst[first..].iter_mut().step_by(s).zip(values) {
                            *d += v;
                        }
                    }
                }
            }
        }
    }
}

/// Copies the output rows of `seg` from a block matrix `[C_out, width]`
/// into an image's `[C_out, H_out·W_out]` map.
fn block_to_map(g: &ConvGeometry, block: &[f32], seg: &Segment, width: usize, map: &mut [f32]) {
    let (n, wo) = (g.positions(), g.out_width());
    let len = seg.rows.len() * wo;
    for o in 0..g.out_channels {
        map[o * n + seg.rows.start * wo..][..len]
            .copy_from_slice(&block[o * width + seg.column..][..len]);
    }
}

/// Copies the output rows of `seg` from an image's `[C_out, H_out·W_out]`
/// map into a block matrix `[C_out, width]`.
fn map_to_block(g: &ConvGeometry, map: &[f32], seg: &Segment, width: usize, block: &mut [f32]) {
    let (n, wo) = (g.positions(), g.out_width());
    let len = seg.rows.len() * wo;
    for o in 0..g.out_channels {
        block[o * width + seg.column..][..len]
            .copy_from_slice(&map[o * n + seg.rows.start * wo..][..len]);
    }
}

/// `dst [m, n] (= dst if accumulate) + lhs · rhs` with explicit strides
/// (row stride, column stride) for each operand.
#[allow(clippy::too_many_arguments)]
pub(crate) fn matmul(
    m: usize,
    n: usize,
    k: usize,
    dst: &mut [f32],
    dst_strides: (isize, isize),
    accumulate: bool,
    lhs: &[f32],
    lhs_strides: (isize, isize),
    rhs: &[f32],
    rhs_strides: (isize, isize),
) {
    // Bounds: the last element each operand can reach.
    let reach = |rows: usize, cols: usize, (rs, cs): (isize, isize)| {
        (rows.max(1) - 1) as isize * rs + (cols.max(1) - 1) as isize * cs
    };
    assert!(reach(m, n, dst_strides) < dst.len() as isize);
    assert!(reach(m, k, lhs_strides) < lhs.len() as isize);
    assert!(reach(k, n, rhs_strides) < rhs.len() as isize);
    // SAFETY: the asserts keep every access inside the slices; `dst` is
    // borrowed mutably and does not alias the inputs.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            dst_strides.1,
            dst_strides.0,
            accumulate,
            lhs.as_ptr(),
            lhs_strides.1,
            lhs_strides.0,
            rhs.as_ptr(),
            rhs_strides.1,
            rhs_strides.0,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

fn f32_values(t: &FlexTensor) -> std::borrow::Cow<'_, [f32]> {
    assert_eq!(
        t.dtype(),
        DType::F32,
        "fast_conv2d supports f32 tensors only"
    );
    match t.as_slice::<f32>() {
        Some(s) => std::borrow::Cow::Borrowed(s),
        None => std::borrow::Cow::Owned(t.to_contiguous().as_slice::<f32>().unwrap().to_vec()),
    }
}

fn flex_tensor(values: Vec<f32>, shape: Vec<usize>) -> FlexTensor {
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

fn forward_values(batch: usize, g: &ConvGeometry, x: &[f32], w: &[f32], b: &[f32]) -> Vec<f32> {
    let (k, n, co) = (g.patch_len(), g.positions(), g.out_channels);
    let image_len = g.in_channels * g.height * g.width;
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
                block.resize(co * width, 0.0);
                for seg in &segments {
                    im2col(
                        g,
                        &x[seg.image * image_len..][..image_len],
                        seg,
                        &mut cols,
                        width,
                    );
                }
                for (o, row) in block.chunks_mut(width).enumerate() {
                    row.fill(b[o]);
                }
                // block [co, width] += W [co, k] · cols [k, width]
                matmul(
                    co,
                    width,
                    k,
                    &mut block,
                    (width as isize, 1),
                    true,
                    w,
                    (k as isize, 1),
                    &cols,
                    (width as isize, 1),
                );
                for seg in &segments {
                    let map = &mut y_task[(seg.image - first) * co * n..][..co * n];
                    block_to_map(g, &block, seg, width, map);
                }
            }
        });
    y
}

/// Gradients of x (zeros unless `input_gradient`), the weight and the bias.
fn backward_values(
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
                for seg in &segments {
                    im2col(
                        g,
                        &x[seg.image * image_len..][..image_len],
                        seg,
                        &mut cols,
                        width,
                    );
                    map_to_block(
                        g,
                        &dy[seg.image * co * n..][..co * n],
                        seg,
                        width,
                        &mut block,
                    );
                }
                // dW [co, k] += dy [co, width] · colsᵀ [width, k]
                matmul(
                    co,
                    k,
                    width,
                    &mut dw,
                    (k as isize, 1),
                    b > 0,
                    &block,
                    (width as isize, 1),
                    &cols,
                    (1, width as isize),
                );
                if input_gradient {
                    // dcols [k, width] = Wᵀ [k, co] · dy [co, width]
                    matmul(
                        k,
                        width,
                        co,
                        &mut dcols,
                        (width as isize, 1),
                        false,
                        w,
                        (1, k as isize),
                        &block,
                        (width as isize, 1),
                    );
                    for seg in &segments {
                        let dx_img = &mut dx_task[(seg.image - first) * image_len..][..image_len];
                        col2im(g, &dcols, seg, width, dx_img);
                    }
                }
                for (o, row) in block.chunks(width).enumerate() {
                    db[o] += row.iter().map(|&v| v as f64).sum::<f64>();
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
        &f32_values(x),
        &f32_values(weight),
        &f32_values(bias),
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
            &f32_values(&x),
            &f32_values(&weight),
            &f32_values(&dy),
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
mod tests {
    use super::*;
    use burn::nn::conv::Conv2dConfig;
    use burn::tensor::{Device, Distribution};

    fn max_abs_diff<const D: usize>(a: Tensor<D>, b: Tensor<D>) -> f32 {
        (a - b).abs().max().into_scalar::<f32>()
    }

    /// A convolution of the given geometry (bias on; `pad` 0 = valid).
    fn layer(ci: usize, co: usize, k: usize, stride: usize, pad: usize, device: &Device) -> Conv2d {
        Conv2dConfig::new([ci, co], [k, k])
            .with_stride([stride, stride])
            .with_padding(if pad == 0 {
                PaddingConfig2d::Valid
            } else {
                PaddingConfig2d::Explicit(pad, pad, pad, pad)
            })
            .init(device)
    }

    /// How two computations of one convolution differ (largest absolute
    /// differences), under a loss that weighs every output differently.
    struct Differences {
        dims: [usize; 4],
        y: f32,
        dx: f32,
        dw: f32,
        db: f32,
        /// Largest magnitude of the second computation's weight gradient.
        dw_scale: f32,
    }

    fn compare(
        conv: &Conv2d,
        x: Tensor<4>,
        a: impl Fn(Tensor<4>) -> Tensor<4>,
        b: impl Fn(Tensor<4>) -> Tensor<4>,
    ) -> Differences {
        let (y_a, y_b) = (a(x.clone()), b(x.clone()));
        assert_eq!(y_a.dims(), y_b.dims());
        let dims = y_b.dims();
        let y = max_abs_diff(y_a.clone(), y_b.clone());
        let weights = Tensor::<4>::random(dims, Distribution::Uniform(-1.0, 1.0), &x.device());
        let g_a = (y_a * weights.clone()).sum().backward();
        let g_b = (y_b * weights).sum().backward();
        let dx = max_abs_diff(x.grad(&g_a).unwrap(), x.grad(&g_b).unwrap());
        let w_b = conv.weight.grad(&g_b).unwrap();
        let dw_scale = w_b.clone().abs().max().into_scalar::<f32>();
        let dw = max_abs_diff(conv.weight.grad(&g_a).unwrap(), w_b);
        let bias = conv.bias.as_ref().unwrap();
        let db = max_abs_diff(bias.grad(&g_a).unwrap(), bias.grad(&g_b).unwrap());
        Differences {
            dims,
            y,
            dx,
            dw,
            db,
            dw_scale,
        }
    }

    /// The fast path against burn's own conv2d: output and the gradients of
    /// the input, the weight and the bias, for several geometries.
    #[test]
    fn fast_convolution_matches_burn() {
        let device = Device::flex().autodiff();
        device.seed(3);
        assert!(is_flex(&device));
        for &(ci, co, k, stride, pad, h, w, batch) in &[
            (3, 8, 5, 2, 2, 13, 11, 5),
            (8, 8, 5, 1, 2, 9, 9, 3),
            (4, 6, 3, 1, 1, 7, 8, 9),
            (2, 3, 3, 2, 0, 8, 7, 2),
            // Large outputs: bands of rows of one image per block.
            (3, 4, 5, 2, 2, 61, 61, 2),
            (2, 3, 3, 1, 1, 40, 30, 3),
        ] {
            let conv = layer(ci, co, k, stride, pad, &device);
            let x =
                Tensor::<4>::random([batch, ci, h, w], Distribution::Uniform(-1.0, 1.0), &device)
                    .require_grad();
            let d = compare(&conv, x, |x| conv2d(&conv, x), |x| conv.forward(x));
            assert!(d.y < 1e-5);
            assert!(
                d.dx < 1e-4 && d.dw < 1e-4 && d.db < 1e-4,
                "{ci}->{co} k{k} s{stride}: dx {} dw {} db {}",
                d.dx,
                d.dw,
                d.db
            );
        }
    }

    /// The banded convolution (the path of devices other than flex) equals
    /// one convolution: output and every gradient, with bands that touch
    /// the top, the bottom and neither border, strides 1 and 2.
    #[test]
    fn banded_convolution_equals_one_convolution() {
        let device = Device::flex().autodiff();
        device.seed(4);
        for &(ci, co, k, stride, pad, h, w) in &[
            (3, 4, 5, 1, 2, 200, 200),
            (2, 3, 5, 1, 1, 190, 190),
            (3, 2, 5, 2, 2, 400, 400),
            (2, 2, 3, 1, 0, 300, 130),
        ] {
            let conv = layer(ci, co, k, stride, pad, &device);
            let x = Tensor::<4>::random([2, ci, h, w], Distribution::Uniform(-1.0, 1.0), &device)
                .require_grad();
            let d = compare(&conv, x, |x| banded(&conv, x, pad), |x| conv.forward(x));
            let [_, _, h_out, w_out] = d.dims;
            assert!(
                h_out * w_out > 2 * BAND_POSITIONS,
                "{h_out} x {w_out}: one band only"
            );
            assert!(d.y < 1e-5);
            let scale = d.dw_scale.max(1.0);
            assert!(
                d.dx < 1e-4 && d.dw < 1e-4 * scale && d.db < 1e-4 * scale,
                "{ci}->{co} k{k} s{stride} p{pad}: dx {} dw {} db {}",
                d.dx,
                d.dw,
                d.db
            );
        }
    }

    /// The result does not depend on how many threads run it.
    #[test]
    fn fast_convolution_is_thread_count_independent() {
        let g = ConvGeometry {
            in_channels: 3,
            out_channels: 4,
            kernel: [5, 5],
            stride: 2,
            padding: 2,
            height: 15,
            width: 15,
        };
        let batch = 11;
        let mut state = 1u32;
        let mut next = || {
            state = state.wrapping_mul(1664525).wrapping_add(1013904223);
            (state >> 8) as f32 / (1 << 24) as f32 - 0.5
        };
        let x: Vec<f32> = (0..batch * 3 * 15 * 15).map(|_| next()).collect();
        let w: Vec<f32> = (0..4 * g.patch_len()).map(|_| next()).collect();
        let dy: Vec<f32> = (0..batch * 4 * g.positions()).map(|_| next()).collect();
        let run = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| backward_values(batch, &g, &x, &w, &dy, true))
        };
        assert_eq!(run(1), run(3));
    }
}
