//! Reading shards: one file memory-mapped, its MCAP summary and message
//! indexes loaded once into a (topic, log time) → message map, so a message
//! is found without scanning and decompresses at most one chunk. Shared
//! freely between threads (`&ShardReader` is `Sync`).
//!
//! The chunks themselves are read here rather than by the MCAP library:
//! every length in them is checked against the file before anything is
//! allocated, and their CRCs before any record is parsed, so a damaged
//! shard is an error naming it, never an aborted process.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use mcap::read::Summary;

thread_local! {
    /// One zstd decompression context per thread, reused by every chunk read
    /// (creating one per read was about 2% of a random touch read).
    static ZSTD: std::cell::RefCell<std::io::Result<zstd::bulk::Decompressor<'static>>> =
        std::cell::RefCell::new(zstd::bulk::Decompressor::new());
}

/// A shard (or a message in it) that cannot be read, with file and position.
#[derive(Debug, Clone, thiserror::Error)]
#[error("{path}: {problem}")]
pub struct ReadError {
    pub path: PathBuf,
    pub problem: String,
}

/// The most uncompressed bytes a chunk may declare (a shard's largest
/// message, a grasp's touch points, is a few MB; chunks close after
/// `chunk_bytes`).
pub const MAX_CHUNK_BYTES: u64 = 1 << 28;

