//! Normalisation: the object's bounding box is centred at the origin and
//! its longest side scaled to a given length. The appendix (A.1) says
//! 0.5 m; the code that made the paper's data scaled every object to
//! 1/3.1 ≈ 0.3226 m ([`RELEASE_LONGEST_SIDE`], the objects' default here;
//! assets/paper.md §2).

use crate::mesh::TriMesh;
use crate::point::{Point, scale, sub};

/// Longest side of a normalised object (metres) as appendix A.1 gives it.
pub const NORMALISED_LONGEST_SIDE: f32 = 0.5;

/// Longest side of the objects the authors' release made its data with
/// (metres): its `scale_points` divides the mesh, shifted to the positive
/// octant, by its largest coordinate and then by 3.1. The default of
/// every recipe (`[objects] longest_side_m`).
pub const RELEASE_LONGEST_SIDE: f32 = 1.0 / 3.1;

/// The similarity applied by [`normalize`]: `normalised = (original − center) · scale`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Normalization {
    /// Bounding-box centre of the original mesh (its units, its frame).
    pub center: Point,
    /// Uniform scale factor (metres per original unit).
    pub scale: f32,
}

impl Normalization {
    pub fn apply(&self, p: Point) -> Point {
        scale(sub(p, self.center), self.scale)
    }
}

/// Centres the bounding box at the origin and scales the longest side to
/// `longest_side` (metres). Returns the mesh and the transform applied.
/// An empty mesh or one of zero extent is returned unchanged with scale 1.
pub fn normalize_to(mesh: &TriMesh, longest_side: f32) -> (TriMesh, Normalization) {
    let Some(aabb) = mesh.aabb() else {
        return (
            mesh.clone(),
            Normalization {
                center: [0.0; 3],
                scale: 1.0,
            },
        );
    };
    let side = aabb.longest_side();
    let transform = Normalization {
        center: aabb.center(),
        scale: if side > 0.0 { longest_side / side } else { 1.0 },
    };
    let mut out = mesh.clone();
    out.map_positions(|p| transform.apply(p));
    (out, transform)
}

/// [`normalize_to`] with the appendix's 0.5 m.
pub fn normalize(mesh: &TriMesh) -> (TriMesh, Normalization) {
    normalize_to(mesh, NORMALISED_LONGEST_SIDE)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_is_centred_with_longest_side_half_a_metre() {
        let mesh = TriMesh::new(
            vec![[1., 2., 3.], [5., 2., 3.], [1., 4., 3.], [1., 2., 4.]],
            vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        );
        let (n, t) = normalize(&mesh);
        let b = n.aabb().unwrap();
        assert!((b.longest_side() - 0.5).abs() < 1e-6);
        for k in 0..3 {
            assert!(b.center()[k].abs() < 1e-6);
        }
        assert_eq!(t.center, [3., 3., 3.5]);
        assert!((t.scale - 0.125).abs() < 1e-7);
    }
}
