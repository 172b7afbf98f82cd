//! A point set's principal extents: its spans along the eigenvectors of
//! its covariance, and its thinness, the smallest span over the largest
//! (1 for a ball, about 0 for a sheet; a rod of 1 × 1 × 20 has 0.05).

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use crate::TriMesh;
use crate::point::Point;
use crate::sample::sample_surface;

/// The spans (metres) of `points` along their three principal axes,
/// largest first; zeros for fewer than two points.
pub fn principal_extents(points: &[Point]) -> [f32; 3] {
    if points.len() < 2 {
        return [0.0; 3];
    }
    let n = points.len() as f64;
    let mean = points
        .iter()
        .fold(Vector3::<f64>::zeros(), |m, p| m + to_vector(p))
        / n;
    let covariance = points.iter().fold(Matrix3::<f64>::zeros(), |c, p| {
        let d = to_vector(p) - mean;
        c + d * d.transpose()
    }) / n;
    let axes = SymmetricEigen::new(covariance).eigenvectors;
    let mut spans = [0.0f32; 3];
    for (k, span) in spans.iter_mut().enumerate() {
        let axis = axes.column(k);
        let (lo, hi) = points
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                let t = (to_vector(p) - mean).dot(&axis);
                (lo.min(t), hi.max(t))
            });
        *span = (hi - lo) as f32;
    }
    spans.sort_by(|a, b| b.total_cmp(a));
    spans
}

/// The smallest principal extent over the largest (0 when the largest is
/// 0).
pub fn thinness(points: &[Point]) -> f32 {
    let [largest, _, smallest] = principal_extents(points);
    if largest > 0.0 {
        smallest / largest
    } else {
        0.0
    }
}

/// Points drawn uniformly on a surface for its thinness
/// ([`surface_thinness`]).
pub const SURFACE_THINNESS_POINTS: usize = 3000;

/// The thinness of `mesh`'s surface, from [`SURFACE_THINNESS_POINTS`]
/// points drawn uniformly on it with `seed`.
pub fn surface_thinness(mesh: &TriMesh, seed: u64) -> f32 {
    thinness(&sample_surface(mesh, SURFACE_THINNESS_POINTS, seed))
}

fn to_vector(p: &Point) -> Vector3<f64> {
    Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The corners of a box of sides `s`, turned by a rotation about z and
    /// one about x (so no side lies along an axis).
    fn turned_box(s: [f32; 3]) -> Vec<Point> {
        let (a, b) = (0.5f32, 0.9f32);
        let mut out = Vec::new();
        for i in 0..8 {
            let c = [0, 1, 2].map(|k| {
                if i >> k & 1 == 1 {
                    s[k] / 2.0
                } else {
                    -s[k] / 2.0
                }
            });
            let z = [
                c[0] * a.cos() - c[1] * a.sin(),
                c[0] * a.sin() + c[1] * a.cos(),
                c[2],
            ];
            out.push([
                z[0],
                z[1] * b.cos() - z[2] * b.sin(),
                z[1] * b.sin() + z[2] * b.cos(),
            ]);
        }
        out
    }

    #[test]
    fn a_turned_box_has_its_sides_as_extents() {
        let e = principal_extents(&turned_box([0.4, 0.1, 0.02]));
        for (got, want) in e.iter().zip([0.4, 0.1, 0.02]) {
            assert!((got - want).abs() < 1e-5, "{e:?}");
        }
        assert!((thinness(&turned_box([0.4, 0.1, 0.02])) - 0.05).abs() < 1e-5);
        assert!((thinness(&turned_box([0.3, 0.2, 0.15])) - 0.5).abs() < 1e-5);
        assert_eq!(thinness(&[[1.0, 2.0, 3.0]]), 0.0);
    }
}
