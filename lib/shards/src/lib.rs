//! MCAP files with Foxglove's protobuf schemas, so what activetouch writes
//! opens in Foxglove and in Python's `mcap` reader. This first part holds
//! the conversions to Foxglove messages and the grasp viewer file; the
//! dataset shards build on the same writer.

pub mod foxglove_convert;
pub mod grasp_viewer;
pub mod writer;

pub use writer::{McapFile, ShardError};
