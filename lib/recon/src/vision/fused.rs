//! Bilinear sampling of one feature map at the vertices' projections as
//! one operation on burn's flex backend with autodiff (training): the
//! forward computes what [`bilinear`](super::bilinear)'s tensor operations
//! compute, the same f32 operations in the same order (the same digits);
//! the backward scatters the output gradient into one map gradient (each
//! channel's planes by one task, vertices in order) and sums, per vertex,
//! the derivatives of the column and row. The tensor path instead builds
//! four index tensors, four gathers and their four scatter-adds, each into
//! a zeroed gradient of the whole map, and a dozen [B, N, C] products.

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

use super::IMAGE;

#[backend_extension(Flex, Autodiff)]
pub trait FusedBilinear: burn::backend::Backend {
    /// `map [U, C, H, W]`, `col`, `row` `[B, N]` (pixels of the vision
    /// image), instance `b` reading image `images[b]` → `[B, N, C]`.
    fn fused_bilinear(
        map: FloatTensor<Self>,
        col: FloatTensor<Self>,
        row: FloatTensor<Self>,
        images: Vec<usize>,
    ) -> FloatTensor<Self>;
}

/// Where one vertex samples: its cell's top-left pixel (column, row), the
/// fractions inside the cell, and whether the clamps of the column and
/// the row let their gradients through.
#[derive(Clone, Copy)]
struct Sample {
    x0: usize,
    y0: usize,
    fu: f32,
    fv: f32,
    col_inside: bool,
    row_inside: bool,
}

/// A map's geometry and the scale from vision-image pixels to its pixels.
#[derive(Clone, Copy, Debug)]
struct MapShape {
    images: usize,
    channels: usize,
    height: usize,
    width: usize,
    /// `(w − 1)/(IMAGE − 1)` and `(h − 1)/(IMAGE − 1)` as f32 (burn casts
    /// a scalar to the tensor's dtype).
    sx: f32,
    sy: f32,
}

impl MapShape {
    fn of(map: &FlexTensor) -> MapShape {
        let s = map.layout().shape();
        assert!(
            s.num_dims() == 4,
            "fused_bilinear: the map must be [U, C, H, W]"
        );
        let (h, w) = (s[2], s[3]);
        MapShape {
            images: s[0],
            channels: s[1],
            height: h,
            width: w,
            sx: ((w as f64 - 1.0) / (IMAGE as f64 - 1.0)) as f32,
            sy: ((h as f64 - 1.0) / (IMAGE as f64 - 1.0)) as f32,
        }
    }

    /// As [`bilinear`](super::bilinear): `u = clamp(col·sx, 0, w − 1)`,
    /// `x0 = max(min(⌊u⌋, w − 2), 0)`, `fu = u − x0` (the same for rows).
    fn sample(&self, col: f32, row: f32) -> Sample {
        let (w_max, h_max) = (
            (self.width as f64 - 1.0) as f32,
            (self.height as f64 - 1.0) as f32,
        );
        let (uc, vr) = (col * self.sx, row * self.sy);
        let u = uc.min(w_max).max(0.0);
        let v = vr.min(h_max).max(0.0);
        let x0 = u.floor().min(self.width as f32 - 2.0).max(0.0);
        let y0 = v.floor().min(self.height as f32 - 2.0).max(0.0);
        Sample {
            x0: x0 as usize,
            y0: y0 as usize,
            fu: u - x0,
            fv: v - y0,
            // burn's clamp is a clamp_max then a clamp_min, each passing
            // the gradient where it leaves the value as it is.
            col_inside: (0.0..=w_max).contains(&uc),
            row_inside: (0.0..=h_max).contains(&vr),
        }
    }

    /// The offsets in one (image, channel) plane of the cell's corners
    /// (0, 0), (1, 0), (0, 1), (1, 1).
    fn corners(&self, s: &Sample) -> [usize; 4] {
        let (w, h) = (self.width, self.height);
        let pixel = |du: usize, dv: usize| (s.y0 + dv).min(h - 1) * w + (s.x0 + du).min(w - 1);
        [pixel(0, 0), pixel(1, 0), pixel(0, 1), pixel(1, 1)]
    }
}