/// Little-endian fields read from a byte slice, `None` past its end.
struct Cursor<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Cursor<'a> {
    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.bytes.len())?;
        let out = &self.bytes[self.at..end];
        self.at = end;
        Some(out)
    }
    /// `n` bytes, for a length read from the file (`None` past the end or
    /// beyond the address space).
    fn take_u64(&mut self, n: u64) -> Option<&'a [u8]> {
        self.take(usize::try_from(n).ok()?)
    }
    fn u8(&mut self) -> Option<u8> {
        self.take(1).map(|b| b[0])
    }
    fn u16(&mut self) -> Option<u16> {
        self.take(2)
            .map(|b| u16::from_le_bytes(b.try_into().expect("2 bytes")))
    }
    fn u32(&mut self) -> Option<u32> {
        self.take(4)
            .map(|b| u32::from_le_bytes(b.try_into().expect("4 bytes")))
    }
    fn u64(&mut self) -> Option<u64> {
        self.take(8)
            .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")))
    }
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

    /// An error naming this shard's file.
    pub(crate) fn fail(&self, problem: String) -> ReadError {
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

    /// The uncompressed records of a chunk, read with every length checked
    /// against the file: a damaged file could otherwise declare an
    /// uncompressed size or a record length of exabytes (a reader that
    /// allocates it up front aborts the process) or an extent outside the
    /// file. The chunk's CRC is checked when it has one, so damaged
    /// compressed bytes are found before any record is parsed.
    fn chunk_records(&self, chunk: &mcap::records::ChunkIndex) -> Result<Vec<u8>, ReadError> {
        let at = chunk.chunk_start_offset;
        let bad = |what: String| self.fail(format!("chunk at byte {at}: {what} (damaged file?)"));
        let end = at
            .checked_add(chunk.chunk_length)
            .filter(|&e| e <= self.map.len() as u64)
            .ok_or_else(|| {
                bad(format!(
                    "extent of {} bytes runs past the file's end",
                    chunk.chunk_length
                ))
            })? as usize;
        let mut cursor = Cursor {
            bytes: &self.map[..end],
            at: at as usize,
        };
        let short = |what: &str| bad(format!("ends inside its {what}"));
        let opcode = cursor.u8().ok_or_else(|| short("opcode"))?;
        if opcode != mcap::records::op::CHUNK {
            return Err(bad(format!(
                "record opcode {opcode:#04x} where the index has a chunk"
            )));
        }
        let length = cursor.u64().ok_or_else(|| short("length"))?;
        if cursor.at as u64 + length != end as u64 {
            return Err(bad(format!(
                "record length {length} disagrees with its index"
            )));
        }
        let (_start, _end) = (cursor.u64(), cursor.u64());
        let declared = cursor.u64().ok_or_else(|| short("header"))?;
        let crc = cursor.u32().ok_or_else(|| short("header"))?;
        let name_len = cursor.u32().ok_or_else(|| short("header"))? as usize;
        let compression = cursor
            .take(name_len)
            .ok_or_else(|| short("compression name"))?;
        let records_len = cursor.u64().ok_or_else(|| short("header"))?;
        let compressed = cursor.take_u64(records_len).ok_or_else(|| {
            bad(format!(
                "declares {records_len} bytes of records, past its end"
            ))
        })?;
        if declared != chunk.uncompressed_size {
            return Err(bad(format!(
                "declares {declared} uncompressed bytes, its index {}",
                chunk.uncompressed_size
            )));
        }
        if declared > MAX_CHUNK_BYTES {
            return Err(bad(format!(
                "declares {declared} uncompressed bytes, more than the {MAX_CHUNK_BYTES} any shard chunk holds"
            )));
        }
        let records = match compression {
            b"" => compressed.to_vec(),
            b"zstd" => ZSTD.with(|z| match &mut *z.borrow_mut() {
                Ok(z) => z
                    .decompress(compressed, declared as usize)
                    .map_err(|e| bad(format!("zstd: {e}"))),
                Err(e) => Err(bad(format!("zstd: no decompressor: {e}"))),
            })?,
            other => {
                return Err(bad(format!(
                    "compression {:?}: shards are written with zstd",
                    String::from_utf8_lossy(other)
                )));
            }
        };
        if records.len() as u64 != declared {
            return Err(bad(format!(
                "{} uncompressed bytes, it declares {declared}",
                records.len()
            )));
        }
        if crc != 0 && crc32fast::hash(&records) != crc {
            return Err(bad("CRC of the uncompressed records does not match".into()));
        }
        Ok(records)
    }

    /// The message records of a chunk's uncompressed `records` from byte
    /// `from` on (all of them, or the one at `from` when `one`).
    fn parse_messages(
        &self,
        records: &[u8],
        from: usize,
        one: bool,
        at: u64,
    ) -> Result<Vec<RawMessage>, ReadError> {
        let bad = |what: String| self.fail(format!("chunk at byte {at}: {what} (damaged file?)"));
        let mut cursor = Cursor {
            bytes: records,
            at: from,
        };
        let mut out = Vec::new();
        while cursor.at < records.len() {
            let record_at = cursor.at;
            let opcode = cursor
                .u8()
                .ok_or_else(|| bad("a record's opcode is cut".into()))?;
            let length = cursor
                .u64()
                .ok_or_else(|| bad("a record's length is cut".into()))?;
            let content = cursor.take_u64(length).ok_or_else(|| {
                bad(format!(
                    "a record of {length} bytes at offset {record_at} runs past the chunk"
                ))
            })?;
            if opcode != mcap::records::op::MESSAGE {
                if one {
                    return Err(bad(format!("no message at offset {record_at}")));
                }
                continue;
            }
            let mut m = Cursor {
                bytes: content,
                at: 0,
            };
            let (Some(channel), Some(_sequence), Some(log_time), Some(_publish)) =
                (m.u16(), m.u32(), m.u64(), m.u64())
            else {
                return Err(bad(format!(
                    "a message record of {length} bytes is too short"
                )));
            };
            let topic = self
                .summary
                .channels
                .get(&channel)
                .ok_or_else(|| {
                    bad(format!(
                        "a message names channel {channel}, which the file does not have"
                    ))
                })?
                .topic
                .clone();
            out.push(RawMessage {
                topic,
                log_time,
                data: content[m.at..].to_vec(),
            });
            if one {
                break;
            }
        }
        Ok(out)
    }

    /// The protobuf bytes of the message on `topic` at `log_time`, or
    /// `None` when the shard has none there.
    pub fn raw(&self, topic: &str, log_time: u64) -> Result<Option<Vec<u8>>, ReadError> {
        let Some(&(chunk, offset)) = self.index.get(&(topic.to_string(), log_time)) else {
            return Ok(None);
        };
        let chunk_index = &self.summary.chunk_indexes[chunk];
        let at = chunk_index.chunk_start_offset;
        let records = self.chunk_records(chunk_index)?;
        let from = usize::try_from(offset)
            .ok()
            .filter(|&o| o < records.len())
            .ok_or_else(|| {
                self.fail(format!(
                    "message {topic} at {log_time} ns: index offset {offset} is outside its chunk at byte {at} (damaged file?)"
                ))
            })?;
        let message = self
            .parse_messages(&records, from, true, at)?
            .pop()
            .filter(|m| m.topic == topic && m.log_time == log_time)
            .ok_or_else(|| {
                self.fail(format!(
                    "message {topic} at {log_time} ns: the index points at another record (chunk at byte {at}; damaged file?)"
                ))
            })?;
        Ok(Some(message.data))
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

    /// Every message in file order, one chunk decompressed at a time; a
    /// chunk that cannot be read ends the sequence with its error.
    pub fn messages(&self) -> impl Iterator<Item = Result<RawMessage, ReadError>> + '_ {
        self.chunk_order.iter().flat_map(move |&c| {
            let chunk = &self.summary.chunk_indexes[c];
            let parsed = self
                .chunk_records(chunk)
                .and_then(|r| self.parse_messages(&r, 0, false, chunk.chunk_start_offset));
            match parsed {
                Ok(messages) => messages.into_iter().map(Ok).collect::<Vec<_>>(),
                Err(e) => vec![Err(e)],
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
