//! `gen-dataset read-bench DIR`: random touch reads per second, as the
//! touch trainer gets them (image and local points of a finger whose outcome
//! is TOUCH, drawn uniformly over the dataset's touches), on one thread and
//! on all, and where one read's time goes.

use activetouch_config::protocol::ACTIONS;
use std::path::Path;
use std::time::Instant;

use activetouch_geometry::rng::{derive_seed_path, rng};
use activetouch_shards::Dataset;
use activetouch_shards::schema::Outcome;
use anyhow::{Context, Result, bail};
use rand::RngExt;

/// One (object, action, finger) with a touch.
#[derive(Debug, Clone, Copy)]
struct TouchKey {
    object: u64,
    action: usize,
    finger: usize,
}

/// What the bench measured.
#[derive(Debug, Clone)]
pub struct ReadBenchReport {
    /// Touches in the dataset (outcome TOUCH).
    pub touches: usize,
    /// Mean local points per read touch.
    pub points_per_touch: f64,
    /// (threads, reads per second).
    pub rates: Vec<(usize, f64)>,
    /// Microseconds per read on one thread: the whole read, and its parts
    /// (format version 2): fetching and decoding the stored depth, deriving
    /// the image, deriving the points.
    pub micros_read: f64,
    pub micros_parts: Option<[f64; 3]>,
}

/// Reads `reads` random touches of `dir` on one thread and on `threads`
/// (the machine's, if 0).
pub fn run(dir: &Path, reads: usize, threads: usize) -> Result<ReadBenchReport> {
    if reads == 0 {
        bail!("read-bench: --reads must be at least 1");
    }
    let dataset = Dataset::open(dir)?;
    let manifest = dataset.manifest();
    let mut keys = Vec::new();
    for id in 0..manifest.identity.objects {
        if manifest.skipped.iter().any(|s| s.id == id) {
            continue;
        }
        for action in 0..ACTIONS {
            let outcome = dataset
                .grasp(id, action)
                .with_context(|| format!("object {id} action {action}"))?;
            for (finger, f) in outcome.fingers.iter().enumerate() {
                if f.outcome() == Outcome::Touch {
                    keys.push(TouchKey {
                        object: id,
                        action,
                        finger,
                    });
                }
            }
        }
    }
    if keys.is_empty() {
        bail!("{}: the dataset has no touch to read", dir.display());
    }
    let draws = |thread: u64, n: usize| -> Vec<TouchKey> {
        let mut r = rng(derive_seed_path(
            0,
            &[activetouch_geometry::rng::streams::READ_BENCH, thread],
        ));
        (0..n)
            .map(|_| keys[r.random_range(0..keys.len())])
            .collect()
    };
    let threads = if threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        threads
    };
    let read_all = |keys: &[TouchKey]| -> Result<usize> {
        let mut points = 0;
        for k in keys {
            let t = dataset.touch(k.object, k.action, k.finger)?;
            points += t.local_points.len();
            std::hint::black_box(&t.image);
        }
        Ok(points)
    };
    // Warm up: every shard opened (and hash-checked) before the clock runs.
    read_all(&draws(u64::MAX, 200.min(reads)))?;
    let mut rates = Vec::new();
    let mut points_total = 0usize;
    let mut micros_read = 0.0;
    let mut counts = vec![1];
    if threads > 1 {
        counts.push(threads);
    }
    for &n in &counts {
        let per = reads.div_ceil(n);
        let start = Instant::now();
        let results: Vec<Result<usize>> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..n)
                .map(|t| {
                    let keys = draws(t as u64, per);
                    let read_all = &read_all;
                    s.spawn(move || read_all(&keys))
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("a bench thread panicked"))
                .collect()
        });
        let secs = start.elapsed().as_secs_f64();
        let points: usize = results.into_iter().sum::<Result<usize>>()?;
        rates.push((n, (per * n) as f64 / secs));
        if n == 1 {
            points_total = points;
            micros_read = secs / per as f64 * 1e6;
        }
    }
    let micros_parts = (manifest.format_version >= 2)
        .then(|| parts(&dataset, &draws(0, reads.min(2_000))))
        .transpose()?;
    Ok(ReadBenchReport {
        touches: keys.len(),
        points_per_touch: points_total as f64 / reads as f64,
        rates,
        micros_read,
        micros_parts,
    })
}

/// Microseconds per touch of the three parts of a version 2 read.
fn parts(dataset: &Dataset, keys: &[TouchKey]) -> Result<[f64; 3]> {
    let start = Instant::now();
    let mut stored = Vec::with_capacity(keys.len());
    for k in keys {
        let depth = dataset.touch_depth(k.object, k.action, k.finger)?;
        stored.push(depth.context("a touch key without a touch")?);
    }
    let fetch = start.elapsed().as_secs_f64();
    let start = Instant::now();
    for (depth, _) in &stored {
        std::hint::black_box(depth.image());
    }
    let image = start.elapsed().as_secs_f64();
    let start = Instant::now();
    for (depth, pose) in &stored {
        std::hint::black_box(depth.local_points(pose));
    }
    let points = start.elapsed().as_secs_f64();
    let n = keys.len() as f64;
    Ok([fetch / n * 1e6, image / n * 1e6, points / n * 1e6])
}
