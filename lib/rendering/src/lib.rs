//! Rendering of activetouch: sensor and vision cameras, the touch signal
//! computed from a sensor's depth image (assets/paper.md §3), the touch's
//! ground-truth local points, and a CPU depth renderer by ray casting
//! against parry's BVH (the reference a GPU renderer is checked against,
//! and the fallback when no GPU adapter exists).

pub mod gpu;
pub mod raster;
pub mod raycast;
pub mod renderer;
pub mod sheet;
pub mod vision;

pub use activetouch_sensor::{Camera, DepthImage, TouchDepth, camera, depth_code, touch};
