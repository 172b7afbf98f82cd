//! The chart-based reconstruction model (appendix C.2) and its trainer:
//! the chart sphere (`sphere`), the graph over vision charts and touch
//! slots (`graph`), the layers of Table 7 and the embeddings (`layers`),
//! the image CNN of Table 6 with perceptual pooling (`vision`), the four
//! settings (`setting`), the model in each of them (`model`), an optional touch locality that is not
//! the paper's (`locality`), an optional global code of all the touches,
//! not the paper's either (`touch_code`), batches from shards (`data`), training
//! and evaluation (`train`).

pub mod ablation;
pub mod baselines;
pub mod data;
pub mod graph;
mod host;
pub mod layers;
pub mod locality;
pub mod model;
pub mod setting;
pub mod sphere;
pub mod touch_code;
pub mod train;
pub mod vision;
