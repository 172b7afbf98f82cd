//! The touch sensor's depth as the dataset stores it (format version 2,
//! `datasets/FORMAT.md`): whole micrometres along the camera's view axis in
//! 16 bits, 0 where the pixel is not in contact. The touch image and the
//! local points are functions of it and the sensor pose, so a reader
//! derives them; generation computes its outcome from the same code, so
//! what is stored is exactly what every derived value comes from.

use nalgebra::{Isometry3, Point3};

use crate::camera::{DepthImage, contact_points, contact_points_counted};
use crate::touch::{MAX_DEPTH, SENSING_CAMERA, in_contact, touch_image, touch_image_counted};

/// Metres per unit of the code: 1 µm (the rendered depth is f32, finer than
/// this; a 1 µm step moves a local point by at most 0.5 µm along its ray).
pub const DEPTH_UNIT_M: f32 = 1e-6;

/// The largest code of a contact pixel: the sensing depth (25 mm) less one
/// unit, since a pixel at the sensing depth is not in contact.
pub const MAX_CONTACT_CODE: u16 = 24_999;

/// One touch sensor's depth in micrometres (row-major, `width × height`; 0:
/// no contact).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TouchDepth {
    pub width: usize,
    pub height: usize,
    pub micrometres: Vec<u16>,
}

impl TouchDepth {
    /// The code of a rendered depth image (metres, 0 = background): a pixel
    /// in contact (0 < d < 25 mm) becomes round(d / 1 µm), kept within
    /// 1..=24,999 so that it stays in contact; every other pixel 0.
    pub fn encode(depth: &DepthImage) -> TouchDepth {
        let micrometres = depth
            .depth
            .iter()
            .map(|&d| {
                if in_contact(d, MAX_DEPTH) {
                    ((d / DEPTH_UNIT_M).round() as u32).clamp(1, MAX_CONTACT_CODE as u32) as u16
                } else {
                    0
                }
            })
            .collect();
        TouchDepth {
            width: depth.width,
            height: depth.height,
            micrometres,
        }
    }

    /// A sensor that touched nothing.
    pub fn no_contact(width: usize, height: usize) -> TouchDepth {
        TouchDepth {
            width,
            height,
            micrometres: vec![0; width * height],
        }
    }

    /// The depth in metres: `f32(code) × f32(1e-6)` (one f32 product, so any
    /// reader gets the same bits), 0 where the code is 0.
    pub fn depth(&self) -> DepthImage {
        DepthImage {
            width: self.width,
            height: self.height,
            depth: self
                .micrometres
                .iter()
                .map(|&v| v as f32 * DEPTH_UNIT_M)
                .collect(),
        }
    }

    /// Pixels in contact (the number of local points).
    pub fn contact_pixels(&self) -> usize {
        // (A sum of 0/1s rather than a filtered count: it vectorises.)
        self.micrometres
            .iter()
            .map(|&v| u32::from(is_contact_code(v)))
            .sum::<u32>() as usize
    }

    /// Whether any pixel is in contact (the finger's outcome is TOUCH).
    pub fn is_touch(&self) -> bool {
        self.micrometres.iter().any(|&v| is_contact_code(v))
    }

    /// The touch image (row-major RGB) of this depth (assets/paper.md §3).
    pub fn image(&self) -> Vec<u8> {
        let depth = self.depth();
        touch_image(&depth.depth, self.width, self.height, MAX_DEPTH)
    }

    /// The local points (object frame, metres) seen through `sensor_to_object`,
    /// in row-major pixel order.
    pub fn local_points(&self, sensor_to_object: &Isometry3<f32>) -> Vec<Point3<f32>> {
        contact_points(&SENSING_CAMERA, &self.depth(), sensor_to_object, MAX_DEPTH)
    }

    /// The contact pixels of each row, counted on the code
    /// ([`is_contact_code`]), the counts [`crate::touch::contact_row_counts`]
    /// gives on [`TouchDepth::depth`].
    pub fn contact_row_counts(&self) -> Vec<u32> {
        self.micrometres
            .chunks_exact(self.width)
            .map(|line| line.iter().map(|&v| u32::from(is_contact_code(v))).sum())
            .collect()
    }

