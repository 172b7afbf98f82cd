//! Learning on burn: one tensor API whatever the device (`device`), batches
//! read from shards on worker threads (`data`), the differentiable Chamfer
//! loss (`chamfer`), run folders with metrics, checkpoints and curves
//! (`run`, `plot`), and the models: the touch chart (`chart`) and the touch
//! CNN with its trainer (`touch_cnn`, `touch_train`).

pub mod autoencoder;
pub mod chamfer;
pub mod chart;
pub mod conv;
pub mod data;
pub mod device;
pub mod mlp;
pub mod plot;
pub mod recon;
pub mod run;
pub mod touch_cnn;
pub mod touch_train;

pub use burn;
