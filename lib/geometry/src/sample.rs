//! Area-weighted uniform sampling of points on a mesh surface (reference
//! assets/paper.md §7): a triangle is drawn with probability proportional to its area,
//! then a point uniformly inside it. Seeded and reproducible.

use rand::RngExt;

use crate::mesh::TriMesh;
use crate::point::Point;
use crate::rng::rng;

/// Precomputed cumulative areas of a mesh, for repeated sampling.
#[derive(Debug, Clone)]
pub struct SurfaceSampler<'a> {
    mesh: &'a TriMesh,
    /// Cumulative triangle areas (square metres), accumulated in f64.
    cumulative: Vec<f64>,
}

impl<'a> SurfaceSampler<'a> {
    pub fn new(mesh: &'a TriMesh) -> Self {
        let mut total = 0.0;
        let cumulative = (0..mesh.triangle_count())
            .map(|t| {
                total += mesh.triangle_area(t) as f64;
                total
            })
            .collect();
        Self { mesh, cumulative }
    }

    /// Total surface area (square metres).
    pub fn area(&self) -> f64 {
        self.cumulative.last().copied().unwrap_or(0.0)
    }

    /// `count` points on the surface (the mesh's frame), determined by `seed`.
    /// An empty or zero-area mesh gives no points.
    pub fn sample(&self, count: usize, seed: u64) -> Vec<Point> {
        let total = self.area();
        if total.is_nan() || total <= 0.0 {
            return Vec::new();
        }
        let mut r = rng(seed);
        (0..count)
            .map(|_| {
                let u: f64 = r.random::<f64>() * total;
                let t = self
                    .cumulative
                    .partition_point(|&c| c <= u)
                    .min(self.cumulative.len() - 1);
                let [a, b, c] = self.mesh.triangle_corners(t);
                let s = r.random::<f32>().sqrt();
                let v = r.random::<f32>();
                let (wa, wb, wc) = (1.0 - s, s * (1.0 - v), s * v);
                [0, 1, 2].map(|k| wa * a[k] + wb * b[k] + wc * c[k])
            })
            .collect()
    }
}

/// The running totals of the areas of `triangles` (corner positions,
/// metres): each area half its cross product's norm in f32, accumulated in
/// f64 with 1e-12 added, so that no triangle of a collapsed prediction has
/// zero probability. The CDF from which the models' differentiable
/// samplers (the touch CNN's charts, the reconstruction's predicted
/// meshes) draw triangles; the last total is the whole area.
pub fn padded_area_cdf(triangles: impl IntoIterator<Item = [[f32; 3]; 3]>) -> Vec<f64> {
    let mut total = 0.0f64;
    triangles
        .into_iter()
        .map(|[a, b, c]| {
            let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
            let w = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
            let n = [
                u[1] * w[2] - u[2] * w[1],
                u[2] * w[0] - u[0] * w[2],
                u[0] * w[1] - u[1] * w[0],
            ];
            total += 0.5 * ((n[0] * n[0] + n[1] * n[1] + n[2] * n[2]) as f64).sqrt() + 1e-12;
            total
        })
        .collect()
}

/// The index of a triangle drawn from `cdf` (a [`padded_area_cdf`]) with
/// one draw of `r`: area-weighted. When the total is not finite (a
/// diverged prediction's NaN vertices) it is triangle 0 without a draw:
/// the points are NaN then, and the trainer reports the NaN loss.
pub fn draw_triangle(cdf: &[f64], r: &mut crate::rng::Rng) -> usize {
    let total = cdf.last().copied().unwrap_or(0.0);
    if !(total.is_finite() && total > 0.0) {
        return 0;
    }
    let x = r.random_range(0.0..total);
    cdf.partition_point(|&c| c < x).min(cdf.len() - 1)
}

/// `count` area-weighted uniform points on `mesh`, determined by `seed`.
pub fn sample_surface(mesh: &TriMesh, count: usize, seed: u64) -> Vec<Point> {
    SurfaceSampler::new(mesh).sample(count, seed)
}
