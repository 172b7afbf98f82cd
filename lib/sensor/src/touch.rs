//! The touch signal from a sensor's depth image, exactly as `assets/paper.md` §3
//! gives it (the release's renderer):
//!
//! 1. d := 1 where d > m or d = 0; Z = mask of d ≥ m (no contact);
//! 2. g = (m − d)·6/m, g = 0 on Z; h = g/30 + 0.4 (h ∈ [0.4, 0.6]);
//! 3. s = 7×7 box mean of h (borders reflected: …c b a | a b c…);
//!    h[Z] = s[Z];
//! 4. (h_y, h_x) = gradients of h (central differences inside, one-sided at
//!    the borders, as numpy.gradient); n = normalize(−h_x, −h_y, 1);
//! 5. P(i, j) = (i/121, j/121, h_ij) for row i, column j;
//! 6. one light per channel, L_R = (−0.5, 0.5, 1), L_G = (1.3, −0.4, 1),
//!    L_B = (1.3, 1.4, 1); I_c = clip(2·n·normalize(L_c − P), 0, 1);
//! 7. pixel = clip(255·I, 0, 255) truncated to u8.

use crate::camera::Camera;

/// Maximum sensing depth (metres): deeper pixels are not in contact.
pub const MAX_DEPTH: f32 = 0.025;

/// The touch camera as touch readings render it: [`Camera::TOUCH`] with the
/// far plane at 2 × the sensing depth. Nothing beyond the sensing depth
/// changes a reading (step 1 treats it as background), so the readings are
/// those of the 10 m camera; the depth buffer is finer and a view draws only
/// the triangles within a few centimetres.
pub const SENSING_CAMERA: Camera = Camera {
    far: 2.0 * MAX_DEPTH,
    ..Camera::TOUCH
};

const LIGHTS: [[f32; 3]; 3] = [[-0.5, 0.5, 1.0], [1.3, -0.4, 1.0], [1.3, 1.4, 1.0]];
const BOX_RADIUS: isize = 3; // 7 × 7

/// Whether a depth image holds a contact: at least one pixel in (0, m)
/// (step 1 counts d = m as no contact).
pub fn is_touch(depth: &[f32], max_depth: f32) -> bool {
    depth.iter().any(|&d| in_contact(d, max_depth))
}

/// Whether a depth pixel is in contact: 0 < d < m (0 is background; step
/// 1 counts d ≥ m as no contact).
pub fn in_contact(depth: f32, max_depth: f32) -> bool {
    depth > 0.0 && depth < max_depth
}

/// Reflected index (half-sample symmetric, scipy's `reflect`).
fn reflect(i: isize, n: isize) -> usize {
    let period = 2 * n;
    let mut k = i.rem_euclid(period);
    if k >= n {
        k = period - 1 - k;
    }
    k as usize
}

/// The mean over the (2·radius + 1)² box around every pixel, borders
/// reflected (…c b a | a b c…): a horizontal sum of each row's box in f64,
/// left to right, then a vertical sum of those, top to bottom, divided by
/// the box's area. [`touch_image`] sums in the same order.
pub fn box_mean_reflect(values: &[f32], width: usize, height: usize, radius: usize) -> Vec<f32> {
    let radius = radius as isize;
    let mut row_sums = vec![0.0f64; width * height];
    for r in 0..height {
        for c in 0..width {
            let mut sum = 0.0f64;
            for dc in -radius..=radius {
                sum += values[r * width + reflect(c as isize + dc, width as isize)] as f64;
            }
            row_sums[r * width + c] = sum;
        }
    }
    let area = ((2 * radius + 1) * (2 * radius + 1)) as f64;
    let mut out = vec![0.0f32; width * height];
    for r in 0..height {
        for c in 0..width {
            let mut sum = 0.0f64;
            for dr in -radius..=radius {
                sum += row_sums[reflect(r as isize + dr, height as isize) * width + c];
            }
            out[r * width + c] = (sum / area) as f32;
        }
    }
    out
}