/// The four corners' weights, as the tensor path forms them.
fn weights(s: &Sample) -> [f32; 4] {
    let (one_u, one_v) = (-s.fu + 1.0, -s.fv + 1.0);
    [one_u * one_v, s.fu * one_v, one_u * s.fv, s.fu * s.fv]
}

/// Vertices per parallel task (fixed: the same digits whatever the threads).
const CHUNK: usize = 256;

fn samples(shape: &MapShape, col: &[f32], row: &[f32]) -> Vec<Sample> {
    col.iter()
        .zip(row)
        .map(|(&c, &r)| shape.sample(c, r))
        .collect()
}

fn check(shape: &MapShape, col: &FlexTensor, row: &FlexTensor, images: &[usize]) -> [usize; 2] {
    let s = col.layout().shape();
    assert!(
        s.num_dims() == 2 && row.layout().shape() == s,
        "fused_bilinear: col and row must be [B, N]"
    );
    assert_eq!(images.len(), s[0], "one image per instance");
    assert!(
        images.iter().all(|&i| i < shape.images),
        "an image index outside the {} maps",
        shape.images
    );
    [s[0], s[1]]
}

fn forward(map: &FlexTensor, col: &FlexTensor, row: &FlexTensor, images: &[usize]) -> FlexTensor {
    let shape = MapShape::of(map);
    let [b, n] = check(&shape, col, row, images);
    let (c, plane) = (shape.channels, shape.height * shape.width);
    let values = host_f32(map, "fused_bilinear");
    let samples = samples(
        &shape,
        &host_f32(col, "fused_bilinear"),
        &host_f32(row, "fused_bilinear"),
    );
    let mut out = vec![0.0f32; b * n * c];
    out.par_chunks_mut((c * CHUNK).max(1))
        .enumerate()
        .for_each(|(task, out)| {
            for (j, out) in out.chunks_exact_mut(c).enumerate() {
                let k = task * CHUNK + j;
                let s = &samples[k];
                let w = weights(s);
                let corners = shape.corners(s);
                let image = &values[images[k / n] * c * plane..][..c * plane];
                for (ch, o) in out.iter_mut().enumerate() {
                    let p = &image[ch * plane..][..plane];
                    let v = corners.map(|at| p[at]);
                    *o = v[0] * w[0] + v[1] * w[1] + v[2] * w[2] + v[3] * w[3];
                }
            }
        });
    FlexTensor::from_data(TensorData::new(out, [b, n, c]))
}

/// The map gradient `[U, C, H, W]` of the output gradient `g [B, N, C]`:
/// one task per channel, vertices in order, the four corners in order.
fn map_gradient(
    shape: &MapShape,
    samples: &[Sample],
    images: &[usize],
    n: usize,
    g: &[f32],
) -> Vec<f32> {
    let (u, c, plane) = (shape.images, shape.channels, shape.height * shape.width);
    // [C, U, H·W] while it is summed (each task's planes side by side),
    // then laid out [U, C, H·W].
    let mut by_channel = vec![0.0f32; c * u * plane];
    by_channel
        .par_chunks_mut((u * plane).max(1))
        .enumerate()
        .for_each(|(ch, planes)| {
            for (k, s) in samples.iter().enumerate() {
                let gk = g[k * c + ch];
                if gk == 0.0 {
                    continue;
                }
                let w = weights(s);
                let p = &mut planes[images[k / n] * plane..][..plane];
                for (at, w) in shape.corners(s).into_iter().zip(w) {
                    p[at] += gk * w;
                }
            }
        });
    if u == 1 {
        return by_channel;
    }
    let mut out = vec![0.0f32; u * c * plane];
    for (ch, planes) in by_channel.chunks_exact(u * plane).enumerate() {
        for (img, p) in planes.chunks_exact(plane).enumerate() {
            out[(img * c + ch) * plane..][..plane].copy_from_slice(p);
        }
    }
    out
}

