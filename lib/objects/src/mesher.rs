//! Marching tetrahedra: the zero level set of a signed function sampled on a
//! regular grid, as a closed, edge-manifold triangle mesh.
//!
//! Each grid cube is split into the six tetrahedra of the Freudenthal (Kuhn)
//! triangulation around its main diagonal; neighbouring cubes then share tet
//! faces exactly, so the piecewise-linear surface has no cracks and no
//! ambiguous cases (unlike marching cubes' face ambiguities). Surface
//! vertices sit on grid edges and are shared between tets through an
//! edge-keyed map. The grid must be padded so the function is positive on its
//! boundary; the surface is then closed.

use std::collections::HashMap;

use activetouch_geometry::TriMesh;
use activetouch_geometry::point::{Point, cross, dot, sub};

/// A regular grid of sample points (metres, object frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grid {
    /// Position of sample (0, 0, 0).
    pub origin: Point,
    /// Distance between neighbouring samples.
    pub spacing: f32,
    /// Samples along x, y, z (cells are one fewer).
    pub samples: [usize; 3],
}

impl Grid {
    pub fn point(&self, i: usize, j: usize, k: usize) -> Point {
        [
            self.origin[0] + i as f32 * self.spacing,
            self.origin[1] + j as f32 * self.spacing,
            self.origin[2] + k as f32 * self.spacing,
        ]
    }

    fn index(&self, i: usize, j: usize, k: usize) -> usize {
        (k * self.samples[1] + j) * self.samples[0] + i
    }
}

/// Corner offsets of a cube, corner `c` at bits (x, y, z) = (c&1, c>>1&1, c>>2&1).
const CORNERS: [[usize; 3]; 8] = [
    [0, 0, 0],
    [1, 0, 0],
    [0, 1, 0],
    [1, 1, 0],
    [0, 0, 1],
    [1, 0, 1],
    [0, 1, 1],
    [1, 1, 1],
];

/// The six tets of the Kuhn triangulation: corner 0 → one axis → two axes → 7.
const TETS: [[usize; 4]; 6] = [
    [0, 1, 3, 7], // x then y
    [0, 1, 5, 7], // x then z
    [0, 2, 3, 7], // y then x
    [0, 2, 6, 7], // y then z
    [0, 4, 5, 7], // z then x
    [0, 4, 6, 7], // z then y
];

/// Edge vertices are kept this far from the grid samples (as a fraction of the
/// edge), so no two surface vertices coincide.
const EDGE_MARGIN: f32 = 1e-3;

/// Extracts the surface `f = 0` (inside where `f < 0`) of `f` sampled on
/// `grid`. Triangles wind counter-clockwise seen from outside.
pub fn marching_tetrahedra(grid: &Grid, f: impl Fn(Point) -> f32) -> TriMesh {
    let [nx, ny, nz] = grid.samples;
    let mut values = vec![0.0f32; nx * ny * nz];
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let v = f(grid.point(i, j, k));
                // Exact zeros would put vertices on samples; treat them as outside.
                values[grid.index(i, j, k)] = if v == 0.0 { f32::MIN_POSITIVE } else { v };
            }
        }
    }

    let mut positions: Vec<Point> = Vec::new();
    let mut triangles: Vec<[u32; 3]> = Vec::new();
    let mut edge_vertex: HashMap<(u32, u32), u32> = HashMap::new();

    for k in 0..nz.saturating_sub(1) {
        for j in 0..ny.saturating_sub(1) {
            for i in 0..nx.saturating_sub(1) {
                let ids = CORNERS.map(|[dx, dy, dz]| grid.index(i + dx, j + dy, k + dz) as u32);
                let vals = ids.map(|id| values[id as usize]);
                let inside = vals.iter().filter(|&&v| v < 0.0).count();
                if inside == 0 || inside == 8 {
                    continue;
                }
                let corner_point = |c: usize| {
                    let [dx, dy, dz] = CORNERS[c];
                    grid.point(i + dx, j + dy, k + dz)
                };
                for tet in TETS {
                    let mut vertex_on = |a: usize, b: usize| -> u32 {
                        let (ga, gb) = (ids[a], ids[b]);
                        let key = (ga.min(gb), ga.max(gb));
                        *edge_vertex.entry(key).or_insert_with(|| {
                            let (va, vb) = (vals[a], vals[b]);
                            let t = (va / (va - vb)).clamp(EDGE_MARGIN, 1.0 - EDGE_MARGIN);
                            let (pa, pb) = (corner_point(a), corner_point(b));
                            positions.push([0, 1, 2].map(|c| pa[c] + t * (pb[c] - pa[c])));
                            (positions.len() - 1) as u32
                        })
                    };
                    let (ins, outs): (Vec<usize>, Vec<usize>) =
                        tet.iter().partition(|&&c| vals[c] < 0.0);
                    let new_tris: Vec<[u32; 3]> = match (ins.len(), outs.len()) {
                        (1, 3) => vec![[
                            vertex_on(ins[0], outs[0]),
                            vertex_on(ins[0], outs[1]),
                            vertex_on(ins[0], outs[2]),
                        ]],
                        (3, 1) => vec![[
                            vertex_on(outs[0], ins[0]),
                            vertex_on(outs[0], ins[1]),
                            vertex_on(outs[0], ins[2]),
                        ]],
                        (2, 2) => {
                            let ac = vertex_on(ins[0], outs[0]);
                            let ad = vertex_on(ins[0], outs[1]);
                            let bd = vertex_on(ins[1], outs[1]);
                            let bc = vertex_on(ins[1], outs[0]);
                            vec![[ac, ad, bd], [ac, bd, bc]]
                        }
                        _ => continue,
                    };
                    // Orient each triangle from the inside corners towards the outside ones.
                    let centroid = |cs: &[usize]| {
                        let mut s = [0.0f32; 3];
                        for &c in cs {
                            let p = corner_point(c);
                            for d in 0..3 {
                                s[d] += p[d] / cs.len() as f32;
                            }
                        }
                        s
                    };
                    let outward = sub(centroid(&outs), centroid(&ins));
                    for mut tri in new_tris {
                        let [a, b, c] = tri.map(|v| positions[v as usize]);
                        if dot(cross(sub(b, a), sub(c, a)), outward) < 0.0 {
                            tri.swap(1, 2);
                        }
                        triangles.push(tri);
                    }
                }
            }
        }
    }
    TriMesh::new(positions, triangles)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sphere_is_closed_with_the_right_volume() {
        let r = 0.2f32;
        let grid = Grid {
            origin: [-0.3; 3],
            spacing: 0.6 / 40.0,
            samples: [41; 3],
        };
        let mesh = marching_tetrahedra(&grid, |p| dot(p, p).sqrt() - r);
        assert!(mesh.is_closed(), "{:?}", mesh.edge_report());
        let v = mesh.signed_volume();
        let exact = 4.0 / 3.0 * std::f64::consts::PI * (r as f64).powi(3);
        assert!((v - exact).abs() / exact < 0.02, "volume {v} vs {exact}");
        for p in &mesh.positions {
            assert!((dot(*p, *p).sqrt() - r).abs() < grid.spacing * 0.1);
        }
    }
}
