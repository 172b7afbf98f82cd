//! A direct stride-1 convolution for maps with few channels: no patch
//! matrix, no packing. Each output row is computed in tiles of [`TILE`]
//! pixels × up to [`CHANNELS`] output channels held in registers; every
//! weight is broadcast once per tile and every input value loaded once per
//! (row, kernel column). Where the im2col + gemm lowering moves 2–3 floats
//! through memory per multiply-add of a 6- or 8-channel layer, this moves
//! about one per six.
//!
//! It serves the forward pass of stride-1 convolutions and, with the
//! kernel flipped and its channels swapped, their input gradient (a
//! stride-1 convolution of the output gradient padded by `k − 1 − p`).
//! Sums run over (input channel, kernel row, kernel column) in that fixed
//! order: the result does not depend on the thread count.

use rayon::prelude::*;

use super::ConvGeometry;

/// Output pixels per tile (two 8-lane vectors).
const TILE: usize = 16;
/// Output channels per tile at most.
const CHANNELS: usize = 6;

/// Whether the direct path is the faster one for `g`: stride 1, a square
/// kernel up to 5 wide, a padding under the kernel's width (the input
/// gradient pads by `k − 1 − p`) and output rows at least a tile wide,
/// unless `ACTIVETOUCH_UNFUSED=1` asks for the lowering everywhere. On the
/// touch and vision CNNs' stride-1 layers (2-vCPU AMD EPYC, forward pass)
/// it ran at 1.0–2.2× the lowering's speed from 6 to 64 channels and rows
/// of 16–256 pixels (about even at 64 channels and 22–26 pixels), slower
/// at rows of 8 and 4 pixels, where a tile is mostly empty.
pub(crate) fn suits(g: &ConvGeometry) -> bool {
    g.stride == 1
        && g.kernel[0] == g.kernel[1]
        && g.kernel[0] <= MAX_KERNEL
        && g.padding < g.kernel[0]
        && g.out_width() >= TILE
        && crate::device::fused_host_operations()
}

/// `y [B, C_out, H_out, W_out] = bias + W ⋆ x` for a stride-1 `g`.
pub(crate) fn forward(batch: usize, g: &ConvGeometry, x: &[f32], w: &[f32], b: &[f32]) -> Vec<f32> {
    assert_eq!(g.stride, 1, "the direct convolution has stride 1");
    let (ci, co) = (g.in_channels, g.out_channels);
    let (ho, wo) = (g.out_height(), g.out_width());
    let image_in = ci * g.height * g.width;
    let image_out = co * ho * wo;
    let mut y = vec![0.0f32; batch * image_out];
    if image_out == 0 {
        return y;
    }
    let fma = has_fma();
    y.par_chunks_mut(image_out)
        .zip(x.par_chunks(image_in.max(1)))
        .for_each(|(y, x)| image(g, x, w, b, y, fma));
    y
}

/// The input gradient of a stride-1 convolution `g`: the convolution of
/// `dy` padded by `k − 1 − p` with the kernel flipped and its input and
/// output channels swapped.
pub(crate) fn input_gradient(batch: usize, g: &ConvGeometry, w: &[f32], dy: &[f32]) -> Vec<f32> {
    let [kh, kw] = g.kernel;
    let (ci, co) = (g.in_channels, g.out_channels);
    let mut flipped = vec![0.0f32; w.len()];
    for o in 0..co {
        for i in 0..ci {
            for ky in 0..kh {
                for kx in 0..kw {
                    flipped[((i * co + o) * kh + ky) * kw + kx] =
                        w[((o * ci + i) * kh + (kh - 1 - ky)) * kw + (kw - 1 - kx)];
                }
            }
        }
    }
    let transposed = ConvGeometry {
        in_channels: co,
        out_channels: ci,
        kernel: g.kernel,
        stride: 1,
        padding: kh - 1 - g.padding,
        height: g.out_height(),
        width: g.out_width(),
    };
    debug_assert_eq!(
        (transposed.out_height(), transposed.out_width()),
        (g.height, g.width)
    );
    forward(batch, &transposed, dy, &flipped, &vec![0.0; ci])
}

