//! The sensors' renderers (the sensors themselves, cameras and the touch
//! signal, are `lib/sensor`'s, re-exported here): the CPU ray caster against
//! parry's BVH (`raycast`: the vision images, and the reference the others
//! are checked against), the CPU rasteriser of touch depths (`raster`), the
//! wgpu renderer (`gpu`: many depth views in one submission, and vision
//! images), the choice between them and the touch readings of sensor poses
//! (`renderer`), the vision camera, lights and object colours (`vision`),
//! and contact sheets of images as PNG (`sheet`).

pub mod gpu;
pub mod raster;
pub mod raycast;
pub mod renderer;
pub mod sheet;
pub mod vision;

pub use activetouch_sensor::{Camera, DepthImage, TouchDepth, camera, depth_code, touch};
