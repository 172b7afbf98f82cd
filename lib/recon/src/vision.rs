//! The image side of the V&T model: the VGG-like CNN of Table 6 and
//! perceptual feature pooling (assets/paper.md §5) with the vision camera.
//!
//! Table 6 read with the stated output sizes: every convolution 5 × 5 with
//! batch norm and ReLU; layer 1 padding 2, the others padding 1; stride 2
//! at layers 3, 7 and 11. Channels 6, 6, 16, 16, 6, 16, 32, 32, 32, 32, 64,
//! 64, 64, 64 (layer 5's 6 as printed; layer 10's input read as (9), the
//! same typo as Table 5). Features of layers 2, 6, 10 and 14:
//! 6 + 16 + 32 + 64 = 118 per vertex.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, PaddingConfig2d};
use burn::tensor::{Device, Int, Tensor, TensorData};

use activetouch_training::conv::conv2d;
use activetouch_training::norm::batch_norm_relu;

/// (input channels, output channels, padding, stride) of Table 6.
pub const LAYERS: [(usize, usize, usize, usize); 14] = [
    (3, 6, 2, 1),
    (6, 6, 1, 1),
    (6, 16, 1, 2),
    (16, 16, 1, 1),
    (16, 6, 1, 1),
    (6, 16, 1, 1),
    (16, 32, 1, 2),
    (32, 32, 1, 1),
    (32, 32, 1, 1),
    (32, 32, 1, 1),
    (32, 64, 1, 2),
    (64, 64, 1, 1),
    (64, 64, 1, 1),
    (64, 64, 1, 1),
];

/// Layers (0-based) whose outputs are pooled: Table 6's 2, 6, 10, 14.
pub const POOLED: [usize; 4] = [1, 5, 9, 13];

/// Features per vertex.
pub const FEATURES: usize = 118;

/// Side of the vision image.
pub const IMAGE: usize = 256;

#[derive(Module, Debug)]
pub struct ImageCnn {
    convs: Vec<Conv2d>,
    norms: Vec<BatchNorm>,
}

impl ImageCnn {
    pub fn new(device: &Device) -> Self {
        let convs = LAYERS
            .iter()
            .map(|&(i, o, p, s)| {
                Conv2dConfig::new([i, o], [5, 5])
                    .with_stride([s, s])
                    .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
                    .init(device)
            })
            .collect();
        let norms = LAYERS
            .iter()
            .map(|&(_, o, _, _)| BatchNormConfig::new(o).init(device))
            .collect();
        ImageCnn { convs, norms }
    }

    /// The feature maps of the pooled layers for images [B, 3, 256, 256]
    /// (values 0..1).
    pub fn forward(&self, images: Tensor<4>) -> Vec<Tensor<4>> {
        let mut x = images;
        let mut maps = Vec::new();
        for (i, (conv, norm)) in self.convs.iter().zip(&self.norms).enumerate() {
            x = batch_norm_relu(norm, conv2d(conv, x));
            if POOLED.contains(&i) {
                maps.push(x.clone());
            }
        }
        maps
    }
}

/// The vision camera of a batch: object → camera rotation [B, 3, 3]
/// (applied as p·Rᵀ) and translation [B, 3], and tan(fov_y / 2) (the
/// renderer's convention: OpenGL camera looking down −z, pixel centres as
/// `activetouch_rendering::camera::CameraIntrinsics::pixel_direction`).
#[derive(Clone, Debug)]
pub struct VisionCameras {
    pub rotation: Tensor<3>,
    pub translation: Tensor<2>,
    pub tan_half_fov: f32,
}

/// Pixel coordinates (column, row) of object-frame points [B, N, 3] in the
/// 256 × 256 image: col = c + x/(d·t)·c, row = c − y/(d·t)·c with
/// c = 127.5, d = −z (camera frame).
pub fn project(points: Tensor<3>, cameras: &VisionCameras) -> (Tensor<2>, Tensor<2>) {
    let [b, n, _] = points.dims();
    let cam = points.matmul(cameras.rotation.clone().swap_dims(1, 2))
        + cameras.translation.clone().unsqueeze_dim::<3>(1);
    let x: Tensor<2> = cam.clone().slice([0..b, 0..n, 0..1]).reshape([b, n]);
    let y: Tensor<2> = cam.clone().slice([0..b, 0..n, 1..2]).reshape([b, n]);
    let depth: Tensor<2> = cam
        .slice([0..b, 0..n, 2..3])
        .reshape([b, n])
        .neg()
        .clamp_min(1e-3);
    let c = (IMAGE as f64 - 1.0) / 2.0;
    let scale = c / cameras.tan_half_fov as f64;
    let col = (x / depth.clone()).mul_scalar(scale).add_scalar(c);
    let row = (y / depth).mul_scalar(-scale).add_scalar(c);
    (col, row)
}

