//! A stride-2 convolution as a stride-1 one over the input's four phases,
//! so that the direct convolution serves it too (no patch matrix).
//!
//! Split the input `x [C, H, W]` into its phase planes
//! `P_(ry, rx)[c, j, i] = x[c, 2j + ry, 2i + rx]`, `⌈H/2⌉ × ⌈W/2⌉` each
//! (zero beyond the image). A kernel tap `ky` reads input row
//! `2·oy + ky − p = 2·(oy + a) + r` with `r = (ky − p) mod 2` and
//! `a = ⌊(ky − p)/2⌋`: row `oy + a` of the phase-`r` plane. So the
//! stride-2 convolution of `x` with a `k × k` kernel equals the stride-1
//! convolution of the `4·C` phase planes with a `k' × k'` kernel,
//! `k' = ⌊(k − 1 − p)/2⌋ + ⌈p/2⌉ + 1`, padding `⌈p/2⌉`, whose taps that
//! no `ky` maps to are zero (a 5 × 5 kernel becomes 3 × 3 over four times
//! the channels: 25 of 36 taps used). Its output can have one row or
//! column more than the stride-2 output; those are dropped (forward) or
//! given a zero gradient (backward).
//!
//! Gradients come back the same way: the weight gradient of every used
//! tap is the phase kernel's, the input gradient is the phase planes'
//! gradient put back in place.

use rayon::prelude::*;

use super::ConvGeometry;
use super::direct::{self, Input};

/// The stride-1 geometry over the phase planes and the first phase row
/// offset `a_min = −⌈p/2⌉`.
fn phase_geometry(g: &ConvGeometry) -> (ConvGeometry, isize) {
    let (k, p) = (g.kernel[0] as isize, g.padding as isize);
    let a_min = (-p).div_euclid(2);
    let a_max = (k - 1 - p).div_euclid(2);
    let t = ConvGeometry {
        in_channels: 4 * g.in_channels,
        out_channels: g.out_channels,
        kernel: [(a_max - a_min + 1) as usize; 2],
        stride: 1,
        padding: (-a_min) as usize,
        height: g.height.div_ceil(2),
        width: g.width.div_ceil(2),
    };
    (t, a_min)
}

/// Whether a stride-2 `g` goes through the phase planes: a square kernel
/// with a padding under its width, and phase geometry the direct
/// convolution serves.
pub(crate) fn suits(g: &ConvGeometry) -> bool {
    if g.stride != 2 || g.kernel[0] != g.kernel[1] || g.padding >= g.kernel[0] {
        return false;
    }
    let (t, _) = phase_geometry(g);
    direct::suits(&t) && t.out_height() >= g.out_height() && t.out_width() >= g.out_width()
}

/// The phase planes' gradient `[B, 4·C, ⌈H/2⌉, ⌈W/2⌉]` → `dx [B, C, H, W]`.
fn merge(batch: usize, g: &ConvGeometry, t: &ConvGeometry, planes: &[f32]) -> Vec<f32> {
    let (c, h, w) = (g.in_channels, g.height, g.width);
    let (hp, wp) = (t.height, t.width);
    let mut dx = vec![0.0f32; batch * c * h * w];
    dx.par_chunks_mut((c * h * w).max(1))
        .zip(planes.par_chunks((4 * c * hp * wp).max(1)))
        .for_each(|(dx, image)| merge_image(c, [h, w], [hp, wp], image, dx));
    dx
}

fn merge_image(c: usize, [h, w]: [usize; 2], [hp, wp]: [usize; 2], image: &[f32], dx: &mut [f32]) {
    for (phase, plane) in image.chunks_exact(c * hp * wp).enumerate() {
        let (ry, rx) = (phase / 2, phase % 2);
        for ch in 0..c {
            let dst = &mut dx[ch * h * w..][..h * w];
            for j in 0..hp {
                let row = 2 * j + ry;
                if row >= h {
                    break;
                }
                let src = &plane[(ch * hp + j) * wp..][..wp];
                let dst = &mut dst[row * w + rx..(row + 1) * w];
                for (d, &v) in dst.iter_mut().step_by(2).zip(src) {
                    *d = v;
                }
            }
        }
    }
}

