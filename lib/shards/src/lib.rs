//! MCAP files with Foxglove's protobuf schemas, so what activetouch writes
//! opens in Foxglove and in Python's `mcap` reader: the dataset format
//! (layout, manifest, our own messages), its writer and reader, the
//! conversions to Foxglove's messages, and the bookkeeping every stage that
//! writes shards shares (`shard_files`: the plan, worker selection,
//! resumable writes, the manifest merge; `progress`: its progress bars). `datasets/FORMAT.md` documents every
//! channel. It links no simulator and no learning framework: a reader of
//! the data needs neither.

pub mod dataset;
pub mod foxglove_convert;
pub mod layout;
pub mod manifest;
pub mod progress;
pub mod reader;
pub mod schema;
pub mod shard_files;
pub mod verify;
pub mod writer;

pub use activetouch_config::protocol::Split;
pub use dataset::{Dataset, DatasetError, ObjectRecord, TouchRecord, VisionRecord};
pub use layout::Stage;
pub use manifest::{Manifest, ShardEntry};
pub use reader::{ReadError, ShardReader};
pub use writer::{McapFile, ShardError};
