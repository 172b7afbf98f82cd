//! `manifest.json` and the per-shard sidecars it is merged from. Readable
//! without opening a shard: format version, recipe and hash, tool version,
//! seed, splits with object ids, and per shard its object range, message
//! counts, size and SHA-256.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::layout::{FORMAT_NAME, FORMAT_VERSION, OLDEST_READABLE_VERSION, Stage};

/// An object that could not be made.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct SkippedObject {
    pub id: u64,
    pub reason: String,
}

/// One shard of one stage (also the shard's sidecar file).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ShardEntry {
    pub stage: String,
    pub index: u64,
    /// Relative to the dataset folder.
    pub file: String,
    /// Objects `[first_object, end_object)`.
    pub first_object: u64,
    pub end_object: u64,
    /// Messages per topic.
    pub messages: BTreeMap<String, u64>,
    pub bytes: u64,
    pub sha256: String,
    /// The recipe the shard was made from.
    pub recipe_hash: String,
    /// The depth renderer that made its images (vision, grasps), e.g.
    /// "wgpu: llvmpipe (…)" or "cpu raster": images differ slightly between
    /// renderers.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub renderer: Option<String>,
    /// The model a stage's data came from (touch charts: the touch CNN's
    /// weights file and its SHA-256).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<String>,
    /// Objects of the range that could not be made (objects stage).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub skipped: Vec<SkippedObject>,
}

impl ShardEntry {
    pub fn message_total(&self) -> u64 {
        self.messages.values().sum()
    }
}

/// What a dataset is made from and how it is cut into shards: the same
/// in its plan (`plan.json`, written first) and its manifest (the same
/// keys, in the same place of each file).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct DatasetIdentity {
    pub recipe_name: String,
    pub recipe_hash: String,
    /// The recipe in canonical TOML (every default filled in).
    pub recipe: String,
    pub seed: u64,
    pub objects: u64,
    pub objects_per_shard: u64,
    pub num_shards: u64,
}

impl DatasetIdentity {
    /// The objects `[first, end)` of shard `index` (every stage's shard
    /// `index` covers the same ones).
    pub fn shard_range(&self, index: u64) -> (u64, u64) {
        crate::layout::shard_objects(index, self.objects_per_shard, self.objects)
    }
}

/// The whole dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Manifest {
    pub format: String,
    pub format_version: u32,
    /// activetouch's version that wrote it.
    pub tool_version: String,
    #[serde(flatten)]
    pub identity: DatasetIdentity,
    /// Split name → object ids (sorted), skipped objects left out.
    pub splits: BTreeMap<String, Vec<u64>>,
    pub skipped: Vec<SkippedObject>,
    /// Stage name → its shards in index order.
    pub stages: BTreeMap<String, Vec<ShardEntry>>,
}

/// A manifest, sidecar or shard that cannot be used, with the file named.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {problem}")]
pub struct ManifestError {
    pub path: PathBuf,
    pub problem: String,
}

fn err(path: &Path, problem: impl Into<String>) -> ManifestError {
    ManifestError {
        path: path.to_path_buf(),
        problem: problem.into(),
    }
}

impl Manifest {
    /// A manifest for the dataset's fixed facts; stages are filled by
    /// [`Manifest::add_shard`].
    pub fn new(
        format_version: u32,
        identity: DatasetIdentity,
        splits: BTreeMap<String, Vec<u64>>,
    ) -> Self {
        Manifest {
            format: FORMAT_NAME.into(),
            format_version,
            tool_version: env!("CARGO_PKG_VERSION").into(),
            identity,
            splits,
            skipped: Vec::new(),
            stages: BTreeMap::new(),
        }
    }

    /// Reads `DIR/manifest.json`, checking the format and version.
    pub fn load(dir: &Path) -> Result<Manifest, ManifestError> {
        let path = dir.join("manifest.json");
        let text = std::fs::read_to_string(&path).map_err(|e| {
            err(
                &path,
                format!("cannot read the manifest ({e}); run `gen-dataset manifest` after the shards are made"),
            )
        })?;
        let manifest: Manifest = serde_json::from_str(&text)
            .map_err(|e| err(&path, format!("not a valid manifest: {e}")))?;
        if manifest.format != FORMAT_NAME
            || !(OLDEST_READABLE_VERSION..=FORMAT_VERSION).contains(&manifest.format_version)
        {
            return Err(err(
                &path,
                format!(
                    "format {} version {}; this reader reads {FORMAT_NAME} versions {OLDEST_READABLE_VERSION} to {FORMAT_VERSION}",
                    manifest.format, manifest.format_version
                ),
            ));
        }
        Ok(manifest)
    }

    /// Writes `DIR/manifest.json` (temporary file, synced, renamed).
    pub fn save(&self, dir: &Path) -> Result<PathBuf, ManifestError> {
        let path = dir.join("manifest.json");
        let text = serde_json::to_string_pretty(self).expect("a manifest serialises");
        // A rerun that changes nothing writes nothing (so it also works on
        // a read-only or full disk).
        if std::fs::read(&path).is_ok_and(|old| old == text.as_bytes()) {
            return Ok(path);
        }
        write_atomically(&path, text.as_bytes())?;
        Ok(path)
    }

