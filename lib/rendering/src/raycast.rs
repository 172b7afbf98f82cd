//! The CPU depth renderer: one ray per pixel through its centre, cast
//! against the mesh's BVH (parry). Both faces of a triangle are hit (no
//! culling), like the rasteriser it checks.

use activetouch_geometry::TriMesh;
use activetouch_geometry::math::{isometry_to_parry, to_parry, vector_to_parry};
use nalgebra::Isometry3;
use parry3d::query::{Ray, RayCast};
use parry3d::shape::TriMesh as ParryTriMesh;
use rayon::prelude::*;

use crate::camera::{Camera, DepthImage};

/// A mesh prepared for ray casting (its BVH built once).
pub struct RayCaster {
    shape: ParryTriMesh,
}

impl RayCaster {
    /// Builds the BVH. Panics on a mesh parry refuses (callers pass validated meshes).
    pub fn new(mesh: &TriMesh) -> Self {
        let shape = ParryTriMesh::new(
            mesh.positions.iter().map(|&p| to_parry(p)).collect(),
            mesh.triangles.clone(),
        )
        .expect("a validated mesh builds a parry trimesh");
        Self { shape }
    }

    /// The mesh's BVH (triangle indices at the leaves).
    pub fn bvh(&self) -> &parry3d::partitioning::Bvh {
        self.shape.bvh()
    }

    /// The depth image seen by `camera` at `pose` (camera → object frame).
    /// Hits nearer than `near` or beyond `far` count as background (0).
    pub fn depth(&self, camera: &Camera, pose: &Isometry3<f32>) -> DepthImage {
        // Cast in the camera frame against the mesh placed there.
        let mut depth = vec![0.0f32; camera.width * camera.height];
        let to_camera = isometry_to_parry(&pose.inverse());
        depth
            .par_chunks_mut(camera.width)
            .enumerate()
            .for_each(|(row, out)| {
                for (col, d) in out.iter_mut().enumerate() {
                    let dir = camera.pixel_direction(row, col);
                    // Ray in the camera frame, mesh placed by `to_camera`.
                    let ray = Ray::new(parry3d::math::Vector::ZERO, vector_to_parry(&dir));
                    if let Some(t) = self.shape.cast_ray(&to_camera, &ray, camera.far, false) {
                        // direction has z = −1: the parameter is the depth.
                        if t >= camera.near && t <= camera.far {
                            *d = t;
                        }
                    }
                }
            });
        DepthImage {
            width: camera.width,
            height: camera.height,
            depth,
        }
    }
}

impl RayCaster {
    /// The vision image by ray casting (the CPU fallback and the reference of
    /// the wgpu image): flat shading with the hit triangle's normal turned
    /// towards the camera.
    pub fn vision(
        &self,
        setup: &crate::vision::VisionSetup,
        color: [f32; 3],
    ) -> crate::vision::RgbImage {
        let camera = &setup.camera;
        let to_camera = isometry_to_parry(&setup.pose.inverse());
        let mut rgb = vec![0u8; camera.width * camera.height * 3];
        rgb.par_chunks_mut(camera.width * 3)
            .enumerate()
            .for_each(|(row, out)| {
                for col in 0..camera.width {
                    let dir = camera.pixel_direction(row, col);
                    let ray = Ray::new(parry3d::math::Vector::ZERO, vector_to_parry(&dir));
                    if let Some(hit) = self
                        .shape
                        .cast_ray_and_get_normal(&to_camera, &ray, camera.far, false)
                    {
                        if hit.time_of_impact < camera.near {
                            continue;
                        }
                        // Hit point and normal back in the object frame.
                        let p_cam = nalgebra::Point3::from(dir * hit.time_of_impact);
                        let p = setup.pose * p_cam;
                        let n_cam =
                            nalgebra::Vector3::new(hit.normal.x, hit.normal.y, hit.normal.z);
                        let mut n = setup.pose.rotation * n_cam;
                        if n.dot(&(setup.pose.translation.vector - p.coords)) < 0.0 {
                            n = -n;
                        }
                        let shade = setup.shade(&p, &n.normalize());
                        for k in 0..3 {
                            out[col * 3 + k] =
                                ((color[k] * shade).clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
                        }
                    }
                }
            });
        crate::vision::RgbImage {
            width: camera.width,
            height: camera.height,
            rgb,
        }
    }
}
