//! One process per run folder: `RUN/lock` is locked (an advisory lock of
//! the operating system: `flock` on Linux and macOS, `LockFileEx` on
//! Windows) for as long as a trainer works in the folder, and holds the
//! holder's PID. The system drops the lock when the holder dies however it
//! dies, so a lock file left by a killed run is taken over (with a note)
//! rather than blocking the folder for ever. The file is never removed:
//! removing it would let a second process lock a new file while a third
//! still waits on the old one.

use anyhow::{Context, Result, bail};
use std::io::{Read, Seek, Write};
use std::path::Path;

/// The lock of a run folder, held until dropped.
#[derive(Debug)]
pub struct RunLock {
    file: std::fs::File,
}

/// The lock file's name in a run folder.
pub const LOCK_FILE: &str = "lock";

impl RunLock {
    /// Takes the lock of the run folder `dir` (which must exist). A lock
    /// held by a live process is refused, naming its PID; a lock file
    /// left by a process that is gone is taken over, with a line to
    /// `note`.
    pub fn take(dir: &Path, note: &dyn Fn(&str)) -> Result<RunLock> {
        let path = dir.join(LOCK_FILE);
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .with_context(|| format!("cannot open {}", path.display()))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                // The holder writes its PID right after locking: give it a
                // moment when the file is still empty.
                let mut holder = String::new();
                for _ in 0..20 {
                    holder = read_holder(&path);
                    if !holder.is_empty() {
                        break;
                    }
                    std::thread::sleep(std::time::Duration::from_millis(10));
                }
                let who = if holder.is_empty() {
                    "another process".to_string()
                } else {
                    format!("process {holder}")
                };
                bail!(
                    "{}: {who} is training in this run folder ({} is locked); wait for it to \
                     finish or stop it, then run again (with --resume to continue the run)",
                    dir.display(),
                    path.display()
                );
            }
            Err(std::fs::TryLockError::Error(e)) => {
                return Err(e).with_context(|| format!("cannot lock {}", path.display()));
            }
        }
        let mut previous = String::new();
        let _ = file.read_to_string(&mut previous);
        let previous = previous.trim();
        if !previous.is_empty() && previous != std::process::id().to_string() {
            note(&format!(
                "note: {} names process {previous}, which no longer holds it (killed?): \
                 taken over",
                path.display()
            ));
        }
        let write = |file: &mut std::fs::File| -> std::io::Result<()> {
            file.set_len(0)?;
            file.rewind()?;
            writeln!(file, "{}", std::process::id())?;
            file.sync_all()
        };
        write(&mut file).with_context(|| format!("cannot write {}", path.display()))?;
        crate::run::interrupt::held_lock(Some(path.clone()));
        Ok(RunLock { file })
    }
}

/// The PID a lock file names (empty when it names none).
fn read_holder(path: &Path) -> String {
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .trim()
        .to_string()
}

/// Empties a lock file (its holder is done): the next holder finds no PID
/// and takes it without a note.
pub(crate) fn clear(path: &Path) {
    if let Ok(f) = std::fs::OpenOptions::new().write(true).open(path) {
        let _ = f.set_len(0);
    }
}

impl Drop for RunLock {
    fn drop(&mut self) {
        crate::run::interrupt::held_lock(None);
        let _ = self.file.set_len(0);
        let _ = self.file.unlock();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A held lock is refused with the holder's PID; once dropped it is
    /// taken without a note; a PID left in the file is taken over with one.
    #[test]
    fn a_run_folder_has_one_holder() {
        let dir = tempfile::tempdir().unwrap();
        let notes = std::cell::RefCell::new(Vec::new());
        let note = |s: &str| notes.borrow_mut().push(s.to_string());
        let held = RunLock::take(dir.path(), &note).unwrap();
        let e = RunLock::take(dir.path(), &note).unwrap_err().to_string();
        assert!(
            e.contains(&format!("process {}", std::process::id())),
            "{e}"
        );
        drop(held);
        let again = RunLock::take(dir.path(), &note).unwrap();
        drop(again);
        assert!(notes.borrow().is_empty(), "{:?}", notes.borrow());
        std::fs::write(dir.path().join(LOCK_FILE), "999999999\n").unwrap();
        let _taken = RunLock::take(dir.path(), &note).unwrap();
        assert!(
            notes.borrow()[0].contains("999999999"),
            "{:?}",
            notes.borrow()
        );
    }
}