mod fused;

static FUSED_POOLING: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(true);

/// Turns the fused bilinear sampling of training on or off (on by
/// default): off, [`bilinear`] is built from tensor operations, for
/// comparisons.
pub fn set_fused_pooling(on: bool) {
    FUSED_POOLING.store(on, std::sync::atomic::Ordering::Relaxed);
}

/// Bilinear samples of `maps [U, C, H, W]` at image pixels (col, row)
/// [B, N] (rescaled to the map, corners aligned, clamped to its edges) →
/// [B, N, C]; instance b samples map `image_of[b]` (`None`: map b).
/// Differentiable in the map and in the coordinates.
pub fn bilinear(
    map: Tensor<4>,
    image_of: Option<&[i64]>,
    col: Tensor<2>,
    row: Tensor<2>,
) -> Tensor<3> {
    let u = map.dims()[0];
    let b = col.dims()[0];
    let device = map.device();
    let images: Vec<i64> = match image_of {
        Some(index) => index.to_vec(),
        None => (0..b as i64).collect(),
    };
    assert_eq!(images.len(), b, "one image per instance");
    assert!(
        images.iter().all(|&i| (0..u as i64).contains(&i)),
        "an image index outside the {u} maps"
    );
    if FUSED_POOLING.load(std::sync::atomic::Ordering::Relaxed)
        && activetouch_training::device::fused_host_operations()
        && activetouch_training::conv::is_flex(&device)
        && map.dtype() == burn::tensor::DType::F32
    {
        let images = images.iter().map(|&i| i as usize).collect();
        return fused::bilinear(map, images, col, row);
    }
    bilinear_tensors(map, &images, col, row)
}

/// [`bilinear`] from burn's tensor operations.
fn bilinear_tensors(map: Tensor<4>, images: &[i64], col: Tensor<2>, row: Tensor<2>) -> Tensor<3> {
    let [u, c, h, w] = map.dims();
    let [b, n] = col.dims();
    let device = map.device();
    let sx = (w as f64 - 1.0) / (IMAGE as f64 - 1.0);
    let sy = (h as f64 - 1.0) / (IMAGE as f64 - 1.0);
    let u_px = col.mul_scalar(sx).clamp(0.0, w as f64 - 1.0);
    let v_px = row.mul_scalar(sy).clamp(0.0, h as f64 - 1.0);
    let uv: Vec<f32> = u_px
        .clone()
        .into_data()
        .try_to_vec::<f32>()
        .expect("f32 coordinates");
    let vv: Vec<f32> = v_px
        .clone()
        .into_data()
        .try_to_vec::<f32>()
        .expect("f32 coordinates");
    let (u0, v0) = (cell_corners(&uv, w), cell_corners(&vv, h));
    // One flat index per (instance, vertex, channel) into the maps as
    // they lie in memory, so that sampling and its gradient need no
    // per-instance copy of the maps (nor a permuted view: gradients stay
    // contiguous).
    let flat: Tensor<1> = map.reshape([u * c * h * w]);
    let corner = |du: usize, dv: usize| -> Tensor<1, Int> {
        let mut idx: Vec<i64> = Vec::with_capacity(b * n * c);
        for (k, (&x, &y)) in u0.iter().zip(&v0).enumerate() {
            let pixel = (y as usize + dv).min(h - 1) * w + (x as usize + du).min(w - 1);
            let first = images[k / n] * (c * h * w) as i64 + pixel as i64;
            idx.extend((0..c).map(|ch| first + (ch * h * w) as i64));
        }
        Tensor::<1, Int>::from_data(TensorData::new(idx, [b * n * c]), &device)
    };
    let fu = u_px - Tensor::<2>::from_data(TensorData::new(u0.clone(), [b, n]), &device);
    let fv = v_px - Tensor::<2>::from_data(TensorData::new(v0.clone(), [b, n]), &device);
    let sample =
        |du, dv| -> Tensor<3> { flat.clone().select(0, corner(du, dv)).reshape([b, n, c]) };
    let (fu, fv) = (fu.unsqueeze_dim::<3>(2), fv.unsqueeze_dim::<3>(2));
    let one_u = fu.clone().neg().add_scalar(1.0);
    let one_v = fv.clone().neg().add_scalar(1.0);
    sample(0, 0) * (one_u.clone() * one_v.clone())
        + sample(1, 0) * (fu.clone() * one_v)
        + sample(0, 1) * (one_u * fv.clone())
        + sample(1, 1) * (fu * fv)
}

