//! Vision images (appendix A.2, assets/paper.md §6): 256 × 256 RGB of the object
//! alone, 60° vertical field of view, the camera 0.42 m from the object's
//! centre at 45° elevation looking at it, ambient 0.3 plus 4 point lights of
//! intensity 1 at fixed positions (see [`VisionSetup::shade`]), flat shading in the object's
//! colour, black background. The camera's intrinsics and pose are data
//! ([`VisionSetup`]) because the reconstruction model projects with them.

use nalgebra::{Isometry3, Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::camera::Camera;

/// The vision camera and lights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VisionSetup {
    pub camera: Camera,
    /// Camera frame → object frame (OpenGL convention: looks along −z).
    pub pose: Isometry3<f32>,
    /// Ambient term.
    pub ambient: f32,
    /// Point lights: position (object frame, metres) and intensity.
    pub lights: [([f32; 3], f32); 4],
}

/// Distance of the vision camera from the object centre (metres).
pub const CAMERA_DISTANCE: f32 = 0.42;
/// Elevation of the vision camera above the object's xy plane (degrees).
pub const CAMERA_ELEVATION_DEGREES: f32 = 45.0;

impl Default for VisionSetup {
    fn default() -> Self {
        let e = CAMERA_ELEVATION_DEGREES.to_radians();
        // Azimuth 0: the camera is above +x, looking at the centre, +z up.
        let eye = Point3::new(CAMERA_DISTANCE * e.cos(), 0.0, CAMERA_DISTANCE * e.sin());
        let pose = Isometry3::face_towards(
            &eye,
            &Point3::new(2.0 * eye.x, 0.0, 2.0 * eye.z),
            &Vector3::z(),
        );
        Self {
            camera: Camera::VISION,
            pose,
            ambient: 0.3,
            // Four lights around the object, above it, 0.6 m out.
            lights: [
                ([0.6, 0.6, 0.6], 1.0),
                ([-0.6, 0.6, 0.6], 1.0),
                ([0.6, -0.6, 0.6], 1.0),
                ([-0.6, -0.6, 0.6], 1.0),
            ],
        }
    }
}

impl VisionSetup {
    /// The vision camera's direction and lights, pulled back to 0.7 m so
    /// that a whole object (longest side up to 0.5 m) is in the frame: the
    /// view of every figure of shapes.
    pub fn whole_object() -> VisionSetup {
        let mut setup = VisionSetup::default();
        setup.pose.translation.vector *= 0.7 / CAMERA_DISTANCE;
        setup
    }

    /// Shade of a surface point with unit normal `n` (object frame), before
    /// multiplying by the colour: ambient + (1 − ambient) × the
    /// intensity-weighted mean of the lights' Lambert terms, so four lights
    /// of intensity 1 do not saturate the image.
    pub fn shade(&self, p: &Point3<f32>, n: &Vector3<f32>) -> f32 {
        let total: f32 = self.lights.iter().map(|(_, i)| i).sum();
        let lambert: f32 = self
            .lights
            .iter()
            .map(|(pos, intensity)| {
                let l = (Point3::from(*pos) - p).normalize();
                intensity * n.dot(&l).max(0.0)
            })
            .sum();
        self.ambient + (1.0 - self.ambient) * lambert / total.max(1e-6)
    }
}

/// An RGB image, row-major, 3 bytes per pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbImage {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
}

impl RgbImage {
    pub fn pixel(&self, row: usize, col: usize) -> [u8; 3] {
        let i = (row * self.width + col) * 3;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    /// Whether the pixel shows the object (anything but the black background).
    pub fn is_object(&self, row: usize, col: usize) -> bool {
        self.pixel(row, col) != [0, 0, 0]
    }
}

/// The random colour of object `id` (appendix A.2), drawn from the recipe
/// seed: a saturated hue, never too dark.
pub fn object_color(seed: u64, id: u64) -> [f32; 3] {
    use activetouch_geometry::rng::{derive_seed_path, rng};
    use rand::RngExt;
    let mut r = rng(derive_seed_path(
        seed,
        &[activetouch_geometry::rng::streams::COLOR, id],
    ));
    let hue: f32 = r.random_range(0.0..6.0);
    let (s, v) = (r.random_range(0.5..0.9f32), r.random_range(0.7..1.0f32));
    let c = v * s;
    let x = c * (1.0 - (hue % 2.0 - 1.0).abs());
    let (a, b, d) = match hue as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [a + m, b + m, d + m]
}
