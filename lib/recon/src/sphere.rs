//! The initial shape of the reconstruction model (assets/paper.md §4): 76 vision
//! charts covering a sphere of radius 0.25 m (object frame).
//!
//! Layout (ours): 76 centres on a spherical Fibonacci lattice, evened out
//! by Lloyd relaxation (30 steps); a centre's
//! chart is its spherical Voronoi cell (corners = circumcentres of the
//! convex hull's triangles around it). A cell with m corners becomes a
//! patch of 1 + 3m vertices and 4m triangles: the centre, an inner ring of m
//! points half way to the corners, and a border of the m corners and the m
//! edge midpoints. A hexagonal cell gives the release's 19 vertices (12 on
//! the border) and 24 triangles. Corners are shared by three charts and
//! midpoints by two: those border vertices coincide in position.

use activetouch_geometry::{MeshSource, TriMesh, hull::ConvexHull};
use std::collections::HashMap;

/// Vision charts on the sphere.
pub const CHARTS: usize = 76;
/// Radius of the initial sphere (metres): the release's chart sphere
/// (`vision_charts.obj`, mean radius 0.252 m), sized for its objects of
/// longest side 1/3.1 m, the default here, which it encloses.
pub const RADIUS: f32 = 0.25;

/// Identity of a border vertex shared between charts: a Voronoi corner (a
/// hull triangle) or the midpoint between two corners.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum BorderKey {
    Corner(u32),
    Midpoint(u32, u32),
}

/// One vision chart: local vertices and triangles (indices into
/// `vertices`), and the keys of its border vertices.
#[derive(Clone, Debug)]
pub struct Chart {
    pub vertices: Vec<[f32; 3]>,
    pub triangles: Vec<[usize; 3]>,
    /// `(local vertex, key)` of the border vertices.
    pub border: Vec<(usize, BorderKey)>,
}

/// The 76 charts.
#[derive(Clone, Debug)]
pub struct ChartSphere {
    pub charts: Vec<Chart>,
}

fn normalize(v: [f32; 3]) -> [f32; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    [v[0] / n, v[1] / n, v[2] / n]
}

fn scale(v: [f32; 3], s: f32) -> [f32; 3] {
    [v[0] * s, v[1] * s, v[2] * s]
}

fn add(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// `n` points of a spherical Fibonacci lattice on the unit sphere.
pub fn fibonacci_points(n: usize) -> Vec<[f32; 3]> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - (2.0 * i as f64 + 1.0) / n as f64;
            let r = (1.0 - z * z).sqrt();
            let phi = golden * i as f64;
            [(r * phi.cos()) as f32, (r * phi.sin()) as f32, z as f32]
        })
        .collect()
}

/// Relaxation steps of the centres.
const LLOYD_ITERATIONS: usize = 30;

/// The spherical Voronoi diagram of unit vectors `centres`: the corners
/// (one per convex-hull triangle, its outward normal) and, per centre, its
/// corners in counter-clockwise order seen from outside.
fn voronoi(centres: &[[f32; 3]]) -> (Vec<[f32; 3]>, Vec<Vec<u32>>) {
    let n = centres.len();
    let hull = ConvexHull::of_points(centres, &MeshSource::generated("chart sphere"))
        .expect("points spread over a sphere are in general position");
    let mesh = hull.mesh();
    // Hull vertices are the centres, possibly reordered: match them.
    let index_of: Vec<usize> = mesh
        .positions
        .iter()
        .map(|p| {
            (0..n)
                .min_by(|&a, &b| {
                    let d = |i: usize| {
                        let q = sub(centres[i], *p);
                        dot(q, q)
                    };
                    d(a).total_cmp(&d(b))
                })
                .expect("points")
        })
        .collect();
    let corner: Vec<[f32; 3]> = mesh
        .triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| mesh.positions[i as usize]);
            let mut nrm = normalize(cross(sub(b, a), sub(c, a)));
            if dot(nrm, add(add(a, b), c)) < 0.0 {
                nrm = scale(nrm, -1.0);
            }
            nrm
        })
        .collect();
    let mut cells = vec![Vec::new(); n];
    for (f, t) in mesh.triangles.iter().enumerate() {
        for &v in t {
            cells[index_of[v as usize]].push(f as u32);
        }
    }
    for (i, faces) in cells.iter_mut().enumerate() {
        let c = centres[i];
        let helper = if c[0].abs() < 0.9 {
            [1.0, 0.0, 0.0]
        } else {
            [0.0, 1.0, 0.0]
        };
        let e1 = normalize(cross(c, helper));
        let e2 = cross(c, e1);
        faces.sort_by(|&a, &b| {
            let ang = |f: u32| {
                let d = sub(corner[f as usize], c);
                dot(d, e2).atan2(dot(d, e1))
            };
            ang(a).total_cmp(&ang(b))
        });
    }
    (corner, cells)
}

impl ChartSphere {
    /// The 76 charts of radius [`RADIUS`].
    pub fn new() -> ChartSphere {
        Self::with(CHARTS, RADIUS)
    }

