//! Progress of long work: a bar with rate and ETA on a terminal, plain
//! periodic log lines otherwise (batch jobs, CI, redirected output).

use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// How often plain log lines are printed at most.
const LOG_INTERVAL: Duration = Duration::from_secs(5);

enum Sink {
    Bar(ProgressBar),
    Log {
        last: Mutex<Instant>,
        done: Mutex<u64>,
    },
    Silent,
}

/// Counts finished items of a stage; cheap to call from many threads.
pub struct Progress {
    label: String,
    unit: &'static str,
    total: u64,
    start: Instant,
    sink: Sink,
}

impl Progress {
    /// A bar on a terminal (stderr), log lines otherwise.
    pub fn new(label: &str, unit: &'static str, total: u64) -> Self {
        let sink = if std::io::stderr().is_terminal() {
            let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
            bar.set_style(
                ProgressStyle::with_template(
                    "{prefix:>10} [{bar:30}] {pos}/{len} {msg} ({per_sec}, ETA {eta})",
                )
                .expect("valid template")
                .progress_chars("=> "),
            );
            bar.set_prefix(label.to_string());
            bar.set_message(unit);
            Sink::Bar(bar)
        } else {
            eprintln!("{label}: 0/{total} {unit}");
            Sink::Log {
                last: Mutex::new(Instant::now()),
                done: Mutex::new(0),
            }
        };
        Self {
            label: label.to_string(),
            unit,
            total,
            start: Instant::now(),
            sink,
        }
    }

    /// No output at all (tests, library use).
    pub fn silent(total: u64) -> Self {
        Self {
            label: String::new(),
            unit: "",
            total,
            start: Instant::now(),
            sink: Sink::Silent,
        }
    }

    /// Marks `n` more items done.
    pub fn inc(&self, n: u64) {
        match &self.sink {
            Sink::Bar(bar) => bar.inc(n),
            Sink::Log { last, done } => {
                let mut done = done.lock().expect("progress lock");
                *done += n;
                let mut last = last.lock().expect("progress lock");
                if last.elapsed() >= LOG_INTERVAL || *done == self.total {
                    *last = Instant::now();
                    let secs = self.start.elapsed().as_secs_f64();
                    let rate = *done as f64 / secs.max(1e-9);
                    let eta = (self.total.saturating_sub(*done)) as f64 / rate.max(1e-9);
                    eprintln!(
                        "{}: {}/{} {} ({:.1}/s, ETA {:.0} s)",
                        self.label, *done, self.total, self.unit, rate, eta
                    );
                }
            }
            Sink::Silent => {}
        }
    }

    /// Prints a line without breaking the bar.
    pub fn println(&self, line: &str) {
        match &self.sink {
            Sink::Bar(bar) => bar.println(line),
            Sink::Log { .. } => eprintln!("{line}"),
            Sink::Silent => {}
        }
    }

    /// Ends the bar; returns the elapsed time.
    pub fn finish(&self) -> Duration {
        if let Sink::Bar(bar) = &self.sink {
            bar.finish_and_clear();
        }
        self.start.elapsed()
    }
}