/// For every tap `(ky, kx)` of `g`: its place `(phase, ay, ax)` in the
/// phase kernel.
fn taps(g: &ConvGeometry, a_min: isize) -> impl Iterator<Item = ([usize; 2], [usize; 3])> {
    let (k, p) = (g.kernel[0], g.padding as isize);
    let place = move |t: usize| {
        let s = t as isize - p;
        (s.rem_euclid(2) as usize, (s.div_euclid(2) - a_min) as usize)
    };
    (0..k).flat_map(move |ky| {
        (0..k).map(move |kx| {
            let ((ry, ay), (rx, ax)) = (place(ky), place(kx));
            ([ky, kx], [2 * ry + rx, ay, ax])
        })
    })
}

/// `w [C_out, C_in, k, k]` → the phase kernel `[C_out, 4·C_in, k', k']`.
fn phase_kernel(g: &ConvGeometry, t: &ConvGeometry, a_min: isize, w: &[f32]) -> Vec<f32> {
    let (ci, co, k, kp) = (g.in_channels, g.out_channels, g.kernel[0], t.kernel[0]);
    let mut wt = vec![0.0f32; co * 4 * ci * kp * kp];
    for o in 0..co {
        for c in 0..ci {
            for ([ky, kx], [phase, ay, ax]) in taps(g, a_min) {
                wt[((o * 4 * ci + phase * ci + c) * kp + ay) * kp + ax] =
                    w[((o * ci + c) * k + ky) * k + kx];
            }
        }
    }
    wt
}

/// `y [B, C_out, H_out, W_out]` of a stride-2 `g` (see [`suits`]).
pub(crate) fn forward(batch: usize, g: &ConvGeometry, x: &[f32], w: &[f32], b: &[f32]) -> Vec<f32> {
    let (t, a_min) = phase_geometry(g);
    let planes = Input::Phases { x, layer: *g };
    let y = direct::forward(batch, &t, planes, &phase_kernel(g, &t, a_min, w), b);
    crop(batch, g, &t, y)
}

/// Drops the phase convolution's extra row and column, if any.
fn crop(batch: usize, g: &ConvGeometry, t: &ConvGeometry, y: Vec<f32>) -> Vec<f32> {
    let (ho, wo, hs, ws) = (g.out_height(), g.out_width(), t.out_height(), t.out_width());
    if (ho, wo) == (hs, ws) {
        return y;
    }
    let mut out = Vec::with_capacity(batch * g.out_channels * ho * wo);
    for map in y.chunks_exact(hs * ws) {
        for row in map.chunks_exact(ws).take(ho) {
            out.extend_from_slice(&row[..wo]);
        }
    }
    out
}

/// `dy` padded with zeros to the phase convolution's output size.
fn extend<'a>(
    batch: usize,
    g: &ConvGeometry,
    t: &ConvGeometry,
    dy: &'a [f32],
) -> std::borrow::Cow<'a, [f32]> {
    let (ho, wo, hs, ws) = (g.out_height(), g.out_width(), t.out_height(), t.out_width());
    if (ho, wo) == (hs, ws) {
        return std::borrow::Cow::Borrowed(dy);
    }
    let mut out = vec![0.0f32; batch * g.out_channels * hs * ws];
    for (dst, src) in out.chunks_exact_mut(hs * ws).zip(dy.chunks_exact(ho * wo)) {
        for (d, s) in dst.chunks_exact_mut(ws).zip(src.chunks_exact(wo)) {
            d[..wo].copy_from_slice(s);
        }
    }
    std::borrow::Cow::Owned(out)
}

/// Gradients of x (empty unless `input_gradient`), the weight and the
/// bias of a stride-2 `g` (see [`suits`]).
pub(crate) fn backward(
    batch: usize,
    g: &ConvGeometry,
    x: &[f32],
    w: &[f32],
    dy: &[f32],
    input_gradient: bool,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let (t, a_min) = phase_geometry(g);
    let planes = Input::Phases { x, layer: *g };
    let dy = extend(batch, g, &t, dy);
    // The weight gradient of the used taps only, in `w`'s order.
    let (ci, k, kp) = (g.in_channels, g.kernel[0], t.kernel[0]);
    let mut used = vec![0usize; ci * k * k];
    for c in 0..ci {
        for ([ky, kx], [phase, ay, ax]) in taps(g, a_min) {
            used[(c * k + ky) * k + kx] = ((phase * ci + c) * kp + ay) * kp + ax;
        }
    }
    let (dw, db) = direct::weight_gradient_by_taps(batch, &t, planes, &dy, Some(&used));
    let dx = if input_gradient {
        let dplanes = direct::input_gradient(batch, &t, &phase_kernel(g, &t, a_min, w), &dy);
        merge(batch, g, &t, &dplanes)
    } else {
        Vec::new()
    };
    (dx, dw, db)
}