/// The top-left pixel of the 2 × 2 cell of each coordinate (pixels, a map
/// `size` wide), so that the cell lies inside the map.
fn cell_corners(coordinates: &[f32], size: usize) -> Vec<f32> {
    coordinates
        .iter()
        .map(|x| x.floor().min(size as f32 - 2.0).max(0.0))
        .collect()
}

/// `[U, C, H, W]` values (row-major) rearranged channel-last, `[U, H, W, C]`:
/// a pixel's channels side by side, as [`pool_values`] reads them.
pub(crate) fn channels_last(values: &[f32], [u, c, h, w]: [usize; 4]) -> Vec<f32> {
    assert_eq!(values.len(), u * c * h * w, "[U, C, H, W] values");
    let mut out = vec![0.0f32; values.len()];
    for (i, image) in values.chunks_exact(c * h * w).enumerate() {
        let out = &mut out[i * c * h * w..(i + 1) * c * h * w];
        for (ch, plane) in image.chunks_exact(h * w).enumerate() {
            for (p, &v) in plane.iter().enumerate() {
                out[p * c + ch] = v;
            }
        }
    }
    out
}

/// The host path of [`pool`] (plain CPU backend): the projection as
/// burn's, then every map's bilinear samples computed as [`bilinear`]
/// computes them (the same f32 operations in the same order: the same
/// digits, a test checks it), concatenated: `[B·N, 118]` values. `maps`
/// holds each map's dimensions `[U, C, H, W]` and its values channel-last
/// ([`channels_last`]).
pub(crate) fn pool_values(
    maps: &[([usize; 4], Vec<f32>)],
    image_of: Option<&[i64]>,
    points: Tensor<3>,
    cameras: &VisionCameras,
) -> Vec<f32> {
    let [b, n, _] = points.dims();
    let (col, row) = project(points, cameras);
    let col: Vec<f32> = col.into_data().try_to_vec::<f32>().expect("f32 columns");
    let row: Vec<f32> = row.into_data().try_to_vec::<f32>().expect("f32 rows");
    let images: Vec<i64> = match image_of {
        Some(index) => index.to_vec(),
        None => (0..b as i64).collect(),
    };
    assert_eq!(images.len(), b, "one image per instance");
    let features: usize = maps.iter().map(|(d, _)| d[1]).sum();
    let mut out = vec![0.0f32; b * n * features];
    let mut offset = 0;
    for ([u, c, h, w], map) in maps {
        let (u, c, h, w) = (*u, *c, *h, *w);
        assert!(
            images.iter().all(|&i| (0..u as i64).contains(&i)),
            "an image index outside the {u} maps"
        );
        // (burn multiplies by the scalar cast to f32 and clamps in f32.)
        let sx = ((w as f64 - 1.0) / (IMAGE as f64 - 1.0)) as f32;
        let sy = ((h as f64 - 1.0) / (IMAGE as f64 - 1.0)) as f32;
        let (w_max, h_max) = ((w as f64 - 1.0) as f32, (h as f64 - 1.0) as f32);
        for k in 0..b * n {
            let u_px = (col[k] * sx).max(0.0).min(w_max);
            let v_px = (row[k] * sy).max(0.0).min(h_max);
            let x0 = u_px.floor().min(w as f32 - 2.0).max(0.0);
            let y0 = v_px.floor().min(h as f32 - 2.0).max(0.0);
            let (fu, fv) = (u_px - x0, v_px - y0);
            let (one_u, one_v) = (-fu + 1.0, -fv + 1.0);
            let weights = [one_u * one_v, fu * one_v, one_u * fv, fu * fv];
            let pixel = |du: usize, dv: usize| {
                (y0 as usize + dv).min(h - 1) * w + (x0 as usize + du).min(w - 1)
            };
            let image = &map[images[k / n] as usize * c * h * w..][..c * h * w];
            // The four corners' channels (channel-last: side by side).
            let [c00, c10, c01, c11] =
                [pixel(0, 0), pixel(1, 0), pixel(0, 1), pixel(1, 1)].map(|p| &image[p * c..][..c]);
            let row_out = &mut out[k * features + offset..][..c];
            for ((((o, v00), v10), v01), v11) in
                row_out.iter_mut().zip(c00).zip(c10).zip(c01).zip(c11)
            {
                *o = v00 * weights[0] + v10 * weights[1] + v01 * weights[2] + v11 * weights[3];
            }
        }
        offset += c;
    }
    out
}

