//! Analytic closed meshes (icosphere, cuboid) for tests, examples and the
//! grasp checks of later stages.

use std::collections::HashMap;

use crate::mesh::TriMesh;
use crate::point::{normalize, scale};

/// An icosphere of `radius` metres centred at the origin: an icosahedron
/// subdivided `subdivisions` times (10·4^s + 2 vertices), projected onto the
/// sphere. Closed, counter-clockwise seen from outside.
pub fn icosphere(radius: f32, subdivisions: u32) -> TriMesh {
    let t = (1.0 + 5f32.sqrt()) / 2.0;
    let mut positions: Vec<[f32; 3]> = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ]
    .iter()
    .map(|&p| normalize(p))
    .collect();
    let mut triangles: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..subdivisions {
        let mut midpoint: HashMap<(u32, u32), u32> = HashMap::new();
        let mut mid = |a: u32, b: u32, positions: &mut Vec<[f32; 3]>| -> u32 {
            *midpoint.entry((a.min(b), a.max(b))).or_insert_with(|| {
                let (p, q) = (positions[a as usize], positions[b as usize]);
                positions.push(normalize([p[0] + q[0], p[1] + q[1], p[2] + q[2]]));
                (positions.len() - 1) as u32
            })
        };
        let mut next = Vec::with_capacity(triangles.len() * 4);
        for &[a, b, c] in &triangles {
            let ab = mid(a, b, &mut positions);
            let bc = mid(b, c, &mut positions);
            let ca = mid(c, a, &mut positions);
            next.extend_from_slice(&[[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        triangles = next;
    }
    for p in &mut positions {
        *p = scale(*p, radius);
    }
    TriMesh::new(positions, triangles)
}

/// An axis-aligned box centred at the origin with the given half extents
/// (metres): 8 vertices, 12 triangles, closed.
pub fn cuboid(half: [f32; 3]) -> TriMesh {
    let positions = (0..8)
        .map(|c| {
            [
                if c & 1 == 0 { -half[0] } else { half[0] },
                if c & 2 == 0 { -half[1] } else { half[1] },
                if c & 4 == 0 { -half[2] } else { half[2] },
            ]
        })
        .collect();
    let triangles = vec![
        [0, 2, 1],
        [1, 2, 3], // z−
        [4, 5, 6],
        [5, 7, 6], // z+
        [0, 1, 4],
        [1, 5, 4], // y−
        [2, 6, 3],
        [3, 6, 7], // y+
        [0, 4, 2],
        [2, 4, 6], // x−
        [1, 3, 5],
        [3, 7, 5], // x+
    ];
    TriMesh::new(positions, triangles)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn icosphere_and_cuboid_are_closed_with_positive_volume() {
        for s in 0..4 {
            let m = icosphere(1.0, s);
            assert_eq!(m.vertex_count(), 10 * 4usize.pow(s) + 2);
            assert!(m.is_closed());
            assert!(m.signed_volume() > 0.0);
        }
        let b = cuboid([1.0, 2.0, 3.0]);
        assert!(b.is_closed());
        assert!((b.signed_volume() - 48.0).abs() < 1e-9);
    }
}
