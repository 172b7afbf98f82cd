//! Pinhole cameras in the OpenGL convention: a camera looks along its own
//! −z, +y is image up, +x image right; poses map the camera frame into the
//! object frame (metres).

use nalgebra::{Isometry3, Point3, Vector3};
use serde::{Deserialize, Serialize};

/// Intrinsics of a square-pixel perspective camera.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Camera {
    /// Vertical field of view (degrees).
    pub fov_y_degrees: f32,
    pub width: usize,
    pub height: usize,
    /// Clipping planes (metres along the view axis).
    pub near: f32,
    pub far: f32,
}

impl Camera {
    /// The DIGIT-like touch sensor camera (assets/paper.md §3): 40°, 121 × 121 pixels,
    /// near 0.0001 m, far 10 m.
    pub const TOUCH: Camera = Camera {
        fov_y_degrees: 40.0,
        width: 121,
        height: 121,
        near: 0.0001,
        far: 10.0,
    };

    /// The vision camera (assets/paper.md §6): 60°, 256 × 256, near 0.01 m, far 10 m.
    pub const VISION: Camera = Camera {
        fov_y_degrees: 60.0,
        width: 256,
        height: 256,
        near: 0.01,
        far: 10.0,
    };

    /// tan(fov_y / 2).
    pub fn tan_half_fov(&self) -> f32 {
        (self.fov_y_degrees.to_radians() / 2.0).tan()
    }

    /// Direction (camera frame, unnormalised, z = −1) through the centre of
    /// pixel (row, col): with c = (width − 1)/2 and r = (height − 1)/2,
    /// x = (col − c)/c·tan(fov/2)·aspect, y = −(row − r)/r·tan(fov/2), as the
    /// release's back-projection (assets/paper.md §3: (col − 60)/60·tan 20° for 121 px).
    /// A point at depth d along the ray is `d · direction`.
    pub fn pixel_direction(&self, row: usize, col: usize) -> Vector3<f32> {
        let t = self.tan_half_fov();
        let cx = (self.width as f32 - 1.0) / 2.0;
        let cy = (self.height as f32 - 1.0) / 2.0;
        let aspect = self.width as f32 / self.height as f32;
        Vector3::new(
            (col as f32 - cx) / cx * t * aspect,
            -(row as f32 - cy) / cy * t,
            -1.0,
        )
    }

    /// The camera-frame point seen at (row, col) at depth `depth` (metres
    /// along the view axis).
    pub fn back_project(&self, row: usize, col: usize, depth: f32) -> Point3<f32> {
        Point3::from(self.pixel_direction(row, col) * depth)
    }
}

/// A depth image: metres along the camera's view axis, row-major, 0 where
/// nothing was hit (assets/paper.md §3: background 0).
#[derive(Debug, Clone, PartialEq)]
pub struct DepthImage {
    pub width: usize,
    pub height: usize,
    pub depth: Vec<f32>,
}

impl DepthImage {
    pub fn at(&self, row: usize, col: usize) -> f32 {
        self.depth[row * self.width + col]
    }
}

/// Back-projects the pixels with 0 < depth < `max_depth` into the object
/// frame through `pose` (camera → object): the ground-truth local points of
/// a touch (assets/paper.md §3).
pub fn contact_points(
    camera: &Camera,
    image: &DepthImage,
    pose: &Isometry3<f32>,
    max_depth: f32,
) -> Vec<Point3<f32>> {
    contact_points_as(camera, image, pose, max_depth, |p| p)
}

/// [`contact_points`], each point passed through `into` as it is made (for
/// example into `[f32; 3]`, without a second vector).
pub fn contact_points_as<T, F: Fn(Point3<f32>) -> T>(
    camera: &Camera,
    image: &DepthImage,
    pose: &Isometry3<f32>,
    max_depth: f32,
    into: F,
) -> Vec<T> {
    let rows = crate::touch::contact_row_counts(&image.depth, image.width, max_depth);
    contact_points_counted(camera, image, pose, max_depth, &rows, into)
}

/// [`contact_points_as`] given `rows`, the image's
/// [`crate::touch::contact_row_counts`].
pub(crate) fn contact_points_counted<T, F: Fn(Point3<f32>) -> T>(
    camera: &Camera,
    image: &DepthImage,
    pose: &Isometry3<f32>,
    max_depth: f32,
    rows: &[u32],
    into: F,
) -> Vec<T> {
    assert_eq!(rows.len(), image.height, "one contact count per row");
    let view = ContactView {
        camera,
        image,
        pose,
        max_depth,
        rows,
    };
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, checked just above.
        return unsafe { contact_points_avx2(view, into) };
    }
    contact_points_lanes(view, into)
}

/// The arguments of [`contact_points_as`] but the conversion.
#[derive(Clone, Copy)]
struct ContactView<'a> {
    camera: &'a Camera,
    image: &'a DepthImage,
    pose: &'a Isometry3<f32>,
    max_depth: f32,
    /// Contact pixels per row.
    rows: &'a [u32],
}

/// [`contact_points_lanes`] compiled for AVX2 (the same operations: no fused
/// multiply-adds, so the same points).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn contact_points_avx2<T>(view: ContactView, into: impl Fn(Point3<f32>) -> T) -> Vec<T> {
    contact_points_lanes(view, into)
}

