//! The depth renderer in use: wgpu when an adapter exists, else the CPU
//! (touch depths rasterised, `raster.rs`; vision images ray cast); one log
//! line says which. And the touch readings of sensor poses.

use activetouch_geometry::TriMesh;
use nalgebra::{Isometry3, Point3};

use crate::camera::{Camera, DepthImage};
use crate::gpu::GpuRenderer;
use crate::raster::Rasteriser;
use crate::raycast::RayCaster;
use crate::touch::SENSING_CAMERA;
use crate::vision::{RgbImage, VisionSetup};
use activetouch_sensor::TouchDepth;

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
                Err(e) => eprintln!("renderer: CPU rasteriser ({e})"),
            }
        } else {
            eprintln!("renderer: CPU rasteriser (GPU not requested)");
        }
        DepthRenderer::RayCast
    }

    pub fn name(&self) -> &'static str {
        match self {
            DepthRenderer::Gpu(_) => "wgpu",
            DepthRenderer::RayCast => "cpu raster",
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
                let raster = Rasteriser::new(mesh);
                poses.iter().map(|p| raster.depth(camera, p)).collect()
            }
        }
    }
}

/// One touch sensor's reading: its depth as the dataset stores it and its
/// pose; the touch image and the local points are derived from the two
/// (`activetouch_sensor::depth_code`), as a dataset reader derives them.
#[derive(Debug, Clone, PartialEq)]
pub struct TouchReading {
    /// The depth code (micrometres along the view axis; 0: no contact).
    pub depth: TouchDepth,
    /// Sensor camera frame → object frame.
    pub sensor_to_object: Isometry3<f32>,
}

impl TouchReading {
    /// A sensor at `sensor_to_object` that saw nothing.
    pub fn no_contact(sensor_to_object: Isometry3<f32>) -> TouchReading {
        TouchReading {
            depth: TouchDepth::no_contact(SENSING_CAMERA.width, SENSING_CAMERA.height),
            sensor_to_object,
        }
    }

    /// At least one pixel in contact (0 < d < the sensing depth).
    pub fn touch(&self) -> bool {
        self.depth.is_touch()
    }

    /// 121 × 121 × 3 RGB, row-major (assets/paper.md §3).
    pub fn image(&self) -> Vec<u8> {
        self.depth.image()
    }

    /// Ground-truth local surface points (object frame, metres).
    pub fn local_points(&self) -> Vec<Point3<f32>> {
        self.depth.local_points(&self.sensor_to_object)
    }
}

/// The touch readings of sensor cameras at `poses` (camera → object frame),
/// all rendered in one batch.
pub fn read_touches(
    renderer: &DepthRenderer,
    mesh: &TriMesh,
    poses: &[Isometry3<f32>],
) -> Vec<TouchReading> {
    renderer
        .depths(mesh, &SENSING_CAMERA, poses)
        .iter()
        .zip(poses)
        .map(|(depth, pose)| TouchReading {
            depth: TouchDepth::encode(depth),
            sensor_to_object: *pose,
        })
        .collect()
}

impl DepthRenderer {
    /// The vision image of `mesh` in `color` (RGB in 0..1).
    pub fn vision(&self, mesh: &TriMesh, setup: &VisionSetup, color: [f32; 3]) -> RgbImage {
        match self {
            DepthRenderer::Gpu(gpu) => gpu.vision(mesh, setup, color),
            DepthRenderer::RayCast => RayCaster::new(mesh).vision(setup, color),
        }
    }
}
