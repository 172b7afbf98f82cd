//! What a trainer says when it is stopped, and the points where the fault
//! tests stop it.
//!
//! - [`install`]: SIGINT (Ctrl-C) and SIGTERM (a scheduler's cancel or
//!   pre-emption) end the process with a line saying where training was,
//!   what the run folder keeps, and that `--resume` continues it. A
//!   checkpoint being written is finished first; the run folder's lock is
//!   released. The exit status is 128 + the signal's number, as a shell
//!   reports it.
//! - [`crash_point`]: with `ACTIVETOUCH_CRASH_AT=NAME` (or `NAME#N`, the
//!   N-th time, 1-based) in the environment, the process aborts there as a
//!   kill would (no destructor runs, nothing is flushed). The trainers
//!   name a point at every phase of an epoch and of a checkpoint; the
//!   fault-injection test kills at each and checks that `--resume` gives
//!   the same bytes as an uninterrupted run. Unset, a point costs one
//!   load of a cached value.

use std::path::PathBuf;
use std::sync::{Mutex, MutexGuard, OnceLock};

/// Where the process's training stands, for the line on a signal.
#[derive(Default)]
struct Status {
    /// The run folder and what trains in it ("touch CNN").
    run: Option<(PathBuf, String)>,
    /// The current step ("epoch 3, step 12").
    at: String,
    /// The units the folder's checkpoint holds ("3 epochs").
    checkpoint: Option<String>,
    /// The lock file held, released on the way out.
    lock: Option<PathBuf>,
}

fn status() -> MutexGuard<'static, Status> {
    static STATUS: OnceLock<Mutex<Status>> = OnceLock::new();
    STATUS
        .get_or_init(Default::default)
        .lock()
        .unwrap_or_else(|e| e.into_inner())
}

static WRITING: Mutex<()> = Mutex::new(());

/// Held while a checkpoint is written: a signal waits for it, so the
/// folder is left with a whole checkpoint (a kill at any instant is safe
/// as well; this only spares the next run the recovery).
pub fn writing_checkpoint() -> MutexGuard<'static, ()> {
    WRITING.lock().unwrap_or_else(|e| e.into_inner())
}

/// A run folder opened for training `what`.
pub fn training(dir: &std::path::Path, what: &str) {
    let mut s = status();
    s.run = Some((dir.to_path_buf(), what.to_string()));
    s.checkpoint = None;
    s.at = "the start".into();
}

/// Where training is now ("epoch 3, step 12").
pub fn at(step: &str) {
    status().at = step.to_string();
}

/// The run folder's checkpoint now holds `done` ("3 epochs").
pub fn checkpointed(done: String) {
    status().checkpoint = Some(done);
}

pub(crate) fn held_lock(path: Option<PathBuf>) {
    status().lock = path;
}

/// The line a trainer prints when `signal` stops it.
fn stopped_line(tool: &str, signal: &str) -> String {
    let s = status();
    match &s.run {
        None => format!("{tool}: stopped by {signal} before training started"),
        Some((dir, what)) => {
            let kept = match &s.checkpoint {
                Some(done) => format!(
                    "{} keeps its checkpoint after {done}: the same command with --resume \
                     continues from there",
                    dir.display()
                ),
                None => format!(
                    "{} has no checkpoint yet: the same command with --resume starts it again",
                    dir.display()
                ),
            };
            format!(
                "{tool}: stopped by {signal} at {} of the {what}; {kept}",
                s.at
            )
        }
    }
}

/// Ends the process on SIGINT or SIGTERM with [`stopped_line`] (see the
/// module's doc). Call once, at the start of a trainer's `main`.
pub fn install(tool: &'static str) {
    #[cfg(unix)]
    {
        use signal_hook::consts::{SIGINT, SIGTERM};
        let Ok(mut signals) = signal_hook::iterator::Signals::new([SIGINT, SIGTERM]) else {
            return;
        };
        std::thread::spawn(move || {
            if let Some(signal) = signals.forever().next() {
                let name = if signal == SIGINT {
                    "SIGINT"
                } else {
                    "SIGTERM"
                };
                let _writing = writing_checkpoint();
                eprintln!("{}", stopped_line(tool, name));
                if let Some(lock) = status().lock.take() {
                    crate::run::lock::clear(&lock);
                }
                std::process::exit(128 + signal);
            }
        });
    }
    #[cfg(not(unix))]
    let _ = tool;
}

/// The variable that names the crash point.
pub const CRASH_VARIABLE: &str = "ACTIVETOUCH_CRASH_AT";

/// Aborts the process here when `ACTIVETOUCH_CRASH_AT` names this point
/// (see the module's doc).
pub fn crash_point(name: &str) {
    static TARGET: OnceLock<Option<(String, u64)>> = OnceLock::new();
    static SEEN: Mutex<u64> = Mutex::new(0);
    let target = TARGET.get_or_init(|| {
        let value = std::env::var(CRASH_VARIABLE).ok()?;
        Some(match value.split_once('#') {
            Some((point, n)) => (point.to_string(), n.parse().unwrap_or(1)),
            None => (value, 1),
        })
    });
    let Some((point, n)) = target else { return };
    if point != name {
        return;
    }
    let mut seen = SEEN.lock().unwrap_or_else(|e| e.into_inner());
    *seen += 1;
    if *seen == *n {
        eprintln!("crash point {name}#{n}: aborting as a kill would");
        std::process::abort();
    }
}
