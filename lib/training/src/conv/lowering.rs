//! The lowering of a convolution to matrix products: output positions in
//! blocks, im2col and col2im over them, and the strided matrix product
//! (gemm).

use crate::conv::{BLOCK_POSITIONS, ConvGeometry};

/// The output columns `ox` whose input column `ox·s + kx − p` lies inside
/// `0..w`.
pub(crate) fn valid_columns(kx: usize, g: &ConvGeometry) -> std::ops::Range<usize> {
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
pub(crate) struct Segment {
    pub(crate) image: usize,
    pub(crate) rows: std::ops::Range<usize>,
    pub(crate) column: usize,
}

impl Segment {
    /// Where each output channel's rows of this segment lie: in an image's
    /// `[C_out, H_out·W_out]` map and in a block matrix `[C_out, width]`
    /// (ranges of the same length).
    pub(crate) fn channel_rows(
        &self,
        g: &ConvGeometry,
        width: usize,
    ) -> impl Iterator<Item = (std::ops::Range<usize>, std::ops::Range<usize>)> {
        let (n, wo) = (g.positions(), g.out_width());
        let (len, start, column) = (self.rows.len() * wo, self.rows.start * wo, self.column);
        (0..g.out_channels).map(move |o| {
            let (in_map, in_block) = (o * n + start, o * width + column);
            (in_map..in_map + len, in_block..in_block + len)
        })
    }
}

/// The blocks of output positions one task lowers at a time, for the
/// images `images`: whole images packed side by side when they are small,
/// bands of output rows of one image when it is large, so that a block has
/// about [`BLOCK_POSITIONS`] columns (a patch matrix that stays in cache,
/// and matrix products wide enough to run at speed).
pub(crate) fn blocks(
    g: &ConvGeometry,
    images: std::ops::Range<usize>,
) -> Vec<(usize, Vec<Segment>)> {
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
pub(crate) fn images_per_task(g: &ConvGeometry, batch: usize) -> usize {
    BLOCK_POSITIONS
        .div_ceil(g.positions())
        .clamp(1, batch.max(1))
}

/// Lowers the output rows `seg.rows` of image `x [C_in, H, W]` into the
/// patch matrix `cols [C_in·k_h·k_w, width]` from column `seg.column`.
pub(crate) fn im2col(g: &ConvGeometry, x: &[f32], seg: &Segment, cols: &mut [f32], width: usize) {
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
pub(crate) fn col2im(g: &ConvGeometry, cols: &[f32], seg: &Segment, width: usize, dx: &mut [f32]) {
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

/// [`im2col`] of every segment's image of the batch `x` into the block's
/// columns `cols` (`width` wide).
pub(crate) fn gather_columns(
    g: &ConvGeometry,
    x: &[f32],
    segments: &[Segment],
    cols: &mut [f32],
    width: usize,
) {
    let image_len = g.in_channels * g.height * g.width;
    for seg in segments {
        im2col(
            g,
            &x[seg.image * image_len..][..image_len],
            seg,
            cols,
            width,
        );
    }
}

/// An operand of [`matmul`]: a row-major matrix, the transpose of one (its
/// rows read as columns), or a row-major matrix whose rows lie `stride`
/// values apart.
#[derive(Clone, Copy)]
pub enum Operand<'a> {
    Rows(&'a [f32]),
    Transposed(&'a [f32]),
    StridedRows(&'a [f32], usize),
}

impl<'a> Operand<'a> {
    /// The values and (row, column) strides of this operand read as a
    /// `rows × cols` matrix.
    fn strided(self, rows: usize, cols: usize) -> (&'a [f32], (isize, isize)) {
        match self {
            Operand::Rows(v) => (v, (cols as isize, 1)),
            Operand::Transposed(v) => (v, (1, rows as isize)),
            Operand::StridedRows(v, stride) => (v, (stride as isize, 1)),
        }
    }
}

/// `dst [m, n] (= dst if accumulate) + lhs [m, k] · rhs [k, n]`, `dst`
/// row-major; gemm on the calling thread (its callers parallelise).
pub fn matmul(dst: &mut [f32], mnk: [usize; 3], accumulate: bool, lhs: Operand, rhs: Operand) {
    let n = mnk[1];
    matmul_strided(dst, n, mnk, accumulate, lhs, rhs)
}

/// [`matmul`] into a `dst` whose rows lie `dst_stride` values apart.
pub fn matmul_strided(
    dst: &mut [f32],
    dst_stride: usize,
    mnk: [usize; 3],
    accumulate: bool,
    lhs: Operand,
    rhs: Operand,
) {
    let len = dst.len();
    // SAFETY: `dst` is borrowed mutably (no alias of the inputs) and holds
    // `len` values.
    unsafe {
        gemm_into(
            dst.as_mut_ptr(),
            len,
            dst_stride,
            mnk,
            accumulate,
            lhs,
            rhs,
            gemm::Parallelism::None,
        )
    }
}

/// `lhs [m, k] · rhs [k, n]` → a new row-major `[m, n]`, with `gemm`'s
/// own threads (`parallelism`: for one large product, where the
/// convolutions run many small ones in parallel), written without zeroing
/// the buffer first. `gemm` splits the output, not the sums: the same
/// digits whatever the thread count.
pub fn product(
    mnk: [usize; 3],
    lhs: Operand,
    rhs: Operand,
    parallelism: gemm::Parallelism,
) -> Vec<f32> {
    let [m, n, k] = mnk;
    if m * n == 0 {
        return Vec::new();
    }
    if k == 0 {
        return vec![0.0; m * n];
    }
    let mut out: Vec<f32> = Vec::with_capacity(m * n);
    let dst = &mut out.spare_capacity_mut()[..m * n];
    // SAFETY: `dst` holds m·n values, aliases nothing, and is only written
    // (`accumulate` false: gemm neither reads nor scales it), every value
    // once; then all m·n are initialised.
    unsafe {
        gemm_into(
            dst.as_mut_ptr().cast(),
            m * n,
            n,
            mnk,
            false,
            lhs,
            rhs,
            parallelism,
        );
        out.set_len(m * n);
    }
    out
}

/// The one `gemm` call of [`matmul_strided`] and [`product`]: `dst [m, n]`
/// (rows `dst_stride` apart, `dst_len` values from `dst`) `(= dst if
/// accumulate) + lhs · rhs`, the operands' bounds checked.
///
/// # Safety
///
/// `dst` points to `dst_len` writable values that alias neither operand
/// (initialised ones if `accumulate`).
#[allow(clippy::too_many_arguments)]
unsafe fn gemm_into(
    dst: *mut f32,
    dst_len: usize,
    dst_stride: usize,
    [m, n, k]: [usize; 3],
    accumulate: bool,
    lhs: Operand,
    rhs: Operand,
    parallelism: gemm::Parallelism,
) {
    let dst_strides = (dst_stride as isize, 1);
    let (lhs, lhs_strides) = lhs.strided(m, k);
    let (rhs, rhs_strides) = rhs.strided(k, n);
    // Bounds: the last element each operand can reach.
    let reach = |rows: usize, cols: usize, (rs, cs): (isize, isize)| {
        (rows.max(1) - 1) as isize * rs + (cols.max(1) - 1) as isize * cs
    };
    assert!(reach(m, n, dst_strides) < dst_len as isize);
    assert!(reach(m, k, lhs_strides) < lhs.len() as isize);
    assert!(reach(k, n, rhs_strides) < rhs.len() as isize);
    assert!(n <= dst_stride || m <= 1, "rows of dst overlap");
    // SAFETY: the asserts keep every access inside the operands and
    // `dst`'s `dst_len` values, whose rows do not overlap; the caller
    // vouches for `dst`.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst,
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
            parallelism,
        );
    }
}