#[inline(always)]
fn contact_points_lanes<T>(view: ContactView, into: impl Fn(Point3<f32>) -> T) -> Vec<T> {
    let ContactView {
        camera,
        image,
        pose,
        max_depth,
        rows,
    } = view;
    // The rays of `pixel_direction`, one per column and one per row, moved
    // once into the object frame: a point is origin + d·(x_col + y_row − z).
    let (t, cx, cy) = (
        camera.tan_half_fov(),
        (camera.width as f32 - 1.0) / 2.0,
        (camera.height as f32 - 1.0) / 2.0,
    );
    let aspect = camera.width as f32 / camera.height as f32;
    let rotation = pose.rotation.to_rotation_matrix();
    let (x_axis, y_axis, z_axis) = (
        rotation.matrix().column(0).into_owned(),
        rotation.matrix().column(1).into_owned(),
        rotation.matrix().column(2).into_owned(),
    );
    let columns: Vec<_> = (0..image.width)
        .map(|col| x_axis * ((col as f32 - cx) / cx * t * aspect))
        .collect();
    // The same per axis (one slice per coordinate), for rows wholly in
    // contact, where the three coordinates are computed a slice at a time.
    let column_axes: [Vec<f32>; 3] =
        std::array::from_fn(|k| columns.iter().map(|c| c[k]).collect());
    let mut row_axes: [Vec<f32>; 3] = std::array::from_fn(|_| vec![0.0; image.width]);
    let origin = pose.translation.vector;
    let in_contact = |d: f32| crate::touch::in_contact(d, max_depth);
    let contact: u32 = rows.iter().sum();
    let mut points = Vec::with_capacity(contact as usize);
    for (row, (depths, &count)) in image.depth.chunks_exact(image.width).zip(rows).enumerate() {
        if count == 0 {
            continue;
        }
        let y = y_axis * (-(row as f32 - cy) / cy * t) - z_axis;
        if count as usize == image.width {
            // A row wholly in contact (most rows of a touch): no branch,
            // origin + (column + y)·d coordinate by coordinate.
            for ((out, column), k) in row_axes.iter_mut().zip(&column_axes).zip(0..3) {
                let (o, yk) = (origin[k], y[k]);
                for ((v, &c), &d) in out.iter_mut().zip(column).zip(depths) {
                    *v = o + (c + yk) * d;
                }
            }
            let [xs, ys, zs] = &row_axes;
            points.extend(
                xs.iter()
                    .zip(ys)
                    .zip(zs)
                    .map(|((&x, &y), &z)| into(Point3::new(x, y, z))),
            );
        } else {
            points.extend(
                columns
                    .iter()
                    .zip(depths)
                    .filter(|(_, d)| in_contact(**d))
                    .map(|(column, &d)| into(Point3::from(origin + (column + y) * d))),
            );
        }
    }
    points
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    /// A row wholly in contact is computed coordinate by coordinate, other
    /// rows point by point: the same bits either way, and on the AVX2 and
    /// baseline builds; the points are those of `back_project` moved
    /// through the pose (to rounding).
    #[test]
    fn full_and_partial_rows_give_the_same_points() {
        let camera = Camera::TOUCH;
        let (w, h) = (camera.width, camera.height);
        let depth: Vec<f32> = (0..w * h)
            .map(|k| 0.01 + 0.005 * ((k % w) as f32 * 0.11).sin() * ((k / w) as f32 * 0.07).cos())
            .collect();
        let pose = Isometry3::from_parts(
            Translation3::new(0.1, -0.05, 0.2),
            UnitQuaternion::from_euler_angles(0.3, -1.1, 2.0),
        );
        let full = DepthImage {
            width: w,
            height: h,
            depth: depth.clone(),
        };
        // One pixel per row out of contact: every row takes the other path.
        let mut holed = full.clone();
        for r in 0..h {
            holed.depth[r * w + (r * 7) % w] = 0.0;
        }
        let all = contact_points_as(&camera, &full, &pose, 0.025, |p| p);
        // The baseline build (called directly, not through the AVX2
        // dispatch) gives the same bits.
        let rows = |image: &DepthImage| crate::touch::contact_row_counts(&image.depth, w, 0.025);
        let (full_rows, holed_rows) = (rows(&full), rows(&holed));
        let view = |image, rows| ContactView {
            camera: &camera,
            image,
            pose: &pose,
            max_depth: 0.025,
            rows,
        };
        assert_eq!(contact_points_lanes(view(&full, &full_rows), |p| p), all);
        assert_eq!(
            contact_points_lanes(view(&holed, &holed_rows), |p| p),
            contact_points(&camera, &holed, &pose, 0.025)
        );
        let some = contact_points(&camera, &holed, &pose, 0.025);
        assert_eq!(all.len(), w * h);
        assert_eq!(some.len(), w * h - h);
        let kept = (0..w * h).filter(|&k| k % w != ((k / w) * 7) % w);
        for (k, q) in kept.zip(&some) {
            assert_eq!(all[k], *q, "pixel {k}");
        }
        for (k, p) in all.iter().enumerate() {
            let expected = pose * camera.back_project(k / w, k % w, depth[k]);
            assert!((p - expected).norm() < 1e-6, "pixel {k}: {p} vs {expected}");
        }
    }
}
