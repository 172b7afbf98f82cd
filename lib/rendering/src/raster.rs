//! The CPU depth rasteriser of the touch sensors: the triangles near the
//! camera (a BVH query of the view frustum's box) projected and scanned
//! at the pixel centres, a covered pixel's depth where its ray meets the
//! triangle's plane (as a ray cast computes it), the nearest kept. The same
//! pixels as [`crate::raycast::RayCaster`] (one ray per pixel centre, both
//! faces, no culling) at a fraction of the time: a touch view sees a few
//! dozen triangles, and a ray caster walks the whole BVH for each of its
//! 14,641 rays. Triangles crossing the near plane are clipped to it.

use activetouch_geometry::TriMesh;
use activetouch_geometry::math::to_parry;
use nalgebra::{Isometry3, Point3, Vector3};
use parry3d::bounding_volume::Aabb;

use crate::camera::{Camera, DepthImage};
use crate::raycast::RayCaster;

/// A mesh prepared for rasterising (its BVH built once).
pub struct Rasteriser {
    /// parry's mesh, for its BVH (the frustum query).
    caster: RayCaster,
    positions: Vec<Point3<f32>>,
    triangles: Vec<[u32; 3]>,
}

impl Rasteriser {
    /// Builds the BVH. Panics on a mesh parry refuses (callers pass validated meshes).
    pub fn new(mesh: &TriMesh) -> Self {
        Self {
            caster: RayCaster::new(mesh),
            positions: mesh.positions.iter().map(|&p| Point3::from(p)).collect(),
            triangles: mesh.triangles.clone(),
        }
    }

