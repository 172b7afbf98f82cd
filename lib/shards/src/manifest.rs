//! `manifest.json` and the per-shard sidecars it is merged from. Readable
//! without opening a shard: format version, recipe and hash, tool version,
//! seed, splits with object ids, and per shard its object range, message
//! counts, size and SHA-256.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::layout::{FORMAT_NAME, FORMAT_VERSION, Stage};

/// An object that could not be made.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SkippedObject {
    pub id: u64,
    pub reason: String,
}

/// One shard of one stage (also the shard's sidecar file).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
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
    /// "wgpu: llvmpipe (…)" or "ray casting": images differ slightly between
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

/// The whole dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub format: String,
    pub format_version: u32,
    /// activetouch's version that wrote it.
    pub tool_version: String,
    pub recipe_name: String,
    pub recipe_hash: String,
    /// The recipe in canonical TOML (every default filled in).
    pub recipe: String,
    pub seed: u64,
    pub objects: u64,
    pub objects_per_shard: u64,
    pub num_shards: u64,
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
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        recipe_name: &str,
        recipe_hash: &str,
        recipe: &str,
        seed: u64,
        objects: u64,
        objects_per_shard: u64,
        splits: BTreeMap<String, Vec<u64>>,
    ) -> Self {
        Manifest {
            format: FORMAT_NAME.into(),
            format_version: FORMAT_VERSION,
            tool_version: env!("CARGO_PKG_VERSION").into(),
            recipe_name: recipe_name.into(),
            recipe_hash: recipe_hash.into(),
            recipe: recipe.into(),
            seed,
            objects,
            objects_per_shard,
            num_shards: crate::layout::shard_count(objects, objects_per_shard),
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
        if manifest.format != FORMAT_NAME || manifest.format_version != FORMAT_VERSION {
            return Err(err(
                &path,
                format!(
                    "format {} version {}; this reader reads {FORMAT_NAME} version {FORMAT_VERSION}",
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
            .get((object / self.objects_per_shard.max(1)) as usize)
            .filter(|s| (s.first_object..s.end_object).contains(&object))
    }
}

/// Writes `bytes` to `path` by a synced temporary file and a rename.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), ManifestError> {
    let tmp = path.with_extension("json.tmp");
    let io = |p: &Path, e: std::io::Error| err(p, e.to_string());
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    }
    let mut file = std::fs::File::create(&tmp).map_err(|e| io(&tmp, e))?;
    std::io::Write::write_all(&mut file, bytes).map_err(|e| io(&tmp, e))?;
    file.sync_all().map_err(|e| io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| io(path, e))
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