/// Perceptual feature pooling: the 118 features of every vertex
/// [B, N, 3] → [B, N, 118], instance b reading the maps of image
/// `image_of[b]` (`None`: image b).
pub fn pool(
    maps: &[Tensor<4>],
    image_of: Option<&[i64]>,
    points: Tensor<3>,
    cameras: &VisionCameras,
) -> Tensor<3> {
    let (col, row) = project(points, cameras);
    let parts = maps
        .iter()
        .map(|m| bilinear(m.clone(), image_of, col.clone(), row.clone()))
        .collect();
    Tensor::cat(parts, 2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_6_output_sizes_and_118_features() {
        let device = Device::flex();
        let cnn = ImageCnn::new(&device);
        let maps = cnn.forward(Tensor::<4>::zeros([1, 3, 256, 256], &device));
        let shapes: Vec<[usize; 4]> = maps.iter().map(|m| m.dims()).collect();
        assert_eq!(
            shapes,
            vec![
                [1, 6, 254, 254],
                [1, 16, 120, 120],
                [1, 32, 53, 53],
                [1, 64, 20, 20]
            ]
        );
        assert_eq!(shapes.iter().map(|s| s[1]).sum::<usize>(), FEATURES);
    }

    /// A point of known projection samples the pixel it lands on; between
    /// pixels the sample interpolates.
    #[test]
    fn pooling_samples_the_projected_pixel() {
        let device = Device::flex();
        // Identity camera 1 m in front: p_cam = p − (0, 0, 1).
        let cameras = VisionCameras {
            rotation: Tensor::<3>::from_floats(
                [[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]],
                &device,
            ),
            translation: Tensor::<2>::from_floats([[0.0, 0.0, -1.0]], &device),
            tan_half_fov: 0.5,
        };
        // A 256 × 256 map whose value is 1000·row + col.
        let values: Vec<f32> = (0..256 * 256)
            .map(|i| (1000 * (i / 256) + i % 256) as f32)
            .collect();
        let map = Tensor::<4>::from_data(TensorData::new(values, [1, 1, 256, 256]), &device);
        // x = (col − 127.5)/127.5 · 0.5 at depth 1 → col 200, row 40.
        let col = 200.0f32;
        let row = 40.0f32;
        let x = (col - 127.5) / 127.5 * 0.5;
        let y = -(row - 127.5) / 127.5 * 0.5;
        let mid = (200.5f32 - 127.5) / 127.5 * 0.5;
        let points = Tensor::<3>::from_floats([[[x, y, 0.0], [mid, y, 0.0]]], &device);
        let got: Vec<f32> = pool(&[map], None, points, &cameras)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert!((got[0] - 40_200.0).abs() < 0.05, "{}", got[0]);
        assert!((got[1] - 40_200.5).abs() < 0.05, "{}", got[1]);
    }
}

#[cfg(test)]
mod gradient_tests {
    use super::*;
    use burn::tensor::Distribution;

    /// The old formulation (maps per instance, gather along pixels) as a
    /// reference for values and gradients.
    fn bilinear_gather(map: Tensor<4>, col: Tensor<2>, row: Tensor<2>) -> Tensor<3> {
        let [b, c, h, w] = map.dims();
        let [_, n] = col.dims();
        let device = map.device();
        let sx = (w as f64 - 1.0) / (IMAGE as f64 - 1.0);
        let sy = (h as f64 - 1.0) / (IMAGE as f64 - 1.0);
        let u = col.mul_scalar(sx).clamp(0.0, w as f64 - 1.0);
        let v = row.mul_scalar(sy).clamp(0.0, h as f64 - 1.0);
        let uv: Vec<f32> = u.clone().into_data().try_to_vec::<f32>().unwrap();
        let vv: Vec<f32> = v.clone().into_data().try_to_vec::<f32>().unwrap();
        let (u0, v0) = (super::cell_corners(&uv, w), super::cell_corners(&vv, h));
        let corner = |du: usize, dv: usize| -> Tensor<3, Int> {
            let idx: Vec<i64> = u0
                .iter()
                .zip(&v0)
                .map(|(&x, &y)| {
                    ((y as usize + dv).min(h - 1) * w + (x as usize + du).min(w - 1)) as i64
                })
                .collect();
            Tensor::<3, Int>::from_data(TensorData::new(idx, [b, 1, n]), &device).repeat_dim(1, c)
        };
        let fu = u - Tensor::<2>::from_data(TensorData::new(u0.clone(), [b, n]), &device);
        let fv = v - Tensor::<2>::from_data(TensorData::new(v0.clone(), [b, n]), &device);
        let flat: Tensor<3> = map.reshape([b, c, h * w]);
        let sample = |du, dv| flat.clone().gather(2, corner(du, dv));
        let (fu, fv) = (fu.unsqueeze_dim::<3>(1), fv.unsqueeze_dim::<3>(1));
        let one_u = fu.clone().neg().add_scalar(1.0);
        let one_v = fv.clone().neg().add_scalar(1.0);
        let value = sample(0, 0) * (one_u.clone() * one_v.clone())
            + sample(1, 0) * (fu.clone() * one_v)
            + sample(0, 1) * (one_u * fv.clone())
            + sample(1, 1) * (fu * fv);
        value.swap_dims(1, 2)
    }

    #[test]
    fn bilinear_values_and_gradients_equal_the_gather_formulation() {
        let device = Device::flex().autodiff();
        device.seed(3);
        let map = Tensor::<4>::random([2, 3, 9, 7], Distribution::Uniform(-1.0, 1.0), &device);
        let col = Tensor::<2>::random([2, 11], Distribution::Uniform(-5.0, 260.0), &device);
        let row = Tensor::<2>::random([2, 11], Distribution::Uniform(-5.0, 260.0), &device);
        let weights = Tensor::<3>::random([2, 11, 3], Distribution::Uniform(-1.0, 1.0), &device);
        let grads_of = |f: &dyn Fn(Tensor<4>, Tensor<2>, Tensor<2>) -> Tensor<3>| {
            let m = map.clone().detach().require_grad();
            let c = col.clone().detach().require_grad();
            let r = row.clone().detach().require_grad();
            // The map as a network makes it: not a leaf, and read twice.
            let inner = m.clone().mul_scalar(2.0).exp();
            let out = f(inner.clone(), c.clone(), r.clone());
            let values: Vec<f32> = out.clone().into_data().try_to_vec().unwrap();
            let grads = ((out * weights.clone()).sum()
                + inner.powf_scalar(2.0).sum().mul_scalar(0.1))
            .backward();
            let g = |t: Vec<f32>| t;
            (
                values,
                g(m.grad(&grads).unwrap().into_data().try_to_vec().unwrap()),
                g(c.grad(&grads).unwrap().into_data().try_to_vec().unwrap()),
                g(r.grad(&grads).unwrap().into_data().try_to_vec().unwrap()),
            )
        };
        let fused = grads_of(&|m, c, r| bilinear(m, None, c, r));
        let new = grads_of(&|m, c, r| bilinear_tensors(m, &[0, 1], c, r));
        let old = grads_of(&|m, c, r| bilinear_gather(m, c, r));
        let close = |a: &[f32], b: &[f32], what: &str| {
            assert_eq!(a.len(), b.len());
            let worst = a
                .iter()
                .zip(b)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0f32, f32::max);
            assert!(worst < 1e-5, "{what}: differs by {worst}");
        };
        close(&new.0, &old.0, "values");
        close(&new.1, &old.1, "map gradient");
        close(&new.2, &old.2, "column gradient");
        close(&new.3, &old.3, "row gradient");
        // The fused sampling: the tensor operations' digits, gradients
        // within rounding.
        assert_eq!(fused.0, new.0, "fused values");
        close(&fused.1, &new.1, "fused map gradient");
        close(&fused.2, &new.2, "fused column gradient");
        close(&fused.3, &new.3, "fused row gradient");
    }
}
