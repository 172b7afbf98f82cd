//! A direct stride-1 convolution: no patch matrix, no packing. Outputs
//! are computed in tiles of [`TILE`] positions × up to [`CHANNELS`] output
//! channels held in registers — 16 pixels of one row, or, where rows are
//! narrower, 16 consecutive positions over several rows (see [`Source`]);
//! every weight is broadcast once per tile and every input value loaded
//! once per (row, kernel column). Where the im2col + gemm lowering moves
//! 2–3 floats through memory per multiply-add of a 6- or 8-channel layer,
//! this moves about one per six.
//!
//! It serves the forward pass of stride-1 convolutions and, with the
//! kernel flipped and its channels swapped, their input gradient (a
//! stride-1 convolution of the output gradient padded by `k − 1 − p`);
//! the weight gradient sums over positions in register tiles of output
//! channels × kernel taps ([`weight_gradient`]). Stride-2 layers come here
//! through their phase planes (`super::phases`). Sums run in fixed orders
//! (input channel, kernel row, kernel column; images in groups fixed by
//! the geometry and the batch): the result does not depend on the thread
//! count.

use std::mem::MaybeUninit;

use rayon::prelude::*;

use super::ConvGeometry;

/// Output pixels per tile (two 8-lane vectors).
const TILE: usize = 16;
/// Output channels per tile at most.
const CHANNELS: usize = 6;

/// Whether the direct path serves `g`: stride 1, a square kernel up to 5
/// wide and a padding under the kernel's width (the input gradient pads
/// by `k − 1 − p`), unless `ACTIVETOUCH_UNFUSED=1` asks for the lowering
/// everywhere. Forward pass on the touch CNN's stride-1 layers, batch 32
/// (2-vCPU AMD EPYC, 2 threads): 100–160 GFLOP/s from rows of 61 pixels
/// to rows of 4, where the im2col + gemm lowering ran at 50–70.
pub(crate) fn suits(g: &ConvGeometry) -> bool {
    g.stride == 1
        && g.kernel[0] == g.kernel[1]
        && g.kernel[0] <= MAX_KERNEL
        && g.padding < g.kernel[0]
        && crate::device::fused_host_operations()
}

/// `y [B, C_out, H_out, W_out] = bias + W ⋆ x` for a stride-1 `g`.
pub(crate) fn forward(batch: usize, g: &ConvGeometry, x: Input, w: &[f32], b: &[f32]) -> Vec<f32> {
    assert_eq!(g.stride, 1, "the direct convolution has stride 1");
    let image_out = g.out_channels * g.positions();
    if image_out == 0 {
        return vec![0.0; batch * image_out];
    }
    let fma = crate::host::has_avx2();
    let wb = blocked_weights(g, w);
    // Every output is written once (the tiles cover every position), so
    // the buffer is not zeroed first.
    crate::host::written(batch * image_out, image_out, |first, y| {
        image(g, &x.image(first / image_out, g), &wb, b, y, fma)
    })
}

/// The input of a direct convolution: maps `[B, C, H, W]`, or the phase
/// planes of a stride-2 layer's input (see `phases`), read from its maps
/// as the sources are built (no copy of the planes).
#[derive(Clone, Copy)]
pub(crate) enum Input<'a> {
    Maps(&'a [f32]),
    /// The maps `x` of the stride-2 layer `layer`; plane channel
    /// `phase · C + c` is `x[c, 2j + ry, 2i + rx]`, `phase = 2·ry + rx`.
    Phases {
        x: &'a [f32],
        layer: ConvGeometry,
    },
}

impl<'a> Input<'a> {
    /// Image `b` of the input of `g` (the direct convolution's geometry).
    fn image(&self, b: usize, g: &ConvGeometry) -> ImageInput<'a> {
        match *self {
            Input::Maps(x) => {
                let len = g.in_channels * g.height * g.width;
                ImageInput::Maps(&x[b * len..][..len], g.height, g.width)
            }
            Input::Phases { x, layer } => {
                let len = layer.in_channels * layer.height * layer.width;
                ImageInput::Phases(&x[b * len..][..len], layer)
            }
        }
    }
}

/// One image of an [`Input`].
enum ImageInput<'a> {
    /// `[C, H, W]`, H, W.
    Maps(&'a [f32], usize, usize),
    Phases(&'a [f32], ConvGeometry),
}

impl ImageInput<'_> {
    /// Columns `cols` of row `r` of input channel `c` into `dst` (left
    /// as it is where the row or a column lies past the image).
    fn copy_row(&self, c: usize, r: usize, cols: std::ops::Range<usize>, dst: &mut [f32]) {
        match *self {
            ImageInput::Maps(x, h, w) => {
                dst.copy_from_slice(&x[(c * h + r) * w..][..w][cols]);
            }
            ImageInput::Phases(x, layer) => {
                let (h, w) = (layer.height, layer.width);
                let (phase, ch) = (c / layer.in_channels, c % layer.in_channels);
                let row = 2 * r + phase / 2;
                if row >= h {
                    return;
                }
                let src = &x[(ch * h + row) * w..][..w];
                let start = 2 * cols.start + phase % 2;
                for (d, &v) in dst.iter_mut().zip(src.iter().skip(start).step_by(2)) {
                    *d = v;
                }
            }
        }
    }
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
    forward(
        batch,
        &transposed,
        Input::Maps(dy),
        &flipped,
        &vec![0.0; ci],
    )
}