    /// Adds a shard's entry (replacing one with the same stage and index).
    pub fn add_shard(&mut self, entry: ShardEntry) {
        let shards = self.stages.entry(entry.stage.clone()).or_default();
        shards.retain(|s| s.index != entry.index);
        shards.push(entry);
        shards.sort_by_key(|s| s.index);
    }

    /// The entry of `stage`'s shard holding `object`.
    pub fn shard_of(&self, stage: Stage, object: u64) -> Option<&ShardEntry> {
        let shards = self.stages.get(stage.name())?;
        shards
            .get((object / self.identity.objects_per_shard.max(1)) as usize)
            .filter(|s| (s.first_object..s.end_object).contains(&object))
    }
}

/// An I/O error's text, naming a full disk as such (the plain message of
/// `ENOSPC` reaches users through layers that say only "I/O error").
pub fn describe_io(e: &std::io::Error) -> String {
    if e.kind() == std::io::ErrorKind::StorageFull || e.raw_os_error() == Some(28) {
        format!("the disk is full ({e}): free space and run again (nothing written before is lost)")
    } else {
        e.to_string()
    }
}

/// A temporary name beside `path`, unique to this process and call, so any
/// number of workers may write the same file at once (each renames its own
/// complete copy into place). Hidden (`.NAME.PID-N.tmp`); `gen-dataset
/// manifest` removes any left by a killed worker.
fn unique_tmp(path: &Path) -> PathBuf {
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    path.with_file_name(format!(".{name}.{}-{n}.tmp", std::process::id()))
}

/// Writes `bytes` to a fresh unique temporary file beside `path`, synced;
/// removed again on any error.
fn write_tmp(path: &Path, bytes: &[u8]) -> Result<PathBuf, ManifestError> {
    let io = |p: &Path, e: std::io::Error| err(p, describe_io(&e));
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    }
    let tmp = unique_tmp(path);
    let written = (|| {
        let mut file = std::fs::File::create(&tmp)?;
        std::io::Write::write_all(&mut file, bytes)?;
        file.sync_all()
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(io(&tmp, e));
    }
    Ok(tmp)
}

/// Writes `bytes` to `path` by a synced temporary file (unique to this
/// writer) and a rename: readers see the old file or the new one, never
/// part of either, whatever the number of writers.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), ManifestError> {
    let tmp = write_tmp(path, bytes)?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        err(path, describe_io(&e))
    })
}

/// Whether [`publish_once`] wrote the file or found it there.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Published {
    Written,
    AlreadyThere,
}

/// Creates `path` with `bytes` if it does not exist, atomically: of any
/// number of writers started at once exactly one creates it (a hard link of
/// its complete temporary copy, which fails if the name exists), and no
/// reader sees a partial file. The others get [`Published::AlreadyThere`]
/// and must compare what is there with what they meant to write.
pub fn publish_once(path: &Path, bytes: &[u8]) -> Result<Published, ManifestError> {
    if path.exists() {
        return Ok(Published::AlreadyThere);
    }
    let tmp = write_tmp(path, bytes)?;
    let linked = std::fs::hard_link(&tmp, path);
    let _ = std::fs::remove_file(&tmp);
    match linked {
        Ok(()) => Ok(Published::Written),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Ok(Published::AlreadyThere),
        // A file system without hard links: exclusive creation instead.
        Err(_) => {
            match std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(path)
            {
                Ok(mut file) => {
                    let written =
                        std::io::Write::write_all(&mut file, bytes).and_then(|()| file.sync_all());
                    if let Err(e) = written {
                        let _ = std::fs::remove_file(path);
                        return Err(err(path, describe_io(&e)));
                    }
                    Ok(Published::Written)
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    Ok(Published::AlreadyThere)
                }
                Err(e) => Err(err(path, describe_io(&e))),
            }
        }
    }
}

/// Removes temporary files that killed writers left in `dir` (the
/// `.NAME.PID-N.tmp` files of [`write_atomically`]). Only for a moment when
/// no writer runs, such as `gen-dataset manifest` after every worker.
pub fn remove_stale_tmp_files(dir: &Path) -> Result<usize, ManifestError> {
    let mut removed = 0;
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(0);
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let name = entry.file_name().to_string_lossy().into_owned();
        if path.is_dir() && !name.starts_with('.') {
            removed += remove_stale_tmp_files(&path)?;
        } else if name.starts_with('.') && name.ends_with(".tmp") && path.is_file() {
            std::fs::remove_file(&path).map_err(|e| err(&path, describe_io(&e)))?;
            removed += 1;
        }
    }
    Ok(removed)
}

/// Reads a shard's sidecar.
pub fn load_sidecar(path: &Path) -> Result<ShardEntry, ManifestError> {
    let text = std::fs::read_to_string(path).map_err(|e| err(path, e.to_string()))?;
    serde_json::from_str(&text).map_err(|e| err(path, format!("not a valid shard entry: {e}")))
}

/// SHA-256 (hex) and size of a file.
pub fn file_sha256(path: &Path) -> Result<(String, u64), ManifestError> {
    let mut file = std::fs::File::open(path).map_err(|e| err(path, e.to_string()))?;
    let mut hasher = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut bytes = 0u64;
    loop {
        let n = file.read(&mut buf).map_err(|e| err(path, e.to_string()))?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
        bytes += n as u64;
    }
    Ok((
        hasher
            .finalize()
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect(),
        bytes,
    ))
}
