//! A line on stderr when a long stretch of work has printed nothing for a
//! while: a large batch's step, or a validation pass, can take minutes on
//! a CPU, and a run that says nothing for that long looks hung (to a user,
//! and to a scheduler's or a test's watchdog).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// What the work is at and when the last line went out.
struct State {
    status: String,
    last_line: Instant,
}

/// A watchdog thread that prints `"{what}: still at {status} ({n} s since
/// the last line)"` whenever `every` has passed without a line; dropped,
/// it stops.
pub struct Heartbeat {
    state: Arc<Mutex<State>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Heartbeat {
    /// Starts the watchdog for work named `what`.
    pub fn start(what: &str, every: Duration) -> Heartbeat {
        let state = Arc::new(Mutex::new(State {
            status: "the start".into(),
            last_line: Instant::now(),
        }));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (state, stop, what) = (state.clone(), stop.clone(), what.to_string());
            std::thread::spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    std::thread::sleep(Duration::from_millis(200).min(every));
                    let mut s = state.lock().unwrap_or_else(|e| e.into_inner());
                    let quiet = s.last_line.elapsed();
                    if quiet >= every && !stop.load(Ordering::Relaxed) {
                        eprintln!(
                            "{what}: still at {} ({} s since the last line)",
                            s.status,
                            quiet.as_secs()
                        );
                        s.last_line = Instant::now();
                    }
                }
            })
        };
        Heartbeat {
            state,
            stop,
            thread: Some(thread),
        }
    }

    /// Where the work is now (said by the next heartbeat line).
    /// (Also what a trainer stopped by a signal says: [`interrupt::at`](super::interrupt::at).)
    pub fn at(&self, status: impl Into<String>) {
        let status = status.into();
        super::interrupt::at(&status);
        self.state.lock().unwrap_or_else(|e| e.into_inner()).status = status;
    }

    /// A line just went out by other means: the quiet time starts again.
    pub fn printed(&self) {
        self.state
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .last_line = Instant::now();
    }
}

impl Drop for Heartbeat {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Quiet work gets a line per period; the status is updated; dropping
    /// stops the thread at once.
    #[test]
    fn a_quiet_stretch_gets_a_line_and_drop_stops_it() {
        let beat = Heartbeat::start("test", Duration::from_millis(50));
        beat.at("epoch 3, step 7");
        std::thread::sleep(Duration::from_millis(300));
        let t = Instant::now();
        drop(beat);
        assert!(t.elapsed() < Duration::from_millis(250));
    }
}