/// The weight and bias gradients of a stride-1 convolution `g`:
/// `dW[o, i, ky, kx] = Σ dy[o, oy, ox] · x[i, oy + ky − p, ox + kx − p]`
/// and `db[o] = Σ dy[o]`, each image's sums in f32 lanes of 8 pixels, the
/// images' in f64, in image order.
pub(crate) fn weight_gradient(
    batch: usize,
    g: &ConvGeometry,
    x: &[f32],
    dy: &[f32],
) -> (Vec<f32>, Vec<f32>) {
    let (ci, co, k) = (g.in_channels, g.out_channels, g.kernel[0]);
    let (ho, wo) = (g.out_height(), g.out_width());
    let image_in = ci * g.height * g.width;
    let fma = has_fma();
    let partials: Vec<(Vec<f32>, Vec<f64>)> = (0..batch)
        .into_par_iter()
        .map(|b| {
            let padded = pad(g, &x[b * image_in..][..image_in]);
            let planes = padded.planes(g);
            // dy of the image with rows padded to whole lanes: [C_out, H_out, wl].
            let wl = wo.div_ceil(LANES) * LANES;
            let mut rows = vec![0.0f32; co * ho * wl];
            let image_dy = &dy[b * co * ho * wo..][..co * ho * wo];
            for (dst, src) in rows.chunks_exact_mut(wl).zip(image_dy.chunks_exact(wo)) {
                dst[..wo].copy_from_slice(src);
            }
            let mut dw = vec![0.0f32; co * ci * k * k];
            let mut o = 0;
            while o < co {
                let pair = (co - o).min(2);
                for i in 0..ci {
                    for ky in 0..k {
                        let sums = if pair == 2 {
                            correlate::<2>(&planes, &rows, [ho, wl], [o, i, ky], fma)
                        } else {
                            let [one] = correlate::<1>(&planes, &rows, [ho, wl], [o, i, ky], fma);
                            [one, [0.0; MAX_KERNEL]]
                        };
                        for (c, sums) in sums.iter().enumerate().take(pair) {
                            let at = (((o + c) * ci + i) * k + ky) * k;
                            dw[at..at + k].copy_from_slice(&sums[..k]);
                        }
                    }
                }
                o += pair;
            }
            let db = image_dy
                .chunks_exact(ho * wo)
                .map(|m| m.iter().map(|&v| v as f64).sum())
                .collect();
            (dw, db)
        })
        .collect();
    let mut dw = vec![0.0f64; co * ci * k * k];
    let mut db = vec![0.0f64; co];
    for (pw, pb) in &partials {
        dw.iter_mut().zip(pw).for_each(|(a, &b)| *a += b as f64);
        db.iter_mut().zip(pb).for_each(|(a, b)| *a += b);
    }
    (
        dw.into_iter().map(|v| v as f32).collect(),
        db.into_iter().map(|v| v as f32).collect(),
    )
}

/// Lanes of the weight gradient's sums.
const LANES: usize = 8;
/// Kernel columns the weight gradient's registers hold at most.
const MAX_KERNEL: usize = 5;