    /// `n` charts on a sphere of `radius` (metres).
    pub fn with(n: usize, radius: f32) -> ChartSphere {
        // Lloyd relaxation: every centre moves to its cell's mean corner,
        // which evens out the cells' sizes.
        let mut centres = fibonacci_points(n);
        for _ in 0..LLOYD_ITERATIONS {
            let (corner, cells) = voronoi(&centres);
            centres = cells
                .iter()
                .map(|faces| {
                    normalize(
                        faces
                            .iter()
                            .fold([0.0; 3], |acc, &f| add(acc, corner[f as usize])),
                    )
                })
                .collect();
        }
        let (corner, cells) = voronoi(&centres);
        let charts = (0..n)
            .map(|i| {
                let (c, faces) = (centres[i], &cells[i]);
                let m = faces.len();
                let mut vertices = vec![scale(c, radius)];
                for &f in faces {
                    vertices.push(scale(normalize(add(c, corner[f as usize])), radius));
                }
                let mut border = Vec::with_capacity(2 * m);
                for j in 0..m {
                    let (f, g) = (faces[j], faces[(j + 1) % m]);
                    vertices.push(scale(corner[f as usize], radius));
                    border.push((vertices.len() - 1, BorderKey::Corner(f)));
                    let mid = normalize(add(corner[f as usize], corner[g as usize]));
                    vertices.push(scale(mid, radius));
                    border.push((vertices.len() - 1, BorderKey::Midpoint(f.min(g), f.max(g))));
                }
                let inner = |j: usize| 1 + j % m;
                let corner_v = |j: usize| 1 + m + 2 * (j % m);
                let mid_v = |j: usize| 2 + m + 2 * (j % m);
                let mut triangles = Vec::with_capacity(4 * m);
                for j in 0..m {
                    triangles.push([0, inner(j), inner(j + 1)]);
                    triangles.push([inner(j), corner_v(j), mid_v(j)]);
                    triangles.push([inner(j), mid_v(j), inner(j + 1)]);
                    triangles.push([inner(j + 1), mid_v(j), corner_v(j + 1)]);
                }
                Chart {
                    vertices,
                    triangles,
                    border,
                }
            })
            .collect();
        ChartSphere { charts }
    }

    /// All charts as one mesh with coincident border vertices merged (for
    /// checks and pictures).
    pub fn merged_mesh(&self) -> TriMesh {
        let mut positions = Vec::new();
        let mut triangles = Vec::new();
        let mut shared: HashMap<BorderKey, u32> = HashMap::new();
        for chart in &self.charts {
            let border: HashMap<usize, BorderKey> = chart.border.iter().copied().collect();
            let ids: Vec<u32> = (0..chart.vertices.len())
                .map(|v| {
                    let mut fresh = || {
                        positions.push(chart.vertices[v]);
                        positions.len() as u32 - 1
                    };
                    match border.get(&v) {
                        Some(key) => *shared.entry(*key).or_insert_with(fresh),
                        None => fresh(),
                    }
                })
                .collect();
            for t in &chart.triangles {
                triangles.push(t.map(|i| ids[i]));
            }
        }
        TriMesh::new(positions, triangles)
    }
}

impl Default for ChartSphere {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seventy_six_charts_close_a_sphere() {
        let sphere = ChartSphere::new();
        assert_eq!(sphere.charts.len(), 76);
        // Cells of 4 to 7 corners (hexagons are the release's 19 vertices
        // and 24 triangles); Euler's formula: Σ (6 − corners) = 12.
        let corners: Vec<i64> = sphere
            .charts
            .iter()
            .map(|c| (c.vertices.len() as i64 - 1) / 3)
            .collect();
        assert!(corners.iter().all(|m| (4..=7).contains(m)), "{corners:?}");
        assert_eq!(corners.iter().map(|m| 6 - m).sum::<i64>(), 12);
        for c in &sphere.charts {
            assert_eq!(c.triangles.len(), 4 * (c.vertices.len() - 1) / 3);
            assert_eq!(c.border.len(), 2 * (c.vertices.len() - 1) / 3);
        }
        // Every border vertex coincides with a border vertex of another chart.
        let mut by_key: HashMap<BorderKey, Vec<(usize, [f32; 3])>> = HashMap::new();
        for (i, c) in sphere.charts.iter().enumerate() {
            for &(v, key) in &c.border {
                by_key.entry(key).or_default().push((i, c.vertices[v]));
            }
        }
        for (key, owners) in &by_key {
            let expected = match key {
                BorderKey::Corner(_) => 3,
                BorderKey::Midpoint(..) => 2,
            };
            assert_eq!(owners.len(), expected, "{key:?}");
            let charts: std::collections::BTreeSet<usize> = owners.iter().map(|o| o.0).collect();
            assert_eq!(charts.len(), owners.len(), "{key:?} twice in one chart");
            for (_, p) in owners {
                let d = sub(*p, owners[0].1);
                assert!(dot(d, d) < 1e-12, "{key:?} not coincident");
            }
        }
        // Merged, the charts form a closed, consistently oriented surface
        // (no gap at all), all on the sphere, enclosing about its volume.
        let mesh = sphere.merged_mesh();
        let report = mesh.edge_report();
        assert!(mesh.is_closed(), "{report:?}");
        assert_eq!(report.misoriented_edges, 0);
        for p in &mesh.positions {
            assert!((dot(*p, *p).sqrt() - RADIUS).abs() < 1e-5);
        }
        let ball = 4.0 / 3.0 * std::f64::consts::PI * (RADIUS as f64).powi(3);
        let volume = mesh.signed_volume();
        assert!(volume > 0.9 * ball && volume < ball, "{volume} vs {ball}");
        // No triangle is degenerate or much larger than the rest.
        let areas: Vec<f32> = (0..mesh.triangle_count())
            .map(|t| mesh.triangle_area(t))
            .collect();
        let mean = areas.iter().sum::<f32>() / areas.len() as f32;
        assert!(areas.iter().all(|&a| a > 0.2 * mean && a < 3.0 * mean));
    }
}