    /// The depth image seen by `camera` at `pose` (camera → object frame):
    /// metres along the view axis, 0 where nothing within `near..=far` is hit.
    pub fn depth(&self, camera: &Camera, pose: &Isometry3<f32>) -> DepthImage {
        let (w, h) = (camera.width, camera.height);
        let t = camera.tan_half_fov();
        let aspect = w as f32 / h as f32;
        let (cx, cy) = ((w as f32 - 1.0) / 2.0, (h as f32 - 1.0) / 2.0);
        // The frustum's box in the object frame: the camera and the far
        // plane's corners.
        let (fx, fy) = (camera.far * t * aspect, camera.far * t);
        let corners = [
            Point3::origin(),
            Point3::new(fx, fy, -camera.far),
            Point3::new(-fx, fy, -camera.far),
            Point3::new(fx, -fy, -camera.far),
            Point3::new(-fx, -fy, -camera.far),
        ]
        .map(|p| pose * p);
        let mut lo = corners[0];
        let mut hi = corners[0];
        for p in &corners[1..] {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let aabb = Aabb::new(to_parry(lo.into()), to_parry(hi.into()));
        let to_camera = pose.inverse();
        let mut depth = vec![0.0f32; w * h];
        // Pixel (row, col) looks along ((col − cx)/cx·t·aspect, −(row − cy)/cy·t, −1):
        // a camera-frame point (x, y, z) at depth d = −z falls at
        // col = cx + x/d·cx/(t·aspect), row = cy − y/d·cy/t.
        let (sx, sy) = (cx / (t * aspect), cy / t);
        let view = View {
            width: w,
            height: h,
            cx,
            cy,
            sx,
            sy,
            near: camera.near,
            far: camera.far,
            // The pixel rays' x (by column) and y (by row); z = −1.
            ray_x: (0..w).map(|c| camera.pixel_direction(0, c).x).collect(),
            ray_y: (0..h).map(|r| camera.pixel_direction(r, 0).y).collect(),
        };
        for index in self.caster.bvh().intersect_aabb(&aabb) {
            let tri = self.triangles[index as usize];
            let v = tri.map(|i| to_camera * self.positions[i as usize]);
            let d = v.map(|p| -p.z);
            if d.iter().all(|&d| d < camera.near) || d.iter().all(|&d| d > camera.far) {
                continue;
            }
            // The triangle's plane n·p = n·v0 gives each pixel ray's depth
            // (as a ray cast computes it), clipped or not.
            let normal = (v[1] - v[0]).cross(&(v[2] - v[0]));
            let plane = (normal, normal.dot(&v[0].coords));
            if d.iter().all(|&d| d >= camera.near) {
                view.draw(&v, plane, &mut depth);
                continue;
            }
            // Crosses the near plane: clip it to the part in front
            // (Sutherland–Hodgman, a triangle or a quadrilateral), drawn as a fan.
            let mut kept: Vec<Point3<f32>> = Vec::with_capacity(4);
            for k in 0..3 {
                let (a, b) = (v[k], v[(k + 1) % 3]);
                let (da, db) = (d[k], d[(k + 1) % 3]);
                if da >= camera.near {
                    kept.push(a);
                }
                if (da >= camera.near) != (db >= camera.near) {
                    let t = (camera.near - da) / (db - da);
                    kept.push(a + (b - a) * t);
                }
            }
            for k in 1..kept.len().saturating_sub(1) {
                view.draw(&[kept[0], kept[k], kept[k + 1]], plane, &mut depth);
            }
        }
        DepthImage {
            width: w,
            height: h,
            depth,
        }
    }
}

/// A camera's projection onto its pixel centres.
struct View {
    width: usize,
    height: usize,
    cx: f32,
    cy: f32,
    sx: f32,
    sy: f32,
    near: f32,
    far: f32,
    ray_x: Vec<f32>,
    ray_y: Vec<f32>,
}

impl View {
    /// Draws the camera-frame triangle `v` (every vertex at depth ≥ near)
    /// into `depth`, keeping the nearest hit within near..=far per pixel;
    /// a covered pixel's depth is where its ray meets `plane` (n, n·p).
    fn draw(&self, v: &[Point3<f32>; 3], plane: (Vector3<f32>, f32), depth: &mut [f32]) {
        let d = v.map(|p| -p.z);
        let u = [0, 1, 2].map(|k| self.cx + v[k].x / d[k] * self.sx);
        let r = [0, 1, 2].map(|k| self.cy - v[k].y / d[k] * self.sy);
        let area = (u[1] - u[0]) * (r[2] - r[0]) - (u[2] - u[0]) * (r[1] - r[0]);
        if area.abs() < 1e-12 {
            return; // seen edge-on: covers no pixel centre
        }
        let min = |x: [f32; 3]| x.iter().copied().fold(f32::INFINITY, f32::min);
        let max = |x: [f32; 3]| x.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let (min_col, max_col) = (min(u).ceil().max(0.0), max(u).floor());
        let (min_row, max_row) = (min(r).ceil().max(0.0), max(r).floor());
        if max_col < min_col || max_row < min_row {
            return;
        }
        let (c0, c1) = (min_col as usize, (max_col as usize).min(self.width - 1));
        let (r0, r1) = (min_row as usize, (max_row as usize).min(self.height - 1));
        if c0 > c1 || r0 > r1 {
            return;
        }
        let (n, offset) = plane;
        for row in r0..=r1 {
            let pr = row as f32;
            for col in c0..=c1 {
                let pc = col as f32;
                // Barycentric weights by edge functions, over the area.
                let b0 = ((u[1] - pc) * (r[2] - pr) - (u[2] - pc) * (r[1] - pr)) / area;
                let b1 = ((u[2] - pc) * (r[0] - pr) - (u[0] - pc) * (r[2] - pr)) / area;
                let b2 = 1.0 - b0 - b1;
                if b0 < 0.0 || b1 < 0.0 || b2 < 0.0 {
                    continue;
                }
                // The ray (x, y, −1)·z meets the plane at z = n·p / n·ray.
                let facing = n.x * self.ray_x[col] + n.y * self.ray_y[row] - n.z;
                if facing == 0.0 {
                    continue;
                }
                let z = offset / facing;
                let out = &mut depth[row * self.width + col];
                if z >= self.near && z <= self.far && (*out == 0.0 || z < *out) {
                    *out = z;
                }
            }
        }
    }
}
