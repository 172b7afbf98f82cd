//! A small typed layer over `mcap::Writer`: channels of Foxglove messages,
//! zstd chunks, and files written to a temporary name, synced and renamed,
//! so a reader never sees a half-written file under the final name.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use foxglove::Encode;

/// Errors of MCAP files, naming the file.
#[derive(Debug, thiserror::Error)]
pub enum ShardError {
    #[error("{path}: {message}")]
    Io { path: PathBuf, message: String },
    #[error("{path}: MCAP: {message}")]
    Mcap { path: PathBuf, message: String },
}

/// An MCAP error naming its cause (the library's I/O variant says only
/// "I/O error"; a full disk is named as such).
fn mcap_error(path: &Path, e: mcap::McapError) -> ShardError {
    match e {
        mcap::McapError::Io(io) => ShardError::Io {
            path: path.to_path_buf(),
            message: crate::manifest::describe_io(&io),
        },
        other => ShardError::Mcap {
            path: path.to_path_buf(),
            message: other.to_string(),
        },
    }
}

/// An MCAP file being written.
pub struct McapFile {
    path: PathBuf,
    tmp: PathBuf,
    /// `None` once finished.
    writer: Option<mcap::Writer<BufWriter<File>>>,
    channels: BTreeMap<String, u16>,
    counts: BTreeMap<String, u64>,
    sequence: u32,
}

impl McapFile {
    /// Starts `path` (written as `path.tmp` until [`Self::finish`]) with
    /// mcap's default chunk size.
    pub fn create(path: &Path) -> Result<Self, ShardError> {
        Self::create_with_chunk_size(path, mcap::WriteOptions::DEFAULT_CHUNK_SIZE)
    }

    /// Starts `path` with chunks of about `chunk_size` bytes before
    /// compression: smaller chunks make random reads cheaper (a read
    /// decompresses at most one chunk). Compression is single-threaded zstd,
    /// so the bytes do not depend on the machine.
    pub fn create_with_chunk_size(path: &Path, chunk_size: u64) -> Result<Self, ShardError> {
        let tmp = path.with_extension("mcap.tmp");
        let io = |e: std::io::Error| ShardError::Io {
            path: tmp.clone(),
            message: crate::manifest::describe_io(&e),
        };
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let file = File::create(&tmp).map_err(io)?;
        let options = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_threads(0)
            .chunk_size(Some(chunk_size))
            .profile("activetouch");
        let writer = match mcap::Writer::with_options(BufWriter::new(file), options) {
            Ok(w) => w,
            Err(e) => {
                let _ = std::fs::remove_file(&tmp);
                return Err(mcap_error(&tmp, e));
            }
        };
        Ok(Self {
            path: path.to_path_buf(),
            tmp,
            writer: Some(writer),
            channels: BTreeMap::new(),
            counts: BTreeMap::new(),
            sequence: 0,
        })
    }

    fn mcap_error(&self, e: mcap::McapError) -> ShardError {
        mcap_error(&self.tmp, e)
    }

    /// The channel for messages of type `T` on `topic` (created on first use,
    /// its schema embedded in the file).
    fn channel<T: Encode>(&mut self, topic: &str) -> Result<u16, ShardError> {
        if let Some(&id) = self.channels.get(topic) {
            return Ok(id);
        }
        let schema = T::get_schema().expect("Foxglove messages have schemas");
        let schema_id = self
            .writer()
            .add_schema(&schema.name, &schema.encoding, &schema.data)
            .map_err(|e| self.mcap_error(e))?;
        let id = self
            .writer()
            .add_channel(
                schema_id,
                topic,
                &T::get_message_encoding(),
                &BTreeMap::new(),
            )
            .map_err(|e| self.mcap_error(e))?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    /// Writes `message` on `topic` at `log_time_ns`.
    pub fn write<T: Encode>(
        &mut self,
        topic: &str,
        log_time_ns: u64,
        message: &T,
    ) -> Result<(), ShardError> {
        let channel_id = self.channel::<T>(topic)?;
        let mut data = Vec::new();
        message.encode(&mut data).map_err(|e| ShardError::Mcap {
            path: self.tmp.clone(),
            message: format!("encoding a message for {topic}: {e}"),
        })?;
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        self.sequence += 1;
        *self.counts.entry(topic.to_string()).or_insert(0) += 1;
        self.writer()
            .write_to_known_channel(&header, &data)
            .map_err(|e| self.mcap_error(e))
    }

    fn writer(&mut self) -> &mut mcap::Writer<BufWriter<File>> {
        self.writer
            .as_mut()
            .expect("an unfinished file has its writer")
    }

    /// Messages written so far, per topic.
    pub fn counts(&self) -> &BTreeMap<String, u64> {
        &self.counts
    }

    /// Finishes the file (summary and index), syncs it and renames it to its
    /// final name. Returns that name.
    /// On any error the temporary file is removed (see `Drop`).
    pub fn finish(mut self) -> Result<PathBuf, ShardError> {
        self.writer().finish().map_err(|e| self.mcap_error(e))?;
        let io = |p: &Path, e: std::io::Error| ShardError::Io {
            path: p.to_path_buf(),
            message: crate::manifest::describe_io(&e),
        };
        let writer = self
            .writer
            .take()
            .expect("an unfinished file has its writer");
        let file = writer
            .into_inner()
            .into_inner()
            .map_err(|e| io(&self.tmp, e.into_error()))?;
        file.sync_all().map_err(|e| io(&self.tmp, e))?;
        std::fs::rename(&self.tmp, &self.path).map_err(|e| io(&self.path, e))?;
        Ok(self.path.clone())
    }
}

/// A file dropped before [`McapFile::finish`] succeeded (an error while
/// writing: a full disk, a bad message) leaves nothing behind: its
/// temporary file is removed, so a rerun starts clean.
impl Drop for McapFile {
    fn drop(&mut self) {
        if self.tmp.exists() {
            // Drop the writer first: it may still hold buffered bytes.
            self.writer.take();
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}