/// For output channels `o..o + C`, input channel `i` and kernel row `ky`:
/// `Σ_{oy, ox} dy[o + c, oy, ox] · x[i, oy + ky, ox + kx]` (padded
/// coordinates) for every kernel column `kx`, `[C][MAX_KERNEL]`.
fn correlate<const C: usize>(
    planes: &Planes,
    rows: &[f32],
    [ho, wl]: [usize; 2],
    [o, i, ky]: [usize; 3],
    fma: bool,
) -> [[f32; MAX_KERNEL]; C] {
    assert!(planes.k <= MAX_KERNEL, "kernels up to 5 wide");
    #[cfg(target_arch = "x86_64")]
    if fma && planes.k == 5 {
        // SAFETY: the CPU has AVX2 and FMA (checked).
        return unsafe { correlate_fma::<C, 5>(planes, rows, [ho, wl], [o, i, ky]) };
    }
    #[cfg(target_arch = "x86_64")]
    if fma && planes.k == 3 {
        // SAFETY: as above.
        return unsafe { correlate_fma::<C, 3>(planes, rows, [ho, wl], [o, i, ky]) };
    }
    let _ = fma;
    let k = planes.k;
    let mut lanes = [[[0.0f32; LANES]; MAX_KERNEL]; C];
    for oy in 0..ho {
        let x = &planes.padded[(i * planes.hp + oy + ky) * planes.wp..][..wl + k - 1];
        for t in (0..wl).step_by(LANES) {
            for (c, lanes) in lanes.iter_mut().enumerate() {
                let d = &rows[((o + c) * ho + oy) * wl + t..][..LANES];
                for (kx, lanes) in lanes.iter_mut().enumerate().take(k) {
                    for (l, a) in lanes.iter_mut().enumerate() {
                        *a += d[l] * x[t + kx + l];
                    }
                }
            }
        }
    }
    lanes.map(|per_kx| per_kx.map(|l| l.iter().sum()))
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn correlate_fma<const C: usize, const K: usize>(
    planes: &Planes,
    rows: &[f32],
    [ho, wl]: [usize; 2],
    [o, i, ky]: [usize; 3],
) -> [[f32; MAX_KERNEL]; C] {
    use std::arch::x86_64::*;
    let (hp, wp) = (planes.hp, planes.wp);
    assert!(K <= MAX_KERNEL && planes.k == K);
    assert!(((i * hp + ho - 1 + ky) * wp + wl + K - 1) <= planes.padded.len());
    assert!(((o + C - 1) * ho + ho) * wl <= rows.len());
    // SAFETY: AVX2 and FMA are enabled for this function (its callers
    // check the CPU); the asserts keep every load inside the slices.
    unsafe {
        let mut acc = [[_mm256_setzero_ps(); K]; C];
        for oy in 0..ho {
            let x = planes.padded.as_ptr().add((i * hp + oy + ky) * wp);
            for t in (0..wl).step_by(LANES) {
                let xs: [__m256; K] = std::array::from_fn(|kx| _mm256_loadu_ps(x.add(t + kx)));
                for (c, acc) in acc.iter_mut().enumerate() {
                    let d = _mm256_loadu_ps(rows.as_ptr().add(((o + c) * ho + oy) * wl + t));
                    for (a, &xv) in acc.iter_mut().zip(&xs) {
                        *a = _mm256_fmadd_ps(d, xv, *a);
                    }
                }
            }
        }
        acc.map(|per_kx| {
            let mut sums = [0.0f32; MAX_KERNEL];
            for (s, v) in sums.iter_mut().zip(per_kx) {
                let mut l = [0.0f32; LANES];
                _mm256_storeu_ps(l.as_mut_ptr(), v);
                *s = l.iter().sum();
            }
            sums
        })
    }
}

fn has_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// An image `x [C_in, H, W]` zero-padded, each row wide enough for the
/// last tile's loads: `[C_in, H + 2p, wp]`.
struct Padded {
    values: Vec<f32>,
    hp: usize,
    wp: usize,
}

fn pad(g: &ConvGeometry, x: &[f32]) -> Padded {
    let (ci, p, k) = (g.in_channels, g.padding, g.kernel[0]);
    let (h, wd) = (g.height, g.width);
    let wp = g.out_width().div_ceil(TILE) * TILE + k - 1;
    let hp = h + 2 * p;
    let mut values = vec![0.0f32; ci * hp * wp];
    for c in 0..ci {
        for r in 0..h {
            let src = &x[(c * h + r) * wd..][..wd];
            values[(c * hp + r + p) * wp + p..][..wd].copy_from_slice(src);
        }
    }
    Padded { values, hp, wp }
}

impl Padded {
    fn planes(&self, g: &ConvGeometry) -> Planes<'_> {
        Planes {
            padded: &self.values,
            hp: self.hp,
            wp: self.wp,
            ci: g.in_channels,
            k: g.kernel[0],
        }
    }
}

