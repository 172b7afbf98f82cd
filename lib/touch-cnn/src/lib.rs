//! The touch model (assets/paper.md §4.1, appendix Table 5): the touch
//! chart, a 5 × 5 grid of vertices that the CNN places in the sensor's frame
//! (`chart`), batches of touch images and local points read from the
//! grasps shards on worker threads (`data`), the CNN (`model`) and its
//! trainer and evaluation (`train`).

pub mod chart;
pub mod data;
pub mod model;
pub mod train;
