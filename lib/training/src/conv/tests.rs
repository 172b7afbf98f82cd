use super::*;
use burn::nn::PaddingConfig2d;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::tensor::Tensor;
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
    for &(ci, co, k, stride, pad, h, w, batch, path) in &[
        // Strides and kernels the direct convolution does not serve.
        (3, 8, 5, 3, 2, 13, 11, 5, Computation::Lowering),
        (2, 3, 7, 1, 3, 9, 8, 2, Computation::Lowering),
        // Large outputs: bands of rows of one image per block.
        (2, 3, 7, 1, 3, 40, 30, 3, Computation::Lowering),
        (3, 4, 5, 3, 2, 61, 61, 2, Computation::Lowering),
        // Stride 1, rows narrower than a tile: the direct convolution's
        // tiles over several rows (the touch CNN's 8- and 4-pixel maps,
        // a 3 x 3 kernel, a map of fewer positions than a tile).
        (8, 8, 5, 1, 2, 9, 9, 3, Computation::Direct),
        (7, 9, 5, 1, 2, 8, 8, 2, Computation::Direct),
        (13, 7, 5, 1, 2, 4, 4, 3, Computation::Direct),
        (4, 6, 3, 1, 1, 7, 8, 9, Computation::Direct),
        (3, 2, 5, 1, 1, 4, 3, 2, Computation::Direct),
        // Stride 1, rows of 16 pixels or more: the direct convolution
        // (tiles of 6 output channels and a remainder; a last tile part
        // empty; the touch and vision CNNs' paddings).
        (2, 3, 3, 1, 1, 40, 30, 3, Computation::Direct),
        (6, 7, 5, 1, 1, 23, 37, 2, Computation::Direct),
        (8, 8, 5, 1, 2, 19, 61, 2, Computation::Direct),
        (1, 13, 5, 1, 2, 16, 16, 3, Computation::Direct),
        // Stride 2, output rows of 16 pixels or more: the phase planes
        // (the touch CNN's padding 2, the vision CNN's padding 1 with a
        // dropped row and column, odd sizes, 3 × 3 and 7 × 7 kernels).
        (3, 4, 5, 2, 2, 61, 61, 2, Computation::Phases),
        (3, 8, 5, 2, 2, 33, 35, 2, Computation::Phases),
        (6, 16, 5, 2, 1, 34, 41, 2, Computation::Phases),
        (4, 6, 3, 2, 1, 21, 33, 3, Computation::Phases),
        (2, 3, 7, 2, 3, 37, 40, 2, Computation::Phases),
        // Stride 2 to narrow rows: the phase planes in tiles over rows.
        (3, 8, 5, 2, 2, 13, 11, 5, Computation::Phases),
        (2, 3, 3, 2, 0, 8, 7, 2, Computation::Phases),
        (9, 11, 5, 2, 2, 16, 16, 2, Computation::Phases),
    ] {
        let g = ConvGeometry {
            in_channels: ci,
            out_channels: co,
            kernel: [k, k],
            stride,
            padding: pad,
            height: h,
            width: w,
        };
        assert_eq!(computation(&g), path, "{g:?}");
        let conv = layer(ci, co, k, stride, pad, &device);
        let x = Tensor::<4>::random([batch, ci, h, w], Distribution::Uniform(-1.0, 1.0), &device)
            .require_grad();
        let d = compare(&conv, x, |x| conv2d(&conv, x), |x| conv.forward(x));
        assert!(d.y < 1e-5, "{g:?}: y {}", d.y);
        // The weight gradient sums thousands of products (up to 2,318
        // positions here): relative to its size.
        assert!(
            d.dx < 1e-4 && d.dw < 1e-5 * d.dw_scale.max(10.0) && d.db < 1e-4,
            "{ci}->{co} k{k} s{stride}: dx {} dw {} of {} db {}",
            d.dx,
            d.dw,
            d.dw_scale,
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

/// The result does not depend on how many threads run it: the lowering
/// (a stride it does not serve), the direct convolution (stride 1, wide
/// and narrow rows) and the phase planes (stride 2).
#[test]
fn fast_convolution_is_thread_count_independent() {
    for (stride, width) in [(3, 15), (1, 20), (1, 8), (2, 40)] {
        thread_count_independent(ConvGeometry {
            in_channels: 3,
            out_channels: 4,
            kernel: [5, 5],
            stride,
            padding: 2,
            height: 15,
            width,
        });
    }
}

fn thread_count_independent(g: ConvGeometry) {
    let batch = 11;
    let mut state = 1u32;
    let mut next = || {
        state = state.wrapping_mul(1664525).wrapping_add(1013904223);
        (state >> 8) as f32 / (1 << 24) as f32 - 0.5
    };
    let x: Vec<f32> = (0..batch * 3 * g.height * g.width)
        .map(|_| next())
        .collect();
    let w: Vec<f32> = (0..4 * g.patch_len()).map(|_| next()).collect();
    let dy: Vec<f32> = (0..batch * 4 * g.positions()).map(|_| next()).collect();
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                (
                    forward_values(batch, &g, &x, &w, &[0.5; 4]),
                    backward_values(batch, &g, &x, &w, &dy, true),
                )
            })
    };
    assert_eq!(run(1), run(3));
}
