//! Files that survive a kill or a power cut: every file a run folder
//! counts on is written beside itself, flushed to the disk (`fsync`), and
//! only then renamed over the old one, and the folder is flushed after the
//! rename. A kill at any instant leaves the old file or the new one,
//! never half of either.

use anyhow::{Context, Result};
use std::io::Write;
use std::path::{Path, PathBuf};

/// The temporary name `path` is written under before its rename:
/// `best.safetensors` → `best.tmp.safetensors` (the extension kept, for
/// writers that choose the format by it).
pub fn temporary_path(path: &Path) -> PathBuf {
    let stem = path.file_stem().unwrap_or_default().to_os_string();
    let mut name = stem;
    name.push(".tmp");
    if let Some(ext) = path.extension() {
        name.push(".");
        name.push(ext);
    }
    path.with_file_name(name)
}

/// Whether `path` is a temporary of a write that never finished: ours
/// ([`temporary_path`]: `NAME.tmp.EXT`, `NAME.tmp`) or burn's
/// (`NAME.PID-N.tmp`).
pub fn is_temporary(path: &Path) -> bool {
    let name = path.file_name().unwrap_or_default().to_string_lossy();
    name.ends_with(".tmp") || name.contains(".tmp.")
}

/// Flushes the file at `path` to the disk.
pub fn sync_file(path: &Path) -> Result<()> {
    std::fs::File::open(path)
        .and_then(|f| f.sync_all())
        .with_context(|| format!("cannot flush {} to the disk", path.display()))
}

/// Flushes the folder `dir` (its entries: a rename or a new file in it) to
/// the disk. Systems that cannot open a folder (Windows) skip it.
pub fn sync_dir(dir: &Path) -> Result<()> {
    #[cfg(unix)]
    {
        let dir = if dir.as_os_str().is_empty() {
            Path::new(".")
        } else {
            dir
        };
        std::fs::File::open(dir)
            .and_then(|f| f.sync_all())
            .with_context(|| format!("cannot flush the folder {} to the disk", dir.display()))?;
    }
    #[cfg(not(unix))]
    let _ = dir;
    Ok(())
}

/// Flushes every file of the folder `dir`, then the folder itself.
pub fn sync_tree(dir: &Path) -> Result<()> {
    for entry in std::fs::read_dir(dir).with_context(|| format!("cannot read {}", dir.display()))? {
        let path = entry
            .with_context(|| format!("cannot read {}", dir.display()))?
            .path();
        if path.is_file() {
            sync_file(&path)?;
        }
    }
    sync_dir(dir)
}

/// Moves `from` to `to` (a file or a folder) and flushes the folder of
/// `to`, so the rename itself is on the disk.
pub fn rename(from: &Path, to: &Path) -> Result<()> {
    std::fs::rename(from, to)
        .with_context(|| format!("cannot move {} to {}", from.display(), to.display()))?;
    sync_dir(to.parent().unwrap_or(Path::new(".")))
}

/// Writes the file at `path` through `fill` (which gets the temporary
/// path to write): the temporary file is flushed, renamed over `path`,
/// and the folder flushed. A kill leaves `path` as it was or complete.
pub fn replace_with(path: &Path, fill: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let tmp = temporary_path(path);
    let result = fill(&tmp).and_then(|()| sync_file(&tmp));
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    rename(&tmp, path)
}

/// Writes `bytes` to `path` as [`replace_with`] does.
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    replace_with(path, |tmp| {
        let mut f = std::fs::File::create(tmp)
            .with_context(|| format!("cannot create {}", tmp.display()))?;
        f.write_all(bytes)
            .with_context(|| format!("cannot write {}", tmp.display()))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A replaced file holds the new bytes and no temporary is left; a
    /// failed fill leaves the old file and no temporary.
    #[test]
    fn a_replace_is_whole_or_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.json");
        write_file(&path, b"old").unwrap();
        write_file(&path, b"new").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
        let failed = replace_with(&path, |tmp| {
            std::fs::write(tmp, b"half")?;
            anyhow::bail!("the disk is full")
        });
        assert!(failed.is_err());
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
        assert!(!temporary_path(&path).exists());
        // Ours and burn's temporaries are known; the files they stand for
        // are not temporaries.
        assert!(is_temporary(&temporary_path(&path)));
        assert!(is_temporary(Path::new("best.safetensors.123-4.tmp")));
        assert!(!is_temporary(&path) && !is_temporary(Path::new("metrics.jsonl")));
    }
}
