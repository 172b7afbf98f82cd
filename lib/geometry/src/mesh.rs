//! The triangle mesh: f32 positions (metres, object frame), u32 triangle
//! indices with counter-clockwise winding seen from outside.

use std::collections::HashMap;

use crate::bounding_volume::Aabb;
use crate::error::{MeshError, MeshProblem, MeshSource};
use crate::point::{cross, norm, sub};

/// An indexed triangle mesh.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TriMesh {
    /// Vertex positions (metres, object frame).
    pub positions: Vec<[f32; 3]>,
    /// Triangles as indices into `positions`, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

/// Edge statistics of a mesh: a closed (watertight, edge-manifold) mesh has
/// every undirected edge shared by exactly two triangles with opposite directions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EdgeReport {
    /// Edges used by exactly one triangle.
    pub boundary_edges: usize,
    /// Edges used by three or more triangles.
    pub non_manifold_edges: usize,
    /// Edges used twice with the same direction (inconsistent winding).
    pub misoriented_edges: usize,
}

impl EdgeReport {
    /// True when every edge is shared by exactly two consistently wound triangles.
    pub fn is_closed(&self) -> bool {
        self.boundary_edges == 0 && self.non_manifold_edges == 0 && self.misoriented_edges == 0
    }
}

/// The largest coordinate a mesh may have (in its own units, before
/// normalisation): a triangle's doubled area is the norm of a cross product
/// of edge vectors, whose squared components overflow f32 for coordinates
/// beyond about 6e9.
pub const MAX_COORDINATE: f32 = 1e9;

