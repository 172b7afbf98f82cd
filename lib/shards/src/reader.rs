//! Reading shards: one file memory-mapped, its MCAP summary and message
//! indexes loaded once into a (topic, log time) → message map, so a message
//! is found without scanning and decompresses at most one chunk. Shared
//! freely between threads (`&ShardReader` is `Sync`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use mcap::read::Summary;

/// A shard (or a message in it) that cannot be read, with file and position.
#[derive(Debug, Clone, thiserror::Error)]
#[error("{path}: {problem}")]
pub struct ReadError {
    pub path: PathBuf,
    pub problem: String,
}

/// One message: topic, log time (ns) and protobuf bytes.
#[derive(Debug, Clone)]
pub struct RawMessage {
    pub topic: String,
    pub log_time: u64,
    pub data: Vec<u8>,
}

/// An open shard.
pub struct ShardReader {
    path: PathBuf,
    map: memmap2::Mmap,
    summary: Summary,
    /// (topic, log time) → (chunk, offset in the chunk's records).
    index: HashMap<(String, u64), (usize, u64)>,
    /// Chunks in file order.
    chunk_order: Vec<usize>,
}

impl ShardReader {
    /// Opens and indexes `path`. A truncated or unfinished file (no summary)
    /// or an index that points outside the file is an error naming it.
    pub fn open(path: &Path) -> Result<ShardReader, ReadError> {
        let fail = |problem: String| ReadError {
            path: path.to_path_buf(),
            problem,
        };
        let file = std::fs::File::open(path).map_err(|e| fail(format!("cannot open: {e}")))?;
        // SAFETY: shards are written once (temporary name, then renamed) and
        // never modified in place; a concurrent truncation is outside the
        // format's contract.
        let map =
            unsafe { memmap2::Mmap::map(&file) }.map_err(|e| fail(format!("cannot map: {e}")))?;
        let summary = Summary::read(&map)
            .map_err(|e| {
                fail(format!(
                    "not a complete MCAP file ({e}); truncated or unfinished?"
                ))
            })?
            .ok_or_else(|| {
                fail("MCAP file without a summary section (unfinished write?)".into())
            })?;
        let mut index = HashMap::new();
        let mut chunk_order: Vec<usize> = (0..summary.chunk_indexes.len()).collect();
        chunk_order.sort_by_key(|&c| summary.chunk_indexes[c].chunk_start_offset);
        for (c, chunk) in summary.chunk_indexes.iter().enumerate() {
            // A chunk may hold only schema and channel records.
            if chunk.message_index_offsets.is_empty() {
                continue;
            }
            let entries = summary.read_message_indexes(&map, chunk).map_err(|e| {
                fail(format!(
                    "chunk at byte {}: bad message index ({e})",
                    chunk.chunk_start_offset
                ))
            })?;
            for (channel, records) in entries {
                for r in records {
                    let key = (channel.topic.clone(), r.log_time);
                    if index.insert(key, (c, r.offset)).is_some() {
                        return Err(fail(format!(
                            "two messages on {} at log time {} ns",
                            channel.topic, r.log_time
                        )));
                    }
                }
            }
        }
        Ok(ShardReader {
            path: path.to_path_buf(),
            map,
            summary,
            index,
            chunk_order,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn fail(&self, problem: String) -> ReadError {
        ReadError {
            path: self.path.clone(),
            problem,
        }
    }

    /// Messages per topic, from the file's statistics.
    pub fn topic_counts(&self) -> HashMap<String, u64> {
        let mut counts = HashMap::new();
        for ((topic, _), _) in self.index.iter() {
            *counts.entry(topic.clone()).or_insert(0) += 1;
        }
        counts
    }

    /// The protobuf bytes of the message on `topic` at `log_time`, or
    /// `None` when the shard has none there.
    pub fn raw(&self, topic: &str, log_time: u64) -> Result<Option<Vec<u8>>, ReadError> {
        let Some(&(chunk, offset)) = self.index.get(&(topic.to_string(), log_time)) else {
            return Ok(None);
        };
        let chunk_index = &self.summary.chunk_indexes[chunk];
        let entry = mcap::records::MessageIndexEntry { log_time, offset };
        let message = self
            .summary
            .seek_message(&self.map, chunk_index, &entry)
            .map_err(|e| {
                self.fail(format!(
                    "message {topic} at {log_time} ns (chunk at byte {}): {e}",
                    chunk_index.chunk_start_offset
                ))
            })?;
        Ok(Some(message.data.into_owned()))
    }

    /// The message on `topic` at `log_time`, decoded; a missing or
    /// undecodable message is an error naming the shard, topic and time.
    pub fn decode<T: prost::Message + Default>(
        &self,
        topic: &str,
        log_time: u64,
    ) -> Result<T, ReadError> {
        let bytes = self
            .raw(topic, log_time)?
            .ok_or_else(|| self.fail(format!("no message on {topic} at {log_time} ns")))?;
        T::decode(bytes.as_slice()).map_err(|e| {
            self.fail(format!(
                "message {topic} at {log_time} ns does not decode: {e}"
            ))
        })
    }

    /// Every message in file order, one chunk decompressed at a time.
    pub fn messages(&self) -> impl Iterator<Item = Result<RawMessage, ReadError>> + '_ {
        self.chunk_order.iter().flat_map(move |&c| {
            let chunk = &self.summary.chunk_indexes[c];
            let at = chunk.chunk_start_offset;
            match self.summary.stream_chunk(&self.map, chunk) {
                Ok(stream) => Box::new(stream.map(move |m| {
                    m.map(|m| RawMessage {
                        topic: m.channel.topic.clone(),
                        log_time: m.log_time,
                        data: m.data.into_owned(),
                    })
                    .map_err(|e| self.fail(format!("chunk at byte {at}: {e}")))
                }))
                    as Box<dyn Iterator<Item = Result<RawMessage, ReadError>>>,
                Err(e) => Box::new(std::iter::once(Err(
                    self.fail(format!("chunk at byte {at}: {e}"))
                ))),
            }
        })
    }

    /// The schema name of `topic`'s channel.
    pub fn schema_name(&self, topic: &str) -> Option<String> {
        self.summary
            .channels
            .values()
            .find(|c| c.topic == topic)
            .and_then(|c| c.schema.as_ref().map(|s| s.name.clone()))
    }
}
