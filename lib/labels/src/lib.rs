//! The stages of `gen-dataset` that run a trained model over the base
//! stages' shards, each writing shards of its own with the same bookkeeping
//! (`activetouch_dataset::stages::shard_files`):
//!
//! - [`touch_charts`]: the touch CNN's predicted chart of every touch;
//! - [`oracle`]: the greedy oracle's labels (the best next action at each
//!   step, by the reconstruction model's Chamfer distance).
//!
//! They live above the models so that the data side (`activetouch-dataset`,
//! `activetouch-shards`) compiles no deep-learning framework.

pub mod oracle;
pub mod touch_charts;
