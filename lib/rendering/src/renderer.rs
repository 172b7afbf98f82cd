//! The depth renderer in use: wgpu when an adapter exists, else CPU ray
//! casting; one log line says which. And the touch readings of sensor poses.

use activetouch_geometry::TriMesh;
use nalgebra::{Isometry3, Point3};

use crate::camera::{Camera, DepthImage, contact_points};
use crate::gpu::GpuRenderer;
use crate::raycast::RayCaster;
use crate::touch::{MAX_DEPTH, SENSING_CAMERA, is_touch, touch_image};

/// Which depth renderer runs.
pub enum DepthRenderer {
    Gpu(GpuRenderer),
    RayCast,
}

impl DepthRenderer {
    /// wgpu if an adapter is found (unless `allow_gpu` is false), else ray
    /// casting. Prints one line saying which.
    pub fn new(allow_gpu: bool) -> Self {
        if allow_gpu {
            match GpuRenderer::new() {
                Ok(gpu) => {
                    eprintln!("renderer: wgpu on {}", gpu.adapter);
                    return DepthRenderer::Gpu(gpu);
                }
                Err(e) => eprintln!("renderer: CPU ray casting ({e})"),
            }
        } else {
            eprintln!("renderer: CPU ray casting (GPU not requested)");
        }
        DepthRenderer::RayCast
    }

    pub fn name(&self) -> &'static str {
        match self {
            DepthRenderer::Gpu(_) => "wgpu",
            DepthRenderer::RayCast => "ray casting",
        }
    }

    /// Depth images of `mesh` from every pose (camera → object frame).
    pub fn depths(
        &self,
        mesh: &TriMesh,
        camera: &Camera,
        poses: &[Isometry3<f32>],
    ) -> Vec<DepthImage> {
        match self {
            DepthRenderer::Gpu(gpu) => gpu.depths(mesh, camera, poses),
            DepthRenderer::RayCast => {
                let caster = RayCaster::new(mesh);
                poses.iter().map(|p| caster.depth(camera, p)).collect()
            }
        }
    }
}

/// One touch sensor's reading.
#[derive(Debug, Clone, PartialEq)]
pub struct TouchReading {
    /// 121 × 121 × 3 RGB, row-major (assets/paper.md §3).
    pub image: Vec<u8>,
    /// Ground-truth local surface points (object frame, metres).
    pub local_points: Vec<Point3<f32>>,
    /// At least one pixel in (0, max depth].
    pub touch: bool,
}

/// The touch readings of sensor cameras at `poses` (camera → object frame),
/// all rendered in one batch.
pub fn read_touches(
    renderer: &DepthRenderer,
    mesh: &TriMesh,
    poses: &[Isometry3<f32>],
) -> Vec<TouchReading> {
    let camera = SENSING_CAMERA;
    renderer
        .depths(mesh, &camera, poses)
        .iter()
        .zip(poses)
        .map(|(depth, pose)| TouchReading {
            image: touch_image(&depth.depth, depth.width, depth.height, MAX_DEPTH),
            local_points: contact_points(&camera, depth, pose, MAX_DEPTH),
            touch: is_touch(&depth.depth, MAX_DEPTH),
        })
        .collect()
}

impl DepthRenderer {
    /// The vision image of `mesh` in `color` (RGB in 0..1).
    pub fn vision(
        &self,
        mesh: &TriMesh,
        setup: &crate::vision::VisionSetup,
        color: [f32; 3],
    ) -> crate::vision::RgbImage {
        match self {
            DepthRenderer::Gpu(gpu) => gpu.vision(mesh, setup, color),
            DepthRenderer::RayCast => RayCaster::new(mesh).vision(setup, color),
        }
    }
}
