//! What the config fuzz test checks of a run: a child run under an
//! address-space limit and a time limit (`run_limited`), and the
//! non-finite numbers in what it wrote (`non_finite_in`).

use std::io::Read;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// A child's output, and when the last of it arrived.
struct Output {
    text: Mutex<String>,
    last: Mutex<Instant>,
}

/// Runs `command` (under the address-space limit) for at most `limit`.
pub fn run_limited(
    command: &mut Command,
    limit: Duration,
) -> (Option<std::process::ExitStatus>, String, Duration) {
    let mut child = command
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let output = Arc::new(Output {
        text: Mutex::new(String::new()),
        last: Mutex::new(Instant::now()),
    });
    let readers: Vec<_> = [
        Box::new(child.stdout.take().unwrap()) as Box<dyn Read + Send>,
        Box::new(child.stderr.take().unwrap()),
    ]
    .into_iter()
    .map(|mut pipe| {
        let output = output.clone();
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while let Ok(n) = pipe.read(&mut buf) {
                if n == 0 {
                    break;
                }
                output
                    .text
                    .lock()
                    .unwrap()
                    .push_str(&String::from_utf8_lossy(&buf[..n]));
                *output.last.lock().unwrap() = Instant::now();
            }
        })
    })
    .collect();
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break Some(s);
        }
        if start.elapsed() > limit {
            // The whole process group: a tool's worker processes too.
            // (`--`: procps' kill reads `-KILL -PID` otherwise as
            // something else, which killed every process of the user.)
            let _ = Command::new("kill")
                .args(["-s", "KILL", "--", &format!("-{}", child.id())])
                .status();
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    for r in readers {
        let _ = r.join();
    }
    let quiet = output.last.lock().unwrap().elapsed();
    let text = output.text.lock().unwrap().clone();
    (
        status,
        text,
        if status.is_none() {
            quiet
        } else {
            Duration::ZERO
        },
    )
}

/// Non-finite numbers in what a trainer wrote under `dir`: `null` in its
/// metrics (serde_json writes NaN as null, and every metric is a number),
/// `null` inside a report's lists (its rows of CDs; a report's optional
/// fields may be null), non-finite values in its safetensors.
pub fn non_finite_in(dir: &Path) -> Vec<String> {
    let mut found = Vec::new();
    if !dir.exists() {
        return found;
    }
    for (name, bytes) in super::cli::files_under(dir) {
        let text = String::from_utf8_lossy(&bytes);
        if name.ends_with(".jsonl") {
            for (i, line) in text.lines().enumerate() {
                if serde_json::from_str::<serde_json::Value>(line).is_ok_and(|v| has_null(&v, true))
                {
                    found.push(format!("{name}: line {}: a null (NaN) number", i + 1));
                }
            }
        } else if name.ends_with(".json") {
            if serde_json::from_str::<serde_json::Value>(&text).is_ok_and(|v| has_null(&v, false)) {
                found.push(format!("{name}: a null (NaN) number in a list"));
            }
        } else if name.ends_with(".safetensors") {
            let bad = safetensors_non_finite(&bytes);
            if bad > 0 {
                found.push(format!("{name}: {bad} non-finite weights"));
            }
        }
    }
    found
}

/// A null in `v`: anywhere (`everywhere`), or only as a list's element.
fn has_null(v: &serde_json::Value, everywhere: bool) -> bool {
    match v {
        serde_json::Value::Null => everywhere,
        serde_json::Value::Array(a) => a.iter().any(|x| x.is_null() || has_null(x, everywhere)),
        serde_json::Value::Object(o) => o.values().any(|x| has_null(x, everywhere)),
        _ => false,
    }
}

/// Non-finite F32 values of a safetensors file (8-byte header length, a
/// JSON header of tensors with dtype and offsets, the data).
fn safetensors_non_finite(bytes: &[u8]) -> usize {
    let Some(len) = bytes
        .get(..8)
        .map(|b| u64::from_le_bytes(b.try_into().unwrap()) as usize)
    else {
        return 0;
    };
    let Ok(header) = serde_json::from_slice::<serde_json::Value>(&bytes[8..8 + len]) else {
        return 0;
    };
    let data = &bytes[8 + len..];
    let mut bad = 0;
    for (name, t) in header.as_object().unwrap() {
        if name == "__metadata__" || t["dtype"] != "F32" {
            continue;
        }
        let (a, b) = (
            t["data_offsets"][0].as_u64().unwrap() as usize,
            t["data_offsets"][1].as_u64().unwrap() as usize,
        );
        bad += data[a..b]
            .chunks_exact(4)
            .filter(|c| !f32::from_le_bytes((*c).try_into().unwrap()).is_finite())
            .count();
    }
    bad
}
