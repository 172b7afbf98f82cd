//! The touch signal from a sensor's depth image, exactly as reference facts
//! §3 give it:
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

/// Maximum sensing depth (metres): deeper pixels are not in contact.
pub const MAX_DEPTH: f32 = 0.025;

const LIGHTS: [[f32; 3]; 3] = [[-0.5, 0.5, 1.0], [1.3, -0.4, 1.0], [1.3, 1.4, 1.0]];
const BOX_RADIUS: isize = 3; // 7 × 7

/// Whether a depth image holds a contact: at least one pixel in (0, m].
pub fn is_touch(depth: &[f32], max_depth: f32) -> bool {
    depth.iter().any(|&d| d > 0.0 && d <= max_depth)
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
/// reflected (…c b a | a b c…), by a summed-area table in f64: O(1) per
/// pixel whatever the radius.
pub fn box_mean_reflect(values: &[f32], width: usize, height: usize, radius: usize) -> Vec<f32> {
    let (pw, ph) = (width + 2 * radius, height + 2 * radius);
    // sat[(i + 1)·(pw + 1) + (j + 1)] = sum of the padded image over rows ≤ i, columns ≤ j.
    let mut sat = vec![0.0f64; (ph + 1) * (pw + 1)];
    for i in 0..ph {
        let r = reflect(i as isize - radius as isize, height as isize);
        let mut row_sum = 0.0f64;
        for j in 0..pw {
            let c = reflect(j as isize - radius as isize, width as isize);
            row_sum += values[r * width + c] as f64;
            sat[(i + 1) * (pw + 1) + (j + 1)] = sat[i * (pw + 1) + (j + 1)] + row_sum;
        }
    }
    let k = 2 * radius + 1;
    let area = (k * k) as f64;
    let mut out = vec![0.0f32; width * height];
    for r in 0..height {
        for c in 0..width {
            let at = |i: usize, j: usize| sat[i * (pw + 1) + j];
            let sum = at(r + k, c + k) - at(r, c + k) - at(r + k, c) + at(r, c);
            out[r * width + c] = (sum / area) as f32;
        }
    }
    out
}

/// The touch image (row-major RGB, `width × height × 3` bytes) of a depth
/// image (metres, 0 = background) with maximum sensing depth `max_depth`.
/// Surface points use `/121` as the release did, whatever the size.
pub fn touch_image(depth: &[f32], width: usize, height: usize, max_depth: f32) -> Vec<u8> {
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
    // Step 4: gradients.
    let at = |r: usize, c: usize| h[r * width + c];
    // Neighbours `lo` and `hi` are the pixel itself at a border.
    let gradient = |lo: f32, hi: f32, i: usize, n: usize| {
        if n < 2 {
            0.0
        } else if i == 0 || i == n - 1 {
            hi - lo
        } else {
            (hi - lo) / 2.0
        }
    };
    let mut out = vec![0u8; width * height * 3];
    for r in 0..height {
        for c in 0..width {
            let (c_lo, c_hi) = (c.saturating_sub(1), (c + 1).min(width - 1));
            let (r_lo, r_hi) = (r.saturating_sub(1), (r + 1).min(height - 1));
            let hx = gradient(at(r, c_lo), at(r, c_hi), c, width);
            let hy = gradient(at(r_lo, c), at(r_hi, c), r, height);
            let n = {
                let v = [-hx, -hy, 1.0];
                let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                [v[0] / len, v[1] / len, v[2] / len]
            };
            // Steps 5–7.
            let p = [r as f32 / 121.0, c as f32 / 121.0, at(r, c)];
            for (k, light) in LIGHTS.iter().enumerate() {
                let l = [light[0] - p[0], light[1] - p[1], light[2] - p[2]];
                let len = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
                let shade = 2.0 * (n[0] * l[0] + n[1] * l[1] + n[2] * l[2]) / len;
                let i = shade.clamp(0.0, 1.0);
                out[(r * width + c) * 3 + k] = (255.0 * i).clamp(0.0, 255.0) as u8;
            }
        }
    }
    out
}