/// The weight and bias gradients of a stride-1 convolution `g`:
/// `dW[o, i, ky, kx] = Σ dy[o, oy, ox] · x[i, oy + ky − p, ox + kx − p]`
/// and `db[o] = Σ dy[o]`: by [`weight_gradient_by_taps`], or, for up to 8
/// output channels and rows of 16 pixels or more, per (output channel,
/// input channel, kernel row) in f32 lanes of 8 pixels, each image's sums
/// in f32, the images' in f64, in image order.
pub(crate) fn weight_gradient(
    batch: usize,
    g: &ConvGeometry,
    x: Input,
    dy: &[f32],
) -> (Vec<f32>, Vec<f32>) {
    let (ci, co, k) = (g.in_channels, g.out_channels, g.kernel[0]);
    let (ho, wo) = (g.out_height(), g.out_width());
    // More than 8 output channels fill the tiles over output channels;
    // rows narrower than a tile leave the sums over positions too short.
    if wo < TILE || co > GRADIENT_LANES {
        return weight_gradient_by_taps(batch, g, x, dy, None);
    }
    let fma = crate::host::has_avx2();
    let partials: Vec<(Vec<f32>, Vec<f64>)> = (0..batch)
        .into_par_iter()
        .map(|b| {
            let source = Source::new(g, &x.image(b, g));
            // dy of the image in the source's runs of positions, each
            // padded with zeros to whole lanes: [C_out, runs, run_len].
            let image_dy = &dy[b * co * ho * wo..][..co * ho * wo];
            let runs = source.runs(g);
            let shape = Runs {
                len: runs.len.div_ceil(LANES) * LANES,
                ..runs
            };
            let mut rows = vec![0.0f32; co * shape.count * shape.len];
            for (dst, src) in rows
                .chunks_exact_mut(shape.len)
                .zip(image_dy.chunks_exact(runs.len))
            {
                dst[..runs.len].copy_from_slice(src);
            }
            let mut dw = vec![0.0f32; co * ci * k * k];
            let mut o = 0;
            while o < co {
                let pair = (co - o).min(2);
                for i in 0..ci {
                    for ky in 0..k {
                        let sums = if pair == 2 {
                            correlate::<2>(&source, &rows, &shape, [o, i, ky], fma)
                        } else {
                            let [one] = correlate::<1>(&source, &rows, &shape, [o, i, ky], fma);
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
                .map(crate::host::sum_f64)
                .collect();
            (dw, db)
        })
        .collect();
    sum_partials(&partials, co * ci * k * k, co)
}

/// Bytes of input values (over a group's positions) of the taps that
/// [`weight_gradient_by_taps`] takes through every block of output
/// channels at a time: L2-sized.
const TAP_CHUNK_BYTES: usize = 128 * 1024;

/// Output channels (lanes) of a weight-gradient tile of [`weight_gradient_by_taps`].
const GRADIENT_LANES: usize = 8;

/// The weight and bias gradients of [`weight_gradient`] in tiles of 16
/// output channels × 6 kernel taps (8 × 12 for a block of 8 output
/// channels or fewer) held in registers while every output position of a
/// group of images goes by: per position two vectors of `dy` (output
/// channels side by side) and one broadcast input value per tap. No
/// horizontal sums, so it suits maps with few positions. The taps go in
/// chunks whose inputs fit in L2 ([`TAP_CHUNK_BYTES`]), every block of
/// output channels through a chunk before the next, a block's `dy`
/// staying in L1 through its tiles (chunks of 12 taps measured slower:
/// `dy` then shares L1 with the inputs). Only the kernel taps `taps`
/// (indices `(i·k + ky)·k + kx` of `g`'s kernel, all when `None`) are
/// computed: `dW [C_out, taps]`.
/// Each image's sums are f32, summed in f64 over groups of images fixed
/// by the batch size, the groups in order.
pub(crate) fn weight_gradient_by_taps(
    batch: usize,
    g: &ConvGeometry,
    x: Input,
    dy: &[f32],
    taps: Option<&[usize]>,
) -> (Vec<f32>, Vec<f32>) {
    let (ci, co, k) = (g.in_channels, g.out_channels, g.kernel[0]);
    let all: Vec<usize>;
    let taps = match taps {
        Some(t) => t,
        None => {
            all = (0..ci * k * k).collect();
            &all
        }
    };
    assert!(taps.iter().all(|&t| t < ci * k * k), "taps of the kernel");
    let n = g.positions();
    let count = taps.len();
    let fma = crate::host::has_avx2();
    // Blocks of output channels (first, lanes): 16 while more than 8 are
    // left, then 8.
    let mut blocks = Vec::new();
    let mut o = 0;
    while o < co {
        let lanes = if co - o > GRADIENT_LANES { 2 } else { 1 } * GRADIENT_LANES;
        blocks.push((o, lanes));
        o += lanes;
    }
    let lanes = o;
    // Images per group: at least 256 positions (fixed by the geometry and
    // the batch, so the sums do not depend on the thread count).
    let group = (256usize.div_ceil(n.max(1))).clamp(1, batch.max(1));
    let partials: Vec<(Vec<f32>, Vec<f64>)> = (0..batch.div_ceil(group))
        .into_par_iter()
        .map(|task| {
            let images = task * group..((task + 1) * group).min(batch);
            let sources: Vec<Source> = images
                .clone()
                .map(|b| Source::new(g, &x.image(b, g)))
                .collect();
            // dyᵀ by block of output channels: block (o, w) is
            // [image, n, w] at offset o · images · n, a position's output
            // channels side by side.
            let per_lane = images.len() * n;
            let mut dy_t = vec![0.0f32; per_lane * lanes];
            let mut db = vec![0.0f64; co];
            for &(first, width) in &blocks {
                let block = &mut dy_t[first * per_lane..][..width * per_lane];
                let used = width.min(co - first);
                for (s, b) in images.clone().enumerate() {
                    let dst = &mut block[s * n * width..][..n * width];
                    let maps = &dy[(b * co + first) * n..][..used * n];
                    // Position by position: contiguous writes, `used`
                    // sequential reads.
                    for (q, dst) in dst.chunks_exact_mut(width).enumerate() {
                        for (l, d) in dst[..used].iter_mut().enumerate() {
                            *d = maps[l * n + q];
                        }
                    }
                    for (l, map) in maps.chunks_exact(n).enumerate() {
                        db[first + l] += crate::host::sum_f64(map);
                    }
                }
            }
            let [sc, sky, skx] = sources[0].strides;
            let bases: Vec<usize> = taps
                .iter()
                .map(|&t| {
                    let (i, ky, kx) = (t / (k * k), t / k % k, t % k);
                    i * sc + ky * sky + kx * skx
                })
                .collect();
            let runs = sources[0].runs(g);
            let mut dw = vec![0.0f32; co * count];
            // Taps in chunks whose inputs fit in L2 (about TAP_CHUNK_BYTES
            // over the group's positions), every block of output channels
            // through a chunk before the next chunk.
            let chunk = (TAP_CHUNK_BYTES / (4 * per_lane).max(1) / 12 * 12).max(12);
            for start in (0..count).step_by(chunk) {
                let end = (start + chunk).min(count);
                for &(first, width) in &blocks {
                    let block = &dy_t[first * per_lane..][..width * per_lane];
                    let per_tile = if width > GRADIENT_LANES { 6 } else { 12 };
                    for t in (start..end).step_by(per_tile) {
                        let tile_taps = (end - t).min(per_tile);
                        let mut tile_bases = [bases[t]; 12];
                        tile_bases[..tile_taps].copy_from_slice(&bases[t..t + tile_taps]);
                        let tile = TapTile {
                            lanes: width,
                            o: 0,
                            bases: &tile_bases,
                            runs,
                        };
                        let at = [first, t, tile_taps];
                        if width > GRADIENT_LANES {
                            let sums = gradient_tile::<2, 6>(&sources, block, &tile, fma);
                            store_tile(&sums, at, [co, count], &mut dw);
                        } else {
                            let sums = gradient_tile::<1, 12>(&sources, block, &tile, fma);
                            store_tile(&sums, at, [co, count], &mut dw);
                        }
                    }
                }
            }
            (dw, db)
        })
        .collect();
    sum_partials(&partials, co * count, co)
}

/// The weight and bias gradients from per-image or per-group partial sums
/// (f32 weight sums, f64 bias sums), added in f64 in order.
fn sum_partials(
    partials: &[(Vec<f32>, Vec<f64>)],
    weights: usize,
    biases: usize,
) -> (Vec<f32>, Vec<f32>) {
    let mut dw = vec![0.0f64; weights];
    let mut db = vec![0.0f64; biases];
    for (pw, pb) in partials {
        dw.iter_mut().zip(pw).for_each(|(a, &b)| *a += b as f64);
        db.iter_mut().zip(pb).for_each(|(a, b)| *a += b);
    }
    (
        dw.into_iter().map(|v| v as f32).collect(),
        db.into_iter().map(|v| v as f32).collect(),
    )
}

/// One register tile of [`weight_gradient_by_taps`]: output channels
/// `o..` of dyᵀ's `lanes`, the taps' source bases, the source's runs.
struct TapTile<'a> {
    lanes: usize,
    o: usize,
    bases: &'a [usize; 12],
    runs: Runs,
}

/// A tile's sums `[T][V][lane]` into `dw [C_out, taps]`: output channels
/// from `o`, the first `count` taps from `t` (lanes past `C_out` dropped).
fn store_tile<const V: usize, const T: usize>(
    sums: &[[[f32; GRADIENT_LANES]; V]; T],
    [o, t, count]: [usize; 3],
    [co, taps]: [usize; 2],
    dw: &mut [f32],
) {
    for (j, per_vector) in sums.iter().enumerate().take(count) {
        for (l, &v) in per_vector.iter().flatten().enumerate() {
            if o + l < co {
                dw[(o + l) * taps + t + j] = v;
            }
        }
    }
}

/// `Σ_images Σ_q dyᵀ[q, o + lane] · source[base_t + q]` over the images'
/// positions (the sources' runs) for `T` taps and `V` vectors of output
/// channels, in f32, images and positions in order.
fn gradient_tile<const V: usize, const T: usize>(
    sources: &[Source],
    dy_t: &[f32],
    tile: &TapTile,
    fma: bool,
) -> [[[f32; GRADIENT_LANES]; V]; T] {
    let Runs {
        count: runs,
        len: run,
        source_stride: stride,
    } = tile.runs;
    let n = runs * run;
    assert!(T <= 12 && tile.o + V * GRADIENT_LANES <= tile.lanes);
    assert!(dy_t.len() >= sources.len() * n * tile.lanes);
    let last = tile.bases[..T].iter().max().unwrap() + (runs - 1) * stride + run;
    assert!(sources.iter().all(|s| last <= s.values.len()));
    #[cfg(target_arch = "x86_64")]
    if fma {
        // SAFETY: the CPU has AVX2 and FMA (checked); the asserts keep
        // every load inside the slices.
        return unsafe { gradient_tile_fma::<V, T>(sources, dy_t, tile) };
    }
    let _ = fma;
    let mut acc = [[[0.0f32; GRADIENT_LANES]; V]; T];
    for (s, source) in sources.iter().enumerate() {
        for r in 0..runs {
            for j in 0..run {
                let q = s * n + r * run + j;
                let d = &dy_t[q * tile.lanes + tile.o..][..V * GRADIENT_LANES];
                for (acc, &base) in acc.iter_mut().zip(tile.bases) {
                    let xv = source.values[base + r * stride + j];
                    for (v, acc) in acc.iter_mut().enumerate() {
                        for (l, a) in acc.iter_mut().enumerate() {
                            *a += xv * d[v * GRADIENT_LANES + l];
                        }
                    }
                }
            }
        }
    }
    acc
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn gradient_tile_fma<const V: usize, const T: usize>(
    sources: &[Source],
    dy_t: &[f32],
    tile: &TapTile,
) -> [[[f32; GRADIENT_LANES]; V]; T] {
    use std::arch::x86_64::*;
    let Runs {
        count: runs,
        len: run,
        source_stride: stride,
    } = tile.runs;
    let n = runs * run;
    // SAFETY: the caller checked the CPU and the bounds.
    unsafe {
        let mut acc = [[_mm256_setzero_ps(); V]; T];
        for (s, source) in sources.iter().enumerate() {
            let values = source.values.as_ptr();
            for r in 0..runs {
                for j in 0..run {
                    let q = s * n + r * run + j;
                    let d: [__m256; V] = std::array::from_fn(|v| {
                        _mm256_loadu_ps(
                            dy_t.as_ptr()
                                .add(q * tile.lanes + tile.o + v * GRADIENT_LANES),
                        )
                    });
                    let at = r * stride + j;
                    for (acc, &base) in acc.iter_mut().zip(tile.bases) {
                        let xv = _mm256_broadcast_ss(&*values.add(base + at));
                        for (a, &dv) in acc.iter_mut().zip(&d) {
                            *a = _mm256_fmadd_ps(xv, dv, *a);
                        }
                    }
                }
            }
        }
        acc.map(|per_v| {
            per_v.map(|v| {
                let mut l = [0.0f32; GRADIENT_LANES];
                _mm256_storeu_ps(l.as_mut_ptr(), v);
                l
            })
        })
    }
}

/// Lanes of the weight gradient's sums.
const LANES: usize = 8;
/// Kernel columns the weight gradient's registers hold at most.
const MAX_KERNEL: usize = 5;

/// How the weight gradient walks an image's output positions: `count`
/// runs of `len` positions (for the 8-lane sums padded with zeros to a
/// multiple of [`LANES`]), run `r` reading the source from base
/// `r · source_stride`.
#[derive(Clone, Copy)]
struct Runs {
    count: usize,
    len: usize,
    source_stride: usize,
}

/// For output channels `o..o + C`, input channel `i` and kernel row `ky`:
/// `Σ_{oy, ox} dy[o + c, oy, ox] · x[i, oy + ky, ox + kx]` (padded
/// coordinates) for every kernel column `kx`, `[C][MAX_KERNEL]`.
fn correlate<const C: usize>(
    source: &Source,
    rows: &[f32],
    runs: &Runs,
    [o, i, ky]: [usize; 3],
    fma: bool,
) -> [[f32; MAX_KERNEL]; C] {
    assert!(source.k <= MAX_KERNEL, "kernels up to 5 wide");
    #[cfg(target_arch = "x86_64")]
    if fma && source.k == 5 {
        // SAFETY: the CPU has AVX2 and FMA (checked).
        return unsafe { correlate_fma::<C, 5>(source, rows, runs, [o, i, ky]) };
    }
    #[cfg(target_arch = "x86_64")]
    if fma && source.k == 3 {
        // SAFETY: as above.
        return unsafe { correlate_fma::<C, 3>(source, rows, runs, [o, i, ky]) };
    }
    let _ = fma;
    let k = source.k;
    let [sc, sky, skx] = source.strides;
    let mut lanes = [[[0.0f32; LANES]; MAX_KERNEL]; C];
    for r in 0..runs.count {
        let base = i * sc + ky * sky + r * runs.source_stride;
        for t in (0..runs.len).step_by(LANES) {
            for (c, lanes) in lanes.iter_mut().enumerate() {
                let d = &rows[((o + c) * runs.count + r) * runs.len + t..][..LANES];
                for (kx, lanes) in lanes.iter_mut().enumerate().take(k) {
                    let x = &source.values[base + kx * skx + t..][..LANES];
                    for (l, a) in lanes.iter_mut().enumerate() {
                        *a += d[l] * x[l];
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
    source: &Source,
    rows: &[f32],
    runs: &Runs,
    [o, i, ky]: [usize; 3],
) -> [[f32; MAX_KERNEL]; C] {
    use std::arch::x86_64::*;
    let [sc, sky, skx] = source.strides;
    assert!(K <= MAX_KERNEL && source.k == K && runs.count > 0);
    let last = i * sc + ky * sky + (runs.count - 1) * runs.source_stride + (K - 1) * skx + runs.len;
    assert!(last <= source.values.len());
    assert!(((o + C - 1) * runs.count + runs.count) * runs.len <= rows.len());
    // SAFETY: AVX2 and FMA are enabled for this function (its callers
    // check the CPU); the asserts keep every load inside the slices.
    unsafe {
        let mut acc = [[_mm256_setzero_ps(); K]; C];
        for r in 0..runs.count {
            let x = source
                .values
                .as_ptr()
                .add(i * sc + ky * sky + r * runs.source_stride);
            for t in (0..runs.len).step_by(LANES) {
                let xs: [__m256; K] =
                    std::array::from_fn(|kx| _mm256_loadu_ps(x.add(kx * skx + t)));
                for (c, acc) in acc.iter_mut().enumerate() {
                    let d = _mm256_loadu_ps(
                        rows.as_ptr().add(((o + c) * runs.count + r) * runs.len + t),
                    );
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

/// One image's input, zero-padded and laid out so that a tile's 16
/// outputs read 16 consecutive floats per (input channel, kernel row,
/// kernel column): the value a tile with base `base` multiplies by the
/// weight of `(c, ky, kx)` is at `values[c·sc + ky·sky + kx·skx + base]`
/// for `[sc, sky, skx] = strides`.
///
/// - Rows at least a tile wide: the padded planes `[C_in, H + 2p, wp]`,
///   each row wide enough for its last tile; a tile is 16 pixels of one
///   output row, base `oy·wp + ox`.
/// - Narrower rows: for each input channel and kernel column `kx` the
///   padded plane shifted by `kx` and cut to the output width,
///   `[C_in, k, (H + 2p)·W_out + 16]`;
///   a tile is 16 consecutive output positions `q = oy·W_out + ox` over
///   several rows, base `q` (the layout of an im2col along x only: k
///   times the input instead of k²).
struct Source {
    values: Vec<f32>,
    strides: [usize; 3],
    /// Whether a tile spans rows (the narrow layout).
    flat: bool,
    ci: usize,
    k: usize,
}

impl Source {
    fn new(g: &ConvGeometry, x: &ImageInput) -> Source {
        let (ci, p, k) = (g.in_channels, g.padding, g.kernel[0]);
        let (h, wd, wo) = (g.height, g.width, g.out_width());
        let hp = h + 2 * p;
        if wo >= TILE {
            let wp = wo.div_ceil(TILE) * TILE + k - 1;
            let mut values = vec![0.0f32; ci * hp * wp];
            for c in 0..ci {
                for r in 0..h {
                    x.copy_row(c, r, 0..wd, &mut values[(c * hp + r + p) * wp + p..][..wd]);
                }
            }
            return Source {
                values,
                strides: [hp * wp, wp, 1],
                flat: false,
                ci,
                k,
            };
        }
        let plane = hp * wo + TILE;
        let mut values = vec![0.0f32; k * ci * plane];
        for kx in 0..k {
            // Output column j reads input column j + kx − p.
            let cols = (0..wo).filter(|&j| j + kx >= p && j + kx - p < wd);
            let (first, last) = match (cols.clone().min(), cols.max()) {
                (Some(a), Some(b)) => (a, b + 1),
                _ => continue,
            };
            for c in 0..ci {
                let dst = &mut values[(c * k + kx) * plane..][..plane];
                for r in 0..h {
                    x.copy_row(
                        c,
                        r,
                        first + kx - p..last + kx - p,
                        &mut dst[(r + p) * wo + first..(r + p) * wo + last],
                    );
                }
            }
        }
        Source {
            values,
            strides: [k * plane, wo, plane],
            flat: true,
            ci,
            k,
        }
    }

    /// Every tile of an output map: (source base, first output position,
    /// outputs).
    fn tiles(&self, g: &ConvGeometry) -> Vec<(usize, usize, usize)> {
        let (ho, wo) = (g.out_height(), g.out_width());
        if self.flat {
            let n = ho * wo;
            return (0..n)
                .step_by(TILE)
                .map(|q| (q, q, (n - q).min(TILE)))
                .collect();
        }
        let wp = self.strides[1];
        (0..ho)
            .flat_map(|oy| {
                (0..wo)
                    .step_by(TILE)
                    .map(move |ox| (oy * wp + ox, oy * wo + ox, (wo - ox).min(TILE)))
            })
            .collect()
    }

    /// The weight gradient's runs of output positions: output rows, or
    /// the whole map.
    fn runs(&self, g: &ConvGeometry) -> Runs {
        let (ho, wo) = (g.out_height(), g.out_width());
        if self.flat {
            Runs {
                count: 1,
                len: ho * wo,
                source_stride: 0,
            }
        } else {
            Runs {
                count: ho,
                len: wo,
                source_stride: self.strides[1],
            }
        }
    }
}

/// Output channels of the block starting at `first`: the fewest blocks of
/// at most [`CHANNELS`], as even as they go (8 channels: 4 + 4, not 6 + 2;
/// a block of 2 is bound by its loads, not its multiply-adds).
fn block_size(co: usize, first: usize) -> usize {
    let blocks = co.div_ceil(CHANNELS);
    let (base, extra) = (co / blocks, co % blocks);
    // Blocks 0..extra have base + 1 channels, the rest base.
    let big = extra * (base + 1);
    if first < big { base + 1 } else { base }
}

/// The weights in blocks of up to [`CHANNELS`] output channels, each
/// `[C_in, k, k, count]` (one tile step reads `count` neighbours): one
/// layout for every image.
fn blocked_weights(g: &ConvGeometry, w: &[f32]) -> Vec<f32> {
    let (ci, co, k) = (g.in_channels, g.out_channels, g.kernel[0]);
    let per_output = ci * k * k;
    let mut wb = vec![0.0f32; co * per_output];
    let mut first = 0;
    while first < co {
        let count = block_size(co, first);
        let block = &mut wb[first * per_output..(first + count) * per_output];
        for c in 0..count {
            for (i, v) in w[(first + c) * per_output..][..per_output]
                .iter()
                .enumerate()
            {
                block[i * count + c] = *v;
            }
        }
        first += count;
    }
    wb
}

/// One image: `x [C_in, H, W]` → `y [C_out, H_out, W_out]`, with the
/// weights of [`blocked_weights`].
fn image(
    g: &ConvGeometry,
    x: &ImageInput,
    wb: &[f32],
    b: &[f32],
    y: &mut [MaybeUninit<f32>],
    fma: bool,
) {
    let (ci, co, k) = (g.in_channels, g.out_channels, g.kernel[0]);
    let n = g.positions();
    let source = Source::new(g, x);
    let tiles = source.tiles(g);
    let mut first = 0;
    while first < co {
        let count = block_size(co, first);
        let wb = &wb[first * ci * k * k..(first + count) * ci * k * k];
        let bias = &b[first..first + count];
        let out = &mut y[first * n..(first + count) * n];
        match count {
            6 => block::<6>(&source, &tiles, wb, bias, out, n, fma),
            5 => block::<5>(&source, &tiles, wb, bias, out, n, fma),
            4 => block::<4>(&source, &tiles, wb, bias, out, n, fma),
            3 => block::<3>(&source, &tiles, wb, bias, out, n, fma),
            2 => block::<2>(&source, &tiles, wb, bias, out, n, fma),
            _ => block::<1>(&source, &tiles, wb, bias, out, n, fma),
        }
        first += count;
    }
}

/// Bytes of a block's weights that one pass over the tiles reads: input
/// channels go in groups whose weights stay in the L1 cache.
const WEIGHT_BYTES: usize = 12 * 1024;

/// Every tile of a block of `C` output channels (`out [C, n]`), in groups
/// of input channels; a tile's sums carry over from group to group in
/// f32, so the result is the one sum over every input channel in order.
fn block<const C: usize>(
    source: &Source,
    tiles: &[(usize, usize, usize)],
    wb: &[f32],
    bias: &[f32],
    out: &mut [MaybeUninit<f32>],
    n: usize,
    fma: bool,
) {
    let per_channel = source.k * source.k * C;
    let group = (WEIGHT_BYTES / 4 / per_channel).max(1);
    let mut sums = vec![[[0.0f32; TILE]; C]; tiles.len()];
    for acc in &mut sums {
        for (a, &b) in acc.iter_mut().zip(bias) {
            *a = [b; TILE];
        }
    }
    let mut first = 0;
    while first < source.ci {
        let channels = first..(first + group).min(source.ci);
        let weights = &wb[first * per_channel..channels.end * per_channel];
        for (acc, &(base, _, _)) in sums.iter_mut().zip(tiles) {
            #[cfg(target_arch = "x86_64")]
            {
                if fma {
                    // SAFETY: the CPU has AVX2 and FMA (checked).
                    unsafe { tile_fma::<C>(source, weights, channels.clone(), base, acc) }
                } else {
                    tile_plain::<C>(source, weights, channels.clone(), base, acc)
                }
            }
            #[cfg(not(target_arch = "x86_64"))]
            {
                let _ = fma;
                tile_plain::<C>(source, weights, channels.clone(), base, acc)
            }
        }
        first = channels.end;
    }
    for (acc, &(_, position, count)) in sums.iter().zip(tiles) {
        for (c, acc) in acc.iter().enumerate() {
            for (o, &v) in out[c * n + position..][..count].iter_mut().zip(acc) {
                o.write(v);
            }
        }
    }
}

/// Adds to the tile with source base `base`, every channel of the block,
/// the products of input channels `channels` (their weights `wb`):
/// `acc[c][j]` (the portable path; [`tile_fma`] computes the same with
/// AVX2 and FMA).
fn tile_plain<const C: usize>(
    source: &Source,
    wb: &[f32],
    channels: std::ops::Range<usize>,
    base: usize,
    acc: &mut [[f32; TILE]; C],
) {
    let k = source.k;
    let [sc, sky, skx] = source.strides;
    let mut weights = wb.chunks_exact(C);
    for c in channels {
        for ky in 0..k {
            for kx in 0..k {
                let at = c * sc + ky * sky + kx * skx + base;
                let xs: &[f32; TILE] = source.values[at..at + TILE].try_into().unwrap();
                let ws = weights.next().unwrap();
                for (a, &wv) in acc.iter_mut().zip(ws) {
                    for (a, &xv) in a.iter_mut().zip(xs) {
                        *a += wv * xv;
                    }
                }
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn tile_fma<const C: usize>(
    source: &Source,
    wb: &[f32],
    channels: std::ops::Range<usize>,
    base: usize,
    sums: &mut [[f32; TILE]; C],
) {
    use std::arch::x86_64::*;
    let k = source.k;
    let [sc, sky, skx] = source.strides;
    assert!(channels.end <= source.ci && wb.len() >= channels.len() * k * k * C);
    if channels.is_empty() {
        return;
    }
    let last = (channels.end - 1) * sc + (k - 1) * (sky + skx) + base + TILE;
    assert!(last <= source.values.len());
    // SAFETY: AVX2 and FMA are enabled for this function (its callers
    // check the CPU); the asserts keep every load inside the slices.
    unsafe {
        let mut acc = [[_mm256_setzero_ps(); 2]; C];
        for (a, s) in acc.iter_mut().zip(sums.iter()) {
            *a = [
                _mm256_loadu_ps(s.as_ptr()),
                _mm256_loadu_ps(s.as_ptr().add(8)),
            ];
        }
        let mut wp_ptr = wb.as_ptr();
        for c in channels {
            for ky in 0..k {
                let row = source.values.as_ptr().add(c * sc + ky * sky + base);
                for kx in 0..k {
                    let x0 = _mm256_loadu_ps(row.add(kx * skx));
                    let x1 = _mm256_loadu_ps(row.add(kx * skx + 8));
                    for (i, a) in acc.iter_mut().enumerate() {
                        let w = _mm256_broadcast_ss(&*wp_ptr.add(i));
                        a[0] = _mm256_fmadd_ps(w, x0, a[0]);
                        a[1] = _mm256_fmadd_ps(w, x1, a[1]);
                    }
                    wp_ptr = wp_ptr.add(C);
                }
            }
        }
        for (s, a) in sums.iter_mut().zip(&acc) {
            _mm256_storeu_ps(s.as_mut_ptr(), a[0]);
            _mm256_storeu_ps(s.as_mut_ptr().add(8), a[1]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Input values and weights of `g` for `images` images (a fixed pattern
    /// in [−1, 1]).
    fn pattern(g: &ConvGeometry, images: usize) -> (Vec<f32>, Vec<f32>) {
        let x = (0..images * g.in_channels * g.height * g.width)
            .map(|i| ((i * 37 % 101) as f32 - 50.0) / 50.0)
            .collect();
        let w = (0..g.out_channels * g.patch_len())
            .map(|i| ((i * 13 % 29) as f32 - 14.0) / 30.0)
            .collect();
        (x, w)
    }

    /// Image 0's output by the portable tile and by the vector one (where
    /// the CPU has AVX2 and FMA), and their largest difference.
    fn portable_and_vector(g: &ConvGeometry, x: &[f32], w: &[f32], b: &[f32]) -> (Vec<f32>, f32) {
        let n = g.out_channels * g.positions();
        let wb = blocked_weights(g, w);
        let input = Input::Maps(x).image(0, g);
        let run = |fma: bool| crate::host::written(n, n, |_, y| image(g, &input, &wb, b, y, fma));
        let (plain, vector) = (run(false), run(crate::host::has_avx2()));
        let d = plain
            .iter()
            .zip(&vector)
            .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
        (plain, d)
    }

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
        let (x, w) = pattern(&g, 1);
        let b: Vec<f32> = (0..9).map(|i| i as f32 * 0.1).collect();
        let (plain, d) = portable_and_vector(&g, &x, &w, &b);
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
        assert!(d < 1e-5, "{d}");
    }

    /// The portable paths of narrow maps (a tile over several rows, the
    /// weight gradient's tiles over output channels) compute what the
    /// vector ones do, to rounding.
    #[test]
    fn the_portable_narrow_paths_equal_the_vector_ones() {
        let g = ConvGeometry {
            in_channels: 3,
            out_channels: 11,
            kernel: [5, 5],
            stride: 1,
            padding: 2,
            height: 6,
            width: 5,
        };
        let (x, w) = pattern(&g, 2);
        let (_, d) = portable_and_vector(&g, &x, &w, &[0.1; 11]);
        assert!(d < 1e-5, "forward {d}");
        let input = Input::Maps(&x);
        let sources: Vec<Source> = (0..2)
            .map(|b| Source::new(&g, &input.image(b, &g)))
            .collect();
        assert!(sources[0].flat);
        let lanes = 16;
        let dy_t: Vec<f32> = (0..2 * 30 * lanes)
            .map(|i| ((i * 7 % 23) as f32 - 11.0) / 11.0)
            .collect();
        let bases = [0, 1, 7, 40, 77, 150, 151, 200, 230, 231, 300, 301];
        let tile = TapTile {
            lanes,
            o: 0,
            bases: &bases,
            runs: sources[0].runs(&g),
        };
        let a = gradient_tile::<2, 6>(&sources, &dy_t, &tile, false);
        let b = gradient_tile::<2, 6>(&sources, &dy_t, &tile, crate::host::has_avx2());
        let c = gradient_tile::<1, 12>(&sources, &dy_t, &tile, false);
        let e = gradient_tile::<1, 12>(&sources, &dy_t, &tile, crate::host::has_avx2());
        let d = a
            .iter()
            .flatten()
            .flatten()
            .zip(b.iter().flatten().flatten())
            .chain(
                c.iter()
                    .flatten()
                    .flatten()
                    .zip(e.iter().flatten().flatten()),
            )
            .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
        assert!(d < 1e-4, "weight gradient {d}");
        // One sum by hand: tap 3 (base 40), lane 5, both images.
        let Runs {
            count: runs,
            len: run,
            source_stride: stride,
        } = tile.runs;
        let mut expected = 0.0f64;
        for (s, source) in sources.iter().enumerate() {
            for r in 0..runs {
                for j in 0..run {
                    let q = s * 30 + r * run + j;
                    expected +=
                        dy_t[q * lanes + 5] as f64 * source.values[40 + r * stride + j] as f64;
                }
            }
        }
        assert!(
            (a[3][0][5] as f64 - expected).abs() < 1e-4,
            "{} vs {expected}",
            a[3][0][5]
        );
    }
}