/// One image: `x [C_in, H, W]` → `y [C_out, H_out, W_out]`.
fn image(g: &ConvGeometry, x: &[f32], w: &[f32], b: &[f32], y: &mut [f32], fma: bool) {
    let (ci, co, k) = (g.in_channels, g.out_channels, g.kernel[0]);
    let (ho, wo) = (g.out_height(), g.out_width());
    let padded = pad(g, x);
    let planes = padded.planes(g);
    let mut first = 0;
    while first < co {
        let count = (co - first).min(CHANNELS);
        // The block's weights, [C_in, k, k, count]: one tile step reads
        // `count` neighbours.
        let mut wb = vec![0.0f32; ci * k * k * count];
        for c in 0..count {
            for (i, v) in w[(first + c) * ci * k * k..][..ci * k * k]
                .iter()
                .enumerate()
            {
                wb[i * count + c] = *v;
            }
        }
        let bias = &b[first..first + count];
        let out = &mut y[first * ho * wo..(first + count) * ho * wo];
        match count {
            6 => rows::<6>(&planes, &wb, bias, out, [ho, wo], fma),
            5 => rows::<5>(&planes, &wb, bias, out, [ho, wo], fma),
            4 => rows::<4>(&planes, &wb, bias, out, [ho, wo], fma),
            3 => rows::<3>(&planes, &wb, bias, out, [ho, wo], fma),
            2 => rows::<2>(&planes, &wb, bias, out, [ho, wo], fma),
            _ => rows::<1>(&planes, &wb, bias, out, [ho, wo], fma),
        }
        first += count;
    }
}

/// The zero-padded input planes of one image.
struct Planes<'a> {
    padded: &'a [f32],
    hp: usize,
    wp: usize,
    ci: usize,
    k: usize,
}

/// Every output row of a block of `C` channels.
fn rows<const C: usize>(
    planes: &Planes,
    wb: &[f32],
    bias: &[f32],
    out: &mut [f32],
    [ho, wo]: [usize; 2],
    fma: bool,
) {
    for oy in 0..ho {
        for start in (0..wo).step_by(TILE) {
            let acc = {
                #[cfg(target_arch = "x86_64")]
                {
                    if fma {
                        // SAFETY: the CPU has AVX2 and FMA (checked).
                        unsafe { tile_fma::<C>(planes, wb, bias, oy, start) }
                    } else {
                        tile_plain::<C>(planes, wb, bias, oy, start)
                    }
                }
                #[cfg(not(target_arch = "x86_64"))]
                {
                    let _ = fma;
                    tile_plain::<C>(planes, wb, bias, oy, start)
                }
            };
            let n = (wo - start).min(TILE);
            for (c, acc) in acc.iter().enumerate() {
                out[(c * ho + oy) * wo + start..][..n].copy_from_slice(&acc[..n]);
            }
        }
    }
}