/// The touch image (row-major RGB, `width × height × 3` bytes) of a depth
/// image (metres, 0 = background) with maximum sensing depth `max_depth`.
/// Surface points use `/121` as the release did, whatever the size.
///
/// This is the whole-image evaluation, step by step; [`touch_image`] gives
/// the same pixels faster by working only near the contact.
pub fn touch_image_reference(
    depth: &[f32],
    width: usize,
    height: usize,
    max_depth: f32,
) -> Vec<u8> {
    assert_eq!(depth.len(), width * height, "depth image size");
    let m = max_depth;
    // Steps 1–2.
    let no_contact: Vec<bool> = depth
        .iter()
        .map(|&d| {
            let d = if d > m || d == 0.0 { 1.0 } else { d };
            d >= m
        })
        .collect();
    let mut h: Vec<f32> = depth
        .iter()
        .zip(&no_contact)
        .map(|(&d, &z)| {
            let g = if z { 0.0 } else { (m - d) * 6.0 / m };
            g / 30.0 + 0.4
        })
        .collect();
    // Step 3: 7×7 box mean with reflected borders, written only inside Z.
    if no_contact.iter().any(|&z| z) {
        let mean = box_mean_reflect(&h, width, height, BOX_RADIUS as usize);
        for (k, &z) in no_contact.iter().enumerate() {
            if z {
                h[k] = mean[k];
            }
        }
    }
    let mut out = vec![0u8; width * height * 3];
    let window = ShadeWindow {
        h: &h,
        width,
        height,
        rows: (0, height),
        cols: (0, width),
    };
    shade_window(window, &mut out);
    out
}

/// A window of a height map to shade: the rows `rows` and columns `cols`
/// (half-open) of the `width` × `height` map `h`.
#[derive(Clone, Copy)]
struct ShadeWindow<'a> {
    h: &'a [f32],
    width: usize,
    height: usize,
    rows: (usize, usize),
    cols: (usize, usize),
}

/// Steps 4–7 for the window, written into `out`: eight lanes at a time
/// where the CPU has AVX2, four otherwise (x86-64's baseline). The same
/// IEEE operations in the same order either way (no fused multiply-adds),
/// so the same pixels on every machine.
fn shade_window(window: ShadeWindow, out: &mut [u8]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, checked just above.
        unsafe { shade_window_avx2(window, out) };
        return;
    }
    shade_window_lanes(window, out);
}

/// [`shade_window_lanes`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn shade_window_avx2(window: ShadeWindow, out: &mut [u8]) {
    shade_window_lanes(window, out);
}