impl TriMesh {
    pub fn new(positions: Vec<[f32; 3]>, triangles: Vec<[u32; 3]>) -> Self {
        Self {
            positions,
            triangles,
        }
    }

    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }

    /// The three corner positions of triangle `t`.
    pub fn triangle_corners(&self, t: usize) -> [[f32; 3]; 3] {
        let [a, b, c] = self.triangles[t];
        [
            self.positions[a as usize],
            self.positions[b as usize],
            self.positions[c as usize],
        ]
    }

    /// Area of triangle `t` (square metres).
    pub fn triangle_area(&self, t: usize) -> f32 {
        let [a, b, c] = self.triangle_corners(t);
        0.5 * norm(cross(sub(b, a), sub(c, a)))
    }

    /// Total surface area (square metres), accumulated in f64.
    pub fn surface_area(&self) -> f64 {
        (0..self.triangles.len())
            .map(|t| self.triangle_area(t) as f64)
            .sum()
    }

    /// Axis-aligned bounding box of the vertices; `None` for an empty mesh.
    pub fn aabb(&self) -> Option<Aabb> {
        Aabb::from_points(&self.positions)
    }

    /// Signed volume (cubic metres) by the divergence theorem: positive for a
    /// closed mesh wound counter-clockwise seen from outside.
    pub fn signed_volume(&self) -> f64 {
        self.triangles
            .iter()
            .map(|&[a, b, c]| {
                let p = self.positions[a as usize].map(f64::from);
                let q = self.positions[b as usize].map(f64::from);
                let r = self.positions[c as usize].map(f64::from);
                (p[0] * (q[1] * r[2] - q[2] * r[1]) - p[1] * (q[0] * r[2] - q[2] * r[0])
                    + p[2] * (q[0] * r[1] - q[1] * r[0]))
                    / 6.0
            })
            .sum()
    }

    /// Checks what every consumer relies on: at least one vertex and one
    /// triangle, finite coordinates within ±[`MAX_COORDINATE`], indices in
    /// range, no degenerate triangle
    /// (repeated index or zero area). `source` names the mesh in the error.
    pub fn validate(&self, source: &MeshSource) -> Result<(), MeshError> {
        let err = |problem| Err(MeshError::new(source.clone(), problem));
        if self.positions.is_empty() || self.triangles.is_empty() {
            return err(MeshProblem::Empty {
                vertices: self.positions.len(),
                triangles: self.triangles.len(),
            });
        }
        if let Some((vertex, &position)) = self
            .positions
            .iter()
            .enumerate()
            .find(|(_, p)| !p.iter().all(|c| c.is_finite()))
        {
            return err(MeshProblem::NonFiniteVertex { vertex, position });
        }
        if let Some((vertex, &position)) = self
            .positions
            .iter()
            .enumerate()
            .find(|(_, p)| p.iter().any(|c| c.abs() > MAX_COORDINATE))
        {
            return err(MeshProblem::OutOfRangeVertex {
                vertex,
                position,
                limit: MAX_COORDINATE,
            });
        }
        let vertex_count = self.positions.len();
        for (triangle, &indices) in self.triangles.iter().enumerate() {
            if let Some(&index) = indices.iter().find(|&&i| i as usize >= vertex_count) {
                return err(MeshProblem::IndexOutOfRange {
                    triangle,
                    index,
                    vertex_count,
                });
            }
        }
        // Zero area relative to the mesh's size: twice the area below
        // 1e-12 of the squared bounding-box diagonal.
        let diagonal = self.aabb().map(|b| b.diagonal()).unwrap_or(0.0);
        let min_double_area = 1e-12 * diagonal * diagonal;
        for (triangle, &indices) in self.triangles.iter().enumerate() {
            let [a, b, c] = indices;
            if a == b || b == c || a == c {
                return err(MeshProblem::DegenerateTriangle {
                    triangle,
                    indices,
                    why: "a vertex is repeated",
                });
            }
            if 2.0 * self.triangle_area(triangle) <= min_double_area {
                return err(MeshProblem::DegenerateTriangle {
                    triangle,
                    indices,
                    why: "zero area",
                });
            }
        }
        Ok(())
    }

    /// Counts boundary, non-manifold and misoriented edges.
    pub fn edge_report(&self) -> EdgeReport {
        // Key: undirected edge (low, high); value: (uses low->high, uses high->low).
        let mut uses: HashMap<(u32, u32), (u32, u32)> =
            HashMap::with_capacity(self.triangles.len() * 3 / 2 + 1);
        for &[a, b, c] in &self.triangles {
            for (u, v) in [(a, b), (b, c), (c, a)] {
                let entry = uses.entry((u.min(v), u.max(v))).or_default();
                if u < v {
                    entry.0 += 1;
                } else {
                    entry.1 += 1;
                }
            }
        }
        let mut report = EdgeReport::default();
        for &(forward, backward) in uses.values() {
            match forward + backward {
                1 => report.boundary_edges += 1,
                2 if forward != 1 => report.misoriented_edges += 1,
                2 => {}
                _ => report.non_manifold_edges += 1,
            }
        }
        report
    }

    /// True when the mesh is watertight and edge-manifold with consistent winding.
    pub fn is_closed(&self) -> bool {
        self.edge_report().is_closed()
    }

    /// Fails with [`MeshProblem::NotClosed`] unless the mesh is closed.
    pub fn require_closed(&self, source: &MeshSource) -> Result<(), MeshError> {
        let report = self.edge_report();
        if report.is_closed() {
            Ok(())
        } else {
            Err(MeshError::new(
                source.clone(),
                MeshProblem::NotClosed {
                    boundary_edges: report.boundary_edges,
                    non_manifold_edges: report.non_manifold_edges + report.misoriented_edges,
                },
            ))
        }
    }

    /// Merges vertices with bit-identical positions (STL and triangle soups
    /// store every corner separately) and drops unused vertices. Triangles are
    /// kept in order; their indices are renumbered in first-use order.
    pub fn welded(&self) -> TriMesh {
        let mut index_of: HashMap<[u32; 3], u32> = HashMap::with_capacity(self.positions.len());
        let mut positions = Vec::new();
        let mut remap = vec![u32::MAX; self.positions.len()];
        let triangles = self
            .triangles
            .iter()
            .map(|tri| {
                tri.map(|i| {
                    let i = i as usize;
                    if remap[i] == u32::MAX {
                        let p = self.positions[i];
                        // +0.0 and -0.0 are the same point.
                        let key = p.map(|c| (c + 0.0).to_bits());
                        remap[i] = *index_of.entry(key).or_insert_with(|| {
                            positions.push(p);
                            (positions.len() - 1) as u32
                        });
                    }
                    remap[i]
                })
            })
            .collect();
        TriMesh {
            positions,
            triangles,
        }
    }

    /// Drops vertices that no triangle uses, keeping the order of the rest.
    pub fn without_unused_vertices(&self) -> TriMesh {
        let mut used = vec![false; self.positions.len()];
        for tri in &self.triangles {
            for &i in tri {
                used[i as usize] = true;
            }
        }
        let mut remap = vec![u32::MAX; self.positions.len()];
        let mut positions = Vec::with_capacity(self.positions.len());
        for (i, &p) in self.positions.iter().enumerate() {
            if used[i] {
                remap[i] = positions.len() as u32;
                positions.push(p);
            }
        }
        let triangles = self
            .triangles
            .iter()
            .map(|tri| tri.map(|i| remap[i as usize]))
            .collect();
        TriMesh {
            positions,
            triangles,
        }
    }

    /// Number of connected components (triangles sharing a vertex are connected).
    pub fn connected_components(&self) -> usize {
        let mut parent: Vec<u32> = (0..self.positions.len() as u32).collect();
        fn find(parent: &mut [u32], mut i: u32) -> u32 {
            while parent[i as usize] != i {
                parent[i as usize] = parent[parent[i as usize] as usize];
                i = parent[i as usize];
            }
            i
        }
        for &[a, b, c] in &self.triangles {
            for (u, v) in [(a, b), (b, c)] {
                let (ru, rv) = (find(&mut parent, u), find(&mut parent, v));
                if ru != rv {
                    parent[ru.max(rv) as usize] = ru.min(rv);
                }
            }
        }
        let mut used = vec![false; self.positions.len()];
        for tri in &self.triangles {
            for &i in tri {
                used[i as usize] = true;
            }
        }
        (0..self.positions.len() as u32)
            .filter(|&i| used[i as usize] && find(&mut parent, i) == i)
            .count()
    }

    /// Applies `f` to every vertex position.
    pub fn map_positions(&mut self, f: impl Fn([f32; 3]) -> [f32; 3]) {
        for p in &mut self.positions {
            *p = f(*p);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn tetrahedron() -> TriMesh {
        TriMesh::new(
            vec![[0., 0., 0.], [1., 0., 0.], [0., 1., 0.], [0., 0., 1.]],
            vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        )
    }

    #[test]
    fn tetrahedron_is_closed_with_positive_volume() {
        let t = tetrahedron();
        assert!(t.is_closed());
        assert!((t.signed_volume() - 1.0 / 6.0).abs() < 1e-9);
        t.validate(&MeshSource::generated("tet")).unwrap();
    }

    #[test]
    fn open_and_flipped_meshes_are_reported() {
        let mut t = tetrahedron();
        t.triangles.pop();
        assert_eq!(t.edge_report().boundary_edges, 3);
        let mut t = tetrahedron();
        t.triangles[0] = [0, 1, 2];
        assert_eq!(t.edge_report().misoriented_edges, 3);
    }

    #[test]
    fn validation_names_the_source_and_problem() {
        let src = MeshSource::file("broken.obj");
        let empty = TriMesh::default().validate(&src).unwrap_err();
        assert!(matches!(empty.problem, MeshProblem::Empty { .. }));
        assert!(
            empty
                .to_string()
                .starts_with("broken.obj: the mesh is empty")
        );

        let mut nan = tetrahedron();
        nan.positions[2][1] = f32::NAN;
        let e = nan.validate(&src).unwrap_err();
        assert!(matches!(
            e.problem,
            MeshProblem::NonFiniteVertex { vertex: 2, .. }
        ));

        let mut inf = tetrahedron();
        inf.positions[1][0] = f32::INFINITY;
        assert!(matches!(
            inf.validate(&src).unwrap_err().problem,
            MeshProblem::NonFiniteVertex { vertex: 1, .. }
        ));

        let mut oob = tetrahedron();
        oob.triangles[3] = [1, 2, 9];
        assert!(matches!(
            oob.validate(&src).unwrap_err().problem,
            MeshProblem::IndexOutOfRange {
                triangle: 3,
                index: 9,
                ..
            }
        ));

        let mut repeated = tetrahedron();
        repeated.triangles[1] = [0, 1, 1];
        assert!(matches!(
            repeated.validate(&src).unwrap_err().problem,
            MeshProblem::DegenerateTriangle { triangle: 1, .. }
        ));

        let mut flat = tetrahedron();
        flat.positions.push([2., 0., 0.]);
        flat.triangles.push([0, 1, 4]); // collinear corners
        let e = flat.validate(&src).unwrap_err();
        assert!(matches!(
            e.problem,
            MeshProblem::DegenerateTriangle {
                triangle: 4,
                why: "zero area",
                ..
            }
        ));
    }

    #[test]
    fn welding_merges_identical_corners() {
        let t = tetrahedron();
        let soup = TriMesh::new(
            t.triangles
                .iter()
                .flat_map(|tri| tri.map(|i| t.positions[i as usize]))
                .collect(),
            (0..4).map(|k| [3 * k, 3 * k + 1, 3 * k + 2]).collect(),
        );
        assert!(!soup.is_closed());
        let welded = soup.welded();
        assert_eq!(welded.vertex_count(), 4);
        assert!(welded.is_closed());
    }
}