/// The tile of output row `oy`, pixels `start..start + TILE`, every
/// channel of the block: `acc[c][j]` (the portable path; [`tile_fma`]
/// computes the same with AVX2 and FMA).
fn tile_plain<const C: usize>(
    planes: &Planes,
    wb: &[f32],
    bias: &[f32],
    oy: usize,
    start: usize,
) -> [[f32; TILE]; C] {
    let mut acc = [[0.0f32; TILE]; C];
    for (a, &b) in acc.iter_mut().zip(bias) {
        *a = [b; TILE];
    }
    let (k, wp) = (planes.k, planes.wp);
    let mut weights = wb.chunks_exact(C);
    for c in 0..planes.ci {
        for ky in 0..k {
            let row = &planes.padded[(c * planes.hp + oy + ky) * wp + start..][..TILE + k - 1];
            for kx in 0..k {
                let xs: &[f32; TILE] = row[kx..kx + TILE].try_into().unwrap();
                let ws = weights.next().unwrap();
                for (a, &wv) in acc.iter_mut().zip(ws) {
                    for (a, &xv) in a.iter_mut().zip(xs) {
                        *a += wv * xv;
                    }
                }
            }
        }
    }
    acc
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn tile_fma<const C: usize>(
    planes: &Planes,
    wb: &[f32],
    bias: &[f32],
    oy: usize,
    start: usize,
) -> [[f32; TILE]; C] {
    use std::arch::x86_64::*;
    let (k, wp, hp) = (planes.k, planes.wp, planes.hp);
    assert!(wb.len() >= planes.ci * k * k * C && bias.len() >= C);
    let last = ((planes.ci - 1) * hp + oy + k - 1) * wp + start + k - 1 + TILE;
    assert!(last <= planes.padded.len());
    // SAFETY: AVX2 and FMA are enabled for this function (its callers
    // check the CPU); the asserts keep every load inside the slices.
    unsafe {
        let mut acc = [[_mm256_setzero_ps(); 2]; C];
        for (a, &b) in acc.iter_mut().zip(bias) {
            *a = [_mm256_set1_ps(b); 2];
        }
        let mut wp_ptr = wb.as_ptr();
        for c in 0..planes.ci {
            for ky in 0..k {
                let row = planes.padded.as_ptr().add((c * hp + oy + ky) * wp + start);
                for kx in 0..k {
                    let x0 = _mm256_loadu_ps(row.add(kx));
                    let x1 = _mm256_loadu_ps(row.add(kx + 8));
                    for (i, a) in acc.iter_mut().enumerate() {
                        let w = _mm256_broadcast_ss(&*wp_ptr.add(i));
                        a[0] = _mm256_fmadd_ps(w, x0, a[0]);
                        a[1] = _mm256_fmadd_ps(w, x1, a[1]);
                    }
                    wp_ptr = wp_ptr.add(C);
                }
            }
        }
        let mut out = [[0.0f32; TILE]; C];
        for (o, a) in out.iter_mut().zip(&acc) {
            _mm256_storeu_ps(o.as_mut_ptr(), a[0]);
            _mm256_storeu_ps(o.as_mut_ptr().add(8), a[1]);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The portable tile (CPUs without AVX2 and FMA) computes what the
    /// vector one does, to rounding.
    #[test]
    fn the_portable_tile_equals_the_vector_tile() {
        let g = ConvGeometry {
            in_channels: 5,
            out_channels: 9,
            kernel: [5, 5],
            stride: 1,
            padding: 1,
            height: 11,
            width: 21,
        };
        let x: Vec<f32> = (0..5 * 11 * 21)
            .map(|i| ((i * 37 % 101) as f32 - 50.0) / 50.0)
            .collect();
        let w: Vec<f32> = (0..9 * 5 * 25)
            .map(|i| ((i * 13 % 29) as f32 - 14.0) / 30.0)
            .collect();
        let b: Vec<f32> = (0..9).map(|i| i as f32 * 0.1).collect();
        let n = 9 * g.out_height() * g.out_width();
        let (mut plain, mut vector) = (vec![0.0f32; n], vec![0.0f32; n]);
        image(&g, &x, &w, &b, &mut plain, false);
        image(&g, &x, &w, &b, &mut vector, has_fma());
        // A sum by hand at one output, for the plain one.
        let (oy, ox, o) = (3, 17, 8);
        let mut expected = b[o] as f64;
        for c in 0..5 {
            for ky in 0..5 {
                for kx in 0..5 {
                    let (iy, ix) = (oy + ky, ox + kx);
                    if iy >= 1 && iy - 1 < 11 && ix >= 1 && ix - 1 < 21 {
                        expected += w[((o * 5 + c) * 5 + ky) * 5 + kx] as f64
                            * x[(c * 11 + iy - 1) * 21 + ix - 1] as f64;
                    }
                }
            }
        }
        let at = (o * g.out_height() + oy) * g.out_width() + ox;
        assert!(
            (plain[at] as f64 - expected).abs() < 1e-5,
            "{} vs {expected}",
            plain[at]
        );
        let d = plain
            .iter()
            .zip(&vector)
            .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
        assert!(d < 1e-5, "{d}");
    }
}