#[inline(always)]
fn shade_window_lanes(window: ShadeWindow, out: &mut [u8]) {
    let ShadeWindow {
        h,
        width,
        height,
        rows,
        cols,
    } = window;
    // Step 4: gradients; neighbours `lo` and `hi` are the pixel itself at a
    // border, where the difference is one-sided (numpy.gradient).
    let neighbours = |i: usize, n: usize| -> (usize, usize, f32) {
        if n < 2 {
            (i, i, 0.0)
        } else if i == 0 || i == n - 1 {
            (i.saturating_sub(1), (i + 1).min(n - 1), 1.0)
        } else {
            (i - 1, i + 1, 0.5)
        }
    };
    let span = cols.1 - cols.0;
    // Per channel and column: the light's y minus the column's coordinate
    // (c/121), computed once (the same f32 operations as per pixel).
    let light_minus_col: Vec<Vec<f32>> = LIGHTS
        .iter()
        .map(|light| {
            (cols.0..cols.1)
                .map(|c| light[1] - c as f32 / 121.0)
                .collect()
        })
        .collect();
    let (mut hx, mut hy, mut nz) = (vec![0.0f32; span], vec![0.0f32; span], vec![0.0f32; span]);
    let mut shades = [vec![0u8; span], vec![0u8; span], vec![0u8; span]];
    for r in rows.0..rows.1 {
        let row = &h[r * width..(r + 1) * width];
        let (r_lo, r_hi, row_scale) = neighbours(r, height);
        let (above, below) = (&h[r_lo * width..], &h[r_hi * width..]);
        // The same differences as pixel by pixel, over slices so they
        // vectorise: h_y for every column, h_x inside the image's
        // borders, then the border columns one-sided.
        let (lower, upper) = (&above[cols.0..cols.1], &below[cols.0..cols.1]);
        for ((y, &b), &a) in hy.iter_mut().zip(upper).zip(lower) {
            *y = (b - a) * row_scale;
        }
        let inner = (cols.0.max(1), cols.1.min(width.saturating_sub(1)));
        if inner.0 < inner.1 {
            let left = &row[inner.0 - 1..inner.1 - 1];
            let right = &row[inner.0 + 1..inner.1 + 1];
            let out = &mut hx[inner.0 - cols.0..inner.1 - cols.0];
            for ((x, &b), &a) in out.iter_mut().zip(right).zip(left) {
                *x = (b - a) * 0.5;
            }
        }
        for c in (cols.0..cols.1).filter(|c| !(inner.0..inner.1).contains(c)) {
            let (c_lo, c_hi, col_scale) = neighbours(c, width);
            hx[c - cols.0] = (row[c_hi] - row[c_lo]) * col_scale;
        }
        // n = v/|v| with v = (−h_x, −h_y, 1); steps 5–7 with P = (r/121,
        // c/121, h): I = 2·n·(L − P)/|L − P| = 2·v·l/√(|v|²·|l|²), one
        // square root and one division per channel; one light (channel) at a
        // time over slices of equal length, so the loops vectorise.
        for ((n, &x), &y) in nz.iter_mut().zip(&hx).zip(&hy) {
            *n = x * x + y * y + 1.0; // |v|²
        }
        let px = r as f32 / 121.0;
        let heights = &row[cols.0..cols.1];
        for ((light, shade), l1s) in LIGHTS.iter().zip(&mut shades).zip(&light_minus_col) {
            let l0 = light[0] - px;
            let inputs = l1s.iter().zip(heights).zip(&hx).zip(&hy).zip(&nz);
            for (out, ((((&l1, &height), &x), &y), &n)) in shade.iter_mut().zip(inputs) {
                let l2 = light[2] - height;
                let len2 = l0 * l0 + l1 * l1 + l2 * l2;
                let dot = -x * l0 - y * l1 + l2;
                let value = 2.0 * dot / (n * len2).sqrt();
                // max/min clamp to [0, 1] and turn a NaN into 0 (what the
                // saturating `as u8` of clamp's NaN gave), so the product is
                // a number in [0, 255]: truncating it with the unchecked
                // conversion equals `as u8`, and vectorises (the checked
                // one does not, on x86-64's baseline).
                #[allow(clippy::manual_clamp)] // clamp keeps a NaN; this maps it to 0
                let scaled = 255.0 * value.max(0.0).min(1.0);
                // SAFETY: `scaled` is finite and in [0, 255], within i32.
                *out = unsafe { scaled.to_int_unchecked::<i32>() } as u8;
            }
        }
        let line = &mut out[(r * width + cols.0) * 3..(r * width + cols.1) * 3];
        for (k, px) in line.chunks_exact_mut(3).enumerate() {
            px.copy_from_slice(&[shades[0][k], shades[1][k], shades[2][k]]);
        }
    }
}

/// The no-contact image (every pixel at h = 0.4, n = (0, 0, 1)) of a
/// `width × height` sensor; the 121 × 121 one is computed once.
pub fn no_contact_image(width: usize, height: usize) -> Vec<u8> {
    static SENSOR: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
    let compute = || touch_image_reference(&vec![0.0; width * height], width, height, MAX_DEPTH);
    if (width, height) == (121, 121) {
        SENSOR.get_or_init(compute).clone()
    } else {
        compute()
    }
}

/// The touch image (row-major RGB, `width × height × 3` bytes) of a depth
/// image (metres, 0 = background) with maximum sensing depth `max_depth`:
/// the formula of assets/paper.md §3, evaluated only where it can differ from the
/// no-contact image.
///
/// Far from contact every height is h = 0.4 (the no-contact value, and the
/// 7 × 7 mean of no-contact heights, summed exactly), so the normal is
/// (0, 0, 1) and the pixel is the no-contact image's. The box mean reaches 3
/// pixels from a contact pixel (reflection at the borders keeps that true)
/// and the gradient one more: outside the contact's bounding box grown by 4
/// the no-contact image is copied, inside it steps 3–7 run as in
/// [`touch_image_reference`].
pub fn touch_image(depth: &[f32], width: usize, height: usize, max_depth: f32) -> Vec<u8> {
    // (touch_image_counted checks the image's size.)
    let rows = contact_row_counts(depth, width, max_depth);
    touch_image_counted(depth, width, height, max_depth, &rows)
}

