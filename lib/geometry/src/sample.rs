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

/// `count` area-weighted uniform points on `mesh`, determined by `seed`.
pub fn sample_surface(mesh: &TriMesh, count: usize, seed: u64) -> Vec<Point> {
    SurfaceSampler::new(mesh).sample(count, seed)
}