    /// [`TouchDepth::image`] and [`TouchDepth::local_points`] (as `[x, y, z]`)
    /// together, from one conversion of the code to metres and one count of
    /// the contact pixels per row: what a reader of the dataset gets for a
    /// touch.
    pub fn image_and_points(&self, sensor_to_object: &Isometry3<f32>) -> (Vec<u8>, Vec<[f32; 3]>) {
        let depth = self.depth();
        let rows = self.contact_row_counts();
        let image = touch_image_counted(&depth.depth, self.width, self.height, MAX_DEPTH, &rows);
        let points = contact_points_counted(
            &SENSING_CAMERA,
            &depth,
            sensor_to_object,
            MAX_DEPTH,
            &rows,
            |p| [p.x, p.y, p.z],
        );
        (image, points)
    }
}

/// Whether a pixel of code `v` is in contact: exactly the codes
/// 1..=24,999 become metres in (0, 25 mm) (tested for every u16). Every
/// code [`TouchDepth::encode`] makes or a reader accepts is one of those
/// or 0.
fn is_contact_code(v: u16) -> bool {
    v.wrapping_sub(1) < MAX_CONTACT_CODE
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_code_keeps_the_contact_set_and_rounds_to_a_micrometre() {
        let depth = DepthImage {
            width: 3,
            height: 2,
            depth: vec![0.0, 0.012_345_6, 0.024_999_9, 0.025, 0.03, 1e-7],
        };
        let code = TouchDepth::encode(&depth);
        assert_eq!(code.micrometres, vec![0, 12_346, 24_999, 0, 0, 1]);
        let back = code.depth();
        for (k, (&d, &b)) in depth.depth.iter().zip(&back.depth).enumerate() {
            assert_eq!(
                in_contact(d, MAX_DEPTH),
                in_contact(b, MAX_DEPTH),
                "pixel {k}"
            );
            // Half a unit, except where the clamp to 1..=24,999 moved it.
            if in_contact(d, MAX_DEPTH) && (1e-6..0.024_999).contains(&d) {
                assert!((d - b).abs() <= 0.5e-6 + 1e-9, "pixel {k}: {d} vs {b}");
            }
        }
        assert_eq!(code.contact_pixels(), 3);
        assert!(code.is_touch());
        assert!(!TouchDepth::no_contact(3, 2).is_touch());
    }

    /// Counting contact on the code gives the counts on the metres, for
    /// every u16 (those beyond the sensing depth included), and the image
    /// and points from those counts are the ones from the metres.
    #[test]
    fn contact_counted_on_the_code_is_contact_in_metres() {
        let code = TouchDepth {
            width: 256,
            height: 256,
            micrometres: (0..=u16::MAX).collect(),
        };
        let metres = code.depth();
        assert_eq!(
            code.contact_row_counts(),
            crate::touch::contact_row_counts(&metres.depth, 256, MAX_DEPTH)
        );
        // A touch-sized code with a few rows out of contact.
        let (w, h) = (SENSING_CAMERA.width, SENSING_CAMERA.height);
        let touch = TouchDepth {
            width: w,
            height: h,
            micrometres: (0..w * h)
                .map(|k| {
                    let (r, c) = (k / w, k % w);
                    if r < 5 || (r == 60 && c > 90) {
                        0
                    } else {
                        (5_000 + 40 * r + 3 * c) as u16
                    }
                })
                .collect(),
        };
        let pose = Isometry3::translation(0.01, -0.02, 0.3);
        let (image, points) = touch.image_and_points(&pose);
        assert_eq!(image, touch.image());
        let expected: Vec<[f32; 3]> = touch
            .local_points(&pose)
            .iter()
            .map(|p| [p.x, p.y, p.z])
            .collect();
        assert_eq!(points, expected);
    }
}