/// The contact pixels of each row of a depth image `width` wide: what
/// [`touch_image`] and [`crate::camera::contact_points`] look at first
/// (most rows of a touch are all contact or none).
pub fn contact_row_counts(depth: &[f32], width: usize, max_depth: f32) -> Vec<u32> {
    // (A sum of 0/1s rather than a filtered count: it vectorises.)
    depth
        .chunks_exact(width)
        .map(|line| {
            line.iter()
                .map(|&d| u32::from(in_contact(d, max_depth)))
                .sum()
        })
        .collect()
}

/// [`touch_image`] given `rows`, the image's [`contact_row_counts`] (a
/// reader of the depth code counts them from the code, without a pass
/// over the metres).
pub(crate) fn touch_image_counted(
    depth: &[f32],
    width: usize,
    height: usize,
    max_depth: f32,
    rows: &[u32],
) -> Vec<u8> {
    assert_eq!(depth.len(), width * height, "depth image size");
    assert_eq!(rows.len(), height, "one contact count per row");
    let view = CountedDepth {
        depth,
        width,
        height,
        max_depth,
        rows,
    };
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, checked just above.
        return unsafe { touch_image_avx2(view) };
    }
    touch_image_lanes(view)
}

/// The arguments of [`touch_image_counted`].
#[derive(Clone, Copy)]
struct CountedDepth<'a> {
    depth: &'a [f32],
    width: usize,
    height: usize,
    max_depth: f32,
    /// Contact pixels per row.
    rows: &'a [u32],
}

/// [`touch_image_lanes`] compiled for AVX2 (the same operations: no fused
/// multiply-adds, so the same pixels).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn touch_image_avx2(view: CountedDepth) -> Vec<u8> {
    touch_image_lanes(view)
}

#[inline(always)]
fn touch_image_lanes(view: CountedDepth) -> Vec<u8> {
    let CountedDepth {
        depth,
        width,
        height,
        max_depth,
        rows,
    } = view;
    let m = max_depth;
    let contact = |d: f32| in_contact(d, m);
    // Bounding box of the contact pixels (d in (0, m)), from the rows'
    // counts, looking inside only the rows partly in contact.
    let (mut r0, mut r1, mut c0, mut c1) = (usize::MAX, 0, usize::MAX, 0);
    let mut full_rows = 0;
    for (r, (line, &count)) in depth.chunks_exact(width).zip(rows).enumerate() {
        let count = count as usize;
        if count == 0 {
            continue;
        }
        let (first, last) = if count == width {
            full_rows += 1;
            (0, width - 1)
        } else {
            let first = line.iter().position(|&d| contact(d));
            let last = line.iter().rposition(|&d| contact(d));
            (
                first.expect("a contact pixel"),
                last.expect("a contact pixel"),
            )
        };
        r0 = r0.min(r);
        r1 = r + 1;
        c0 = c0.min(first);
        c1 = c1.max(last + 1);
    }
    let mut out = no_contact_image(width, height);
    if r0 == usize::MAX {
        return out;
    }
    let grow =
        |lo: usize, hi: usize, by: usize, n: usize| (lo.saturating_sub(by), (hi + by).min(n));
    let radius = BOX_RADIUS as usize;
    // Heights: 0.4 everywhere but contact pixels (steps 1–2; computed at
    // every pixel of the box and selected, so the loop vectorises) …
    let mut h = vec![0.4f32; width * height];
    for r in r0..r1 {
        let span = r * width + c0..r * width + c1;
        for (v, &d) in h[span.clone()].iter_mut().zip(&depth[span]) {
            let g = ((m - d) * 6.0 / m) / 30.0 + 0.4;
            *v = if contact(d) { g } else { 0.4 };
        }
    }
    // … then the box mean at the no-contact pixels within reach (step 3),
    // unless there are none (every pixel in contact): rows within 3 + 1 of
    // the box, by separable sums in f64.
    if full_rows < height {
        box_mean_outside_contact(depth, &mut h, width, height, (r0, r1), (c0, c1), m);
    }
    // Steps 4–7 within reach of the gradient.
    let rows = grow(r0, r1, radius + 1, height);
    let cols = grow(c0, c1, radius + 1, width);
    let window = ShadeWindow {
        h: &h,
        width,
        height,
        rows,
        cols,
    };
    shade_window(window, &mut out);
    out
}

