//! Convex hulls (computed by parry) and ray casts against them that report
//! the hull face hit and its outward normal, as grasp placement needs
//! (appendix A.1: the first hit of the line from the action point towards the
//! object centre, on the object's convex hull).

use nalgebra::{Point3, Unit, Vector3};
use parry3d::shape::ConvexPolyhedron;

use crate::error::{MeshError, MeshProblem, MeshSource};
use crate::math::to_parry;
use crate::mesh::TriMesh;
use crate::point::{Point, cross, dot, norm, normalize, sub};

/// The convex hull of a mesh as triangles and the plane of each triangle.
#[derive(Clone)]
pub struct ConvexHull {
    mesh: TriMesh,
    /// Per hull triangle: outward unit normal `n` and offset `d`, the inside
    /// being `n·x ≤ d` (object frame, metres).
    planes: Vec<(Point, f32)>,
    polyhedron: ConvexPolyhedron,
}

/// Where a ray enters a convex hull.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HullHit {
    /// Distance along the (unit) ray direction to the entry point (metres).
    pub distance: f32,
    /// The entry point (same frame as the hull).
    pub point: Point3<f32>,
    /// Outward unit normal of the hull face entered.
    pub normal: Unit<Vector3<f32>>,
    /// Index of that face among [`ConvexHull::mesh`]'s triangles.
    pub face: usize,
}

/// The outward plane (unit normal n, offset n·x) of every face of a
/// convex mesh, for [`ConvexHull::cast_ray`]. Each normal is oriented so
/// that the vertices' centroid lies inside, whatever the face's winding;
/// a face too thin to have a normal (a sliver among coplanar points: the
/// caps of cylinders, prisms and discs) bounds nothing the other faces do
/// not, and gets the plane every point satisfies (normal 0). A sliver's
/// NaN or flipped normal made every ray miss such hulls.
fn face_planes(mesh: &TriMesh) -> Vec<(Point, f32)> {
    let n = mesh.positions.len().max(1) as f32;
    let centroid = mesh.positions.iter().fold([0.0f32; 3], |c, p| {
        [c[0] + p[0] / n, c[1] + p[1] / n, c[2] + p[2] / n]
    });
    let scale = mesh
        .aabb()
        .map(|b| b.diagonal())
        .unwrap_or(1.0)
        .max(f32::MIN_POSITIVE);
    (0..mesh.triangle_count())
        .map(|t| {
            let [a, b, c] = mesh.triangle_corners(t);
            let cross_ab = cross(sub(b, a), sub(c, a));
            if norm(cross_ab) <= 1e-10 * scale * scale {
                // No plane: a plane that every point satisfies.
                return ([0.0, 0.0, 0.0], 0.0);
            }
            let mut normal = normalize(cross_ab);
            let mut offset = dot(normal, a);
            if dot(normal, centroid) > offset {
                normal = [-normal[0], -normal[1], -normal[2]];
                offset = -offset;
            }
            (normal, offset)
        })
        .collect()
}

impl ConvexHull {
    /// The convex hull of a mesh's vertices. Fails (naming `source`) when the
    /// points are degenerate (fewer than 4, or all coplanar).
    pub fn of_mesh(mesh: &TriMesh, source: &MeshSource) -> Result<Self, MeshError> {
        Self::of_points(&mesh.positions, source)
    }

    /// The convex hull of points.
    pub fn of_points(points: &[Point], source: &MeshSource) -> Result<Self, MeshError> {
        let fail = |why: String| {
            MeshError::new(
                source.clone(),
                MeshProblem::Parse(format!("convex hull: {why}")),
            )
        };
        let pts: Vec<_> = points.iter().map(|&p| to_parry(p)).collect();
        let (mut vertices, mut triangles) =
            parry3d::transformation::try_convex_hull(&pts).map_err(|e| fail(format!("{e:?}")))?;
        let mut polyhedron = ConvexPolyhedron::from_convex_mesh(vertices.clone(), &triangles);
        // parry's hull of many coplanar points (a cylinder's caps) can hold
        // sliver faces that `from_convex_mesh` refuses: then the hull of
        // the points snapped to a grid of 10 µm, 0.1 mm or 1 mm (well
        // below the objects' 0.32 m; a hull that builds as it is keeps its
        // exact vertices).
        for grid in [1e-5f32, 1e-4, 1e-3] {
            if polyhedron.is_some() {
                break;
            }
            let snapped: Vec<_> = {
                let mut seen = std::collections::BTreeSet::new();
                pts.iter()
                    .filter_map(|p| {
                        let key = [p.x, p.y, p.z].map(|c| (c / grid).round() as i64);
                        seen.insert(key).then(|| {
                            let [x, y, z] = key.map(|k| k as f32 * grid);
                            to_parry([x, y, z])
                        })
                    })
                    .collect()
            };
            if let Ok((v, t)) = parry3d::transformation::try_convex_hull(&snapped) {
                polyhedron = ConvexPolyhedron::from_convex_mesh(v.clone(), &t);
                (vertices, triangles) = (v, t);
            }
        }
        let polyhedron =
            polyhedron.ok_or_else(|| fail("the points are degenerate (flat or too few)".into()))?;
        let mesh = TriMesh::new(
            vertices.iter().map(|v| [v.x, v.y, v.z]).collect(),
            triangles,
        );
        let planes = face_planes(&mesh);
        Ok(Self {
            mesh,
            planes,
            polyhedron,
        })
    }

    /// The hull as a closed triangle mesh.
    pub fn mesh(&self) -> &TriMesh {
        &self.mesh
    }

    /// parry's shape of the hull, for collision and distance queries.
    pub fn polyhedron(&self) -> &ConvexPolyhedron {
        &self.polyhedron
    }

    /// First entry of the ray `origin + t·direction` (t ≥ 0) into the hull,
    /// with the entered face's outward normal (Cyrus–Beck clipping against
    /// the face planes). `None` when the ray misses, or starts inside the hull
    /// (there is no entry then).
    pub fn cast_ray(&self, origin: &Point3<f32>, direction: &Vector3<f32>) -> Option<HullHit> {
        let dir = direction.try_normalize(0.0)?;
        let o = [origin.x, origin.y, origin.z];
        let d = [dir.x, dir.y, dir.z];
        let mut t_enter = 0.0f32;
        let mut t_exit = f32::INFINITY;
        let mut enter_face = None;
        for (face, &(n, offset)) in self.planes.iter().enumerate() {
            let denom = dot(n, d);
            let dist = offset - dot(n, o); // ≥ 0 when the origin is inside this plane
            if denom.abs() < 1e-12 {
                if dist < 0.0 {
                    return None; // parallel and outside
                }
                continue;
            }
            let t = dist / denom;
            if denom < 0.0 {
                // entering this half-space
                if t > t_enter || enter_face.is_none() && t >= t_enter {
                    t_enter = t;
                    enter_face = Some(face);
                }
            } else if t < t_exit {
                t_exit = t;
            }
        }
        let face = enter_face?;
        if t_enter > t_exit || t_enter <= 0.0 {
            return None;
        }
        let (n, _) = self.planes[face];
        Some(HullHit {
            distance: t_enter,
            point: origin + dir * t_enter,
            normal: Unit::new_unchecked(Vector3::new(n[0], n[1], n[2])),
            face,
        })
    }
}
