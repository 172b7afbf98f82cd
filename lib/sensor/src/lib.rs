//! The touch sensor of activetouch, everything that does not need a
//! renderer: pinhole cameras, the touch signal computed from a sensor's
//! depth image (assets/paper.md §3), the touch's ground-truth local points
//! (back-projection), and the micrometre depth code the dataset stores
//! (`datasets/FORMAT.md`, stage `grasps`). The dataset reader derives touch
//! images and points with it; `activetouch-rendering` renders the depth.

pub mod camera;
pub mod depth_code;
pub mod touch;

pub use camera::{Camera, DepthImage};
pub use depth_code::TouchDepth;