/// Step 3 of [`touch_image`]: the 7 × 7 box mean (borders reflected) of the
/// heights `h`, written at the no-contact pixels within reach of the contact
/// box `rows` × `cols` (half-open).
fn box_mean_outside_contact(
    depth: &[f32],
    h: &mut [f32],
    width: usize,
    height: usize,
    (r0, r1): (usize, usize),
    (c0, c1): (usize, usize),
    m: f32,
) {
    let contact = |d: f32| in_contact(d, m);
    let grow =
        |lo: usize, hi: usize, by: usize, n: usize| (lo.saturating_sub(by), (hi + by).min(n));
    let radius = BOX_RADIUS as usize;
    let (br0, br1) = grow(r0, r1, radius + 1, height);
    let (bc0, bc1) = grow(c0, c1, radius + 1, width);
    let (sr0, sr1) = grow(br0, br1, radius, height);
    let span = bc1 - bc0;
    // Horizontal 7-sums of the rows sr0..sr1 at the columns bc0..bc1.
    let mut row_sums = vec![0.0f64; (sr1 - sr0) * span];
    // Column c + dc, reflected, is reflected_cols[c − bc0 + dc + radius].
    let reflected_cols: Vec<usize> = (bc0 as isize - BOX_RADIUS..bc1 as isize + BOX_RADIUS)
        .map(|c| reflect(c, width as isize))
        .collect();
    // Heights are f32 in [0.4, 0.6], multiples of 2^-26: every sum here is
    // exact in f64 whatever the order, so a sliding sum equals the direct one.
    for r in sr0..sr1 {
        let row = &h[r * width..(r + 1) * width];
        let mut sum: f64 = reflected_cols[..2 * radius + 1]
            .iter()
            .map(|&cc| row[cc] as f64)
            .sum();
        row_sums[(r - sr0) * span] = sum;
        for k in 1..span {
            sum += row[reflected_cols[k + 2 * radius]] as f64 - row[reflected_cols[k - 1]] as f64;
            row_sums[(r - sr0) * span + k] = sum;
        }
    }
    let area = ((2 * radius + 1) * (2 * radius + 1)) as f64;
    let mut smoothed = Vec::new();
    for r in br0..br1 {
        // The box's rows, reflected; `None` for those outside sr0..sr1,
        // which hold no contact: 7 × 0.4.
        let rows: [Option<usize>; 2 * BOX_RADIUS as usize + 1] = std::array::from_fn(|k| {
            let rr = reflect(r as isize + k as isize - BOX_RADIUS, height as isize);
            (sr0..sr1).contains(&rr).then(|| (rr - sr0) * span)
        });
        for c in bc0..bc1 {
            if contact(depth[r * width + c]) {
                continue;
            }
            let mut sum = 0.0f64;
            for row in rows {
                sum += match row {
                    Some(start) => row_sums[start + (c - bc0)],
                    None => 7.0 * 0.4f32 as f64,
                };
            }
            smoothed.push((r * width + c, (sum / area) as f32));
        }
    }
    for (k, v) in smoothed {
        h[k] = v;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The AVX2 build of the shading (where the CPU has it) gives the
    /// baseline build's pixels, bit for bit, on a bumpy height map.
    #[test]
    fn the_shading_is_the_same_on_every_instruction_set() {
        let (w, h) = (121, 121);
        let heights: Vec<f32> = (0..w * h)
            .map(|k| {
                let (r, c) = ((k / w) as f32, (k % w) as f32);
                0.4 + 0.1 * ((r * 0.37).sin() * (c * 0.23).cos()).abs()
            })
            .collect();
        let (mut dispatched, mut baseline) = (vec![0u8; w * h * 3], vec![0u8; w * h * 3]);
        let window = ShadeWindow {
            h: &heights,
            width: w,
            height: h,
            rows: (0, h),
            cols: (0, w),
        };
        shade_window(window, &mut dispatched);
        shade_window_lanes(window, &mut baseline);
        assert_eq!(dispatched, baseline);
        assert!(
            baseline.iter().any(|&v| v != baseline[0]),
            "a flat image tests nothing"
        );
    }
}
