//! The touch model (assets/paper.md §4, appendix Table 5): the CNN that
//! places the touch chart's 5 × 5 grid of vertices
//! (`activetouch_geometry::chart`) in the sensor's frame (`model`);
//! batches of touch images and local points read from the grasps shards
//! on worker threads (`data`); its trainer and evaluation (`train`).

pub mod data;
pub mod model;
pub mod train;