/// The column and row gradients `[B, N]` each.
fn coordinate_gradients(
    shape: &MapShape,
    values: &[f32],
    samples: &[Sample],
    images: &[usize],
    n: usize,
    g: &[f32],
) -> (Vec<f32>, Vec<f32>) {
    let (c, plane) = (shape.channels, shape.height * shape.width);
    let per_vertex: Vec<(f32, f32)> = samples
        .par_chunks(CHUNK)
        .enumerate()
        .flat_map_iter(|(task, chunk)| {
            chunk.iter().enumerate().map(move |(j, s)| {
                let k = task * CHUNK + j;
                let corners = shape.corners(s);
                let image = &values[images[k / n] * c * plane..][..c * plane];
                let (one_u, one_v) = (-s.fu + 1.0, -s.fv + 1.0);
                let (mut du, mut dv) = (0.0f32, 0.0f32);
                for ch in 0..c {
                    let p = &image[ch * plane..][..plane];
                    let [v00, v10, v01, v11] = corners.map(|at| p[at]);
                    let gk = g[k * c + ch];
                    du += gk * ((v10 - v00) * one_v + (v11 - v01) * s.fv);
                    dv += gk * ((v01 - v00) * one_u + (v11 - v10) * s.fu);
                }
                let du = if s.col_inside { du * shape.sx } else { 0.0 };
                let dv = if s.row_inside { dv * shape.sy } else { 0.0 };
                (du, dv)
            })
        })
        .collect();
    per_vertex.into_iter().unzip()
}

impl FusedBilinear for Flex {
    fn fused_bilinear(
        map: FlexTensor,
        col: FlexTensor,
        row: FlexTensor,
        images: Vec<usize>,
    ) -> FlexTensor {
        forward(&map, &col, &row, &images)
    }
}

#[derive(Debug)]
struct FusedBilinearBackward;

/// What the backward pass reads: the map, the coordinates, the images.
#[derive(Debug, Clone)]
struct Saved {
    map: FlexTensor,
    col: FlexTensor,
    row: FlexTensor,
    images: Vec<usize>,
}

impl Backward<Flex, 3> for FusedBilinearBackward {
    type State = Saved;

    fn backward(self, ops: Ops<Saved, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [map_node, col_node, row_node] = ops.parents;
        let g = grads.consume::<Flex>(&ops.node);
        let saved = ops.state;
        let shape = MapShape::of(&saved.map);
        let [b, n] = check(&shape, &saved.col, &saved.row, &saved.images);
        let g = host_f32(&g, "fused_bilinear");
        let samples = samples(
            &shape,
            &host_f32(&saved.col, "fused_bilinear"),
            &host_f32(&saved.row, "fused_bilinear"),
        );
        if col_node.is_some() || row_node.is_some() {
            let values = host_f32(&saved.map, "fused_bilinear");
            let (dcol, drow) =
                coordinate_gradients(&shape, &values, &samples, &saved.images, n, &g);
            if let Some(node) = col_node {
                grads.register::<Flex>(
                    node.id,
                    FlexTensor::from_data(TensorData::new(dcol, [b, n])),
                );
            }
            if let Some(node) = row_node {
                grads.register::<Flex>(
                    node.id,
                    FlexTensor::from_data(TensorData::new(drow, [b, n])),
                );
            }
        }
        if let Some(node) = map_node {
            let dmap = map_gradient(&shape, &samples, &saved.images, n, &g);
            let dims = [shape.images, shape.channels, shape.height, shape.width];
            grads.register::<Flex>(node.id, FlexTensor::from_data(TensorData::new(dmap, dims)));
        }
    }
}

impl<C: CheckpointStrategy> FusedBilinear for Autodiff<Flex, C> {
    fn fused_bilinear(
        map: FloatTensor<Self>,
        col: FloatTensor<Self>,
        row: FloatTensor<Self>,
        images: Vec<usize>,
    ) -> FloatTensor<Self> {
        let output = forward(map.primitive(), col.primitive(), row.primitive(), &images);
        match FusedBilinearBackward
            .prepare::<C>([map.node(), col.node(), row.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let saved = Saved {
                    map: map.primitive().clone(),
                    col: col.primitive().clone(),
                    row: row.primitive().clone(),
                    images,
                };
                prep.finish(saved, output)
            }
            OpsKind::UnTracked(prep) => prep.finish(output),
        }
    }
}

/// [`bilinear`](super::bilinear) through the fused operation.
pub fn bilinear(map: Tensor<4>, images: Vec<usize>, col: Tensor<2>, row: Tensor<2>) -> Tensor<3> {
    Tensor::from_dispatch(<burn::backend::Dispatch as FusedBilinear>::fused_bilinear(
        map.into_dispatch(),
        col.into_dispatch(),
        row.into_dispatch(),
        images,
    ))
}
