//! The touch CNN of appendix C.1, Table 5: the 121 × 121 × 3 touch image
//! (pixel/255) through 20 convolutions 5 × 5 (padding 2) with batch norm and
//! ReLU, then 7 fully connected layers to the 25 × 3 vertex offsets of a
//! touch chart (sensor frame), added to the chart template.
//!
//! | layers | channels | stride | output |
//! |---|---|---|---|
//! | 1 | 3 → 8 | 2 | 8 × 61 × 61 |
//! | 2–4 | 8 → 8 | 1 | 8 × 61 × 61 |
//! | 5 | 8 → 16 | 2 | 16 × 31 × 31 |
//! | 6–8 | 16 → 16 | 1 | 16 × 31 × 31 |
//! | 9 | 16 → 32 | 2 | 32 × 16 × 16 |
//! | 10–12 | 32 → 32 | 1 | 32 × 16 × 16 |
//! | 13 | 32 → 64 | 2 | 64 × 8 × 8 |
//! | 14–16 | 64 → 64 | 1 | 64 × 8 × 8 |
//! | 17 | 64 → 128 | 2 | 128 × 4 × 4 |
//! | 18–20 | 128 → 128 | 1 | 128 × 4 × 4 |
//! | 21–26 | FC 2048 → 2048 → 1024 → 512 → 256 → 128 → 75, ReLU | | |
//! | 27 | FC 75 → 75 | | 25 × 3 |
//!
//! (Table 5 lists layer 10's input as (8); we read it as (9), a typo: with
//! (8) layer 9 would be unused.) Convolutions have biases, as PyTorch's
//! default; the parameter count is 8,911,303 (see `PARAMETERS`).

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, Linear, LinearConfig, PaddingConfig2d};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};

use activetouch_geometry::chart::{VERTICES, template};
use activetouch_training::conv::conv2d;
use activetouch_training::norm::batch_norm_relu;

/// (input channels, output channels, stride) of the 20 convolutions.
pub const CONVOLUTIONS: [(usize, usize, usize); 20] = [
    (3, 8, 2),
    (8, 8, 1),
    (8, 8, 1),
    (8, 8, 1),
    (8, 16, 2),
    (16, 16, 1),
    (16, 16, 1),
    (16, 16, 1),
    (16, 32, 2),
    (32, 32, 1),
    (32, 32, 1),
    (32, 32, 1),
    (32, 64, 2),
    (64, 64, 1),
    (64, 64, 1),
    (64, 64, 1),
    (64, 128, 2),
    (128, 128, 1),
    (128, 128, 1),
    (128, 128, 1),
];

/// Widths of the fully connected layers, input first.
pub const FULLY_CONNECTED: [usize; 8] = [2048, 2048, 1024, 512, 256, 128, 75, 75];

/// Trainable parameters, counted by hand from Table 5: a convolution has
/// 25·c_in·c_out weights + c_out biases, its batch norm 2·c_out (scale and
/// shift); a fully connected layer in·out + out.
///   convolutions + batch norms: 624 + 3·1,624 + 3,248 + 3·6,448 + 12,896 +
///   3·25,696 + 51,392 + 3·102,592 + 205,184 + 3·409,984 = 1,912,376;
///   fully connected: 4,196,352 + 2,098,176 + 524,800 + 131,328 + 32,896 +
///   9,675 + 5,700 = 6,998,927; total 8,911,303.
pub const PARAMETERS: usize = 8_911_303;

/// Batch norms' running means and variances (2 per channel, 992 channels):
/// state saved with the weights but not trained; burn's `num_params`
/// counts them, giving `PARAMETERS + RUNNING_STATISTICS` = 8,913,287.
pub const RUNNING_STATISTICS: usize = 1_984;

/// Side of the input image.
pub const INPUT: usize = 121;

/// Floats of one touch's convolution outputs (each layer's, once): what a
/// training step holds per touch at least.
pub fn activations_per_touch() -> usize {
    let mut side = INPUT;
    CONVOLUTIONS
        .iter()
        .map(|&(_, out, stride)| {
            side = side.div_ceil(stride);
            side * side * out
        })
        .sum()
}

/// Scale of the network's raw output (metres per unit): offsets start
/// within millimetres of the template.
const OFFSET_SCALE: f64 = 0.01;

#[derive(Module, Debug)]
pub struct TouchCnn {
    convs: Vec<Conv2d>,
    norms: Vec<BatchNorm>,
    fcs: Vec<Linear>,
}

impl TouchCnn {
    /// A freshly initialised network on `device` (seed the device first for
    /// reproducible weights).
    pub fn new(device: &Device) -> Self {
        let convs = CONVOLUTIONS
            .iter()
            .map(|&(i, o, s)| {
                Conv2dConfig::new([i, o], [5, 5])
                    .with_stride([s, s])
                    .with_padding(PaddingConfig2d::Explicit(2, 2, 2, 2))
                    .init(device)
            })
            .collect();
        let norms = CONVOLUTIONS
            .iter()
            .map(|&(_, o, _)| BatchNormConfig::new(o).init(device))
            .collect();
        let fcs = FULLY_CONNECTED
            .windows(2)
            .map(|w| LinearConfig::new(w[0], w[1]).init(device))
            .collect();
        TouchCnn { convs, norms, fcs }
    }

    /// The feature maps after each convolution block, for shape checks.
    pub fn conv_shapes(&self, images: Tensor<4>) -> Vec<[usize; 4]> {
        let mut x = images;
        let mut shapes = Vec::new();
        for (conv, norm) in self.convs.iter().zip(&self.norms) {
            x = batch_norm_relu(norm, conv2d(conv, x));
            shapes.push(x.dims());
        }
        shapes
    }

    /// Chart vertices in the sensor frame, [B, 25, 3], of touch images
    /// [B, 3, 121, 121] with values in 0..1.
    pub fn forward(&self, images: Tensor<4>) -> Tensor<3> {
        let [batch, _, _, _] = images.dims();
        let mut x = images;
        for (conv, norm) in self.convs.iter().zip(&self.norms) {
            x = batch_norm_relu(norm, conv2d(conv, x));
        }
        let mut h: Tensor<2> = x.reshape([batch, FULLY_CONNECTED[0]]);
        let last = self.fcs.len() - 1;
        for (k, fc) in self.fcs.iter().enumerate() {
            h = activetouch_training::linear::linear(fc, h);
            if k < last {
                h = relu(h);
            }
        }
        let offsets: Tensor<3> = h.mul_scalar(OFFSET_SCALE).reshape([batch, VERTICES, 3]);
        let t: Vec<f32> = template().iter().flatten().copied().collect();
        let template: Tensor<3> =
            Tensor::<1>::from_floats(t.as_slice(), &offsets.device()).reshape([1, VERTICES, 3]);
        offsets + template
    }
}

/// Moves sensor-frame points [B, N, 3] to the object frame with rotations
/// [B, 3, 3] (sensor → object) and translations [B, 3].
pub fn to_object_frame(
    points: Tensor<3>,
    rotations: Tensor<3>,
    translations: Tensor<2>,
) -> Tensor<3> {
    points.matmul(rotations.swap_dims(1, 2)) + translations.unsqueeze_dim::<3>(1)
}
