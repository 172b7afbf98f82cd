//! MCAP files with Foxglove's protobuf schemas, so what activetouch writes
//! opens in Foxglove and in Python's `mcap` reader: the dataset format
//! (layout, manifest, our own messages), its writer and reader, and the
//! conversions to Foxglove's messages. `datasets/FORMAT.md` documents every
//! channel. It links no simulator and no learning framework: a reader of
//! the data needs neither.

pub mod dataset;
pub mod foxglove_convert;
pub mod layout;
pub mod manifest;
pub mod reader;
pub mod schema;
pub mod verify;
pub mod writer;

pub use dataset::{Dataset, DatasetError, ObjectRecord, TouchRecord, VisionRecord};
pub use layout::Stage;
pub use manifest::{Manifest, ShardEntry};
pub use reader::{ReadError, ShardReader};
pub use writer::{McapFile, ShardError};
