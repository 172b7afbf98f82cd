//! End-to-end dataset benchmark (issue 5), a report rather than criterion
//! statistics (each run takes seconds):
//! - generation: objects per second, milliseconds and bytes per object, for
//!   the quickstart recipe (40 objects) and a 200-object run, on one worker
//!   thread (run as `LP_NUM_THREADS=1 taskset -c 0 cargo bench -p
//!   activetouch-dataset --bench dataset` for one core);
//! - reading: random (object, action, finger) touches per second, one and two
//!   threads, and sequential streaming of a split.
//!
//! Targets: a whole object (50 actions × 4 touches, vision image, ground
//! truth) in under 100 ms on one core; random touch reads at 10,000/s.

use std::path::Path;
use std::time::Instant;

use activetouch_config::protocol::FINGER_COUNT;

use activetouch_dataset::recipe::load_recipe;
use activetouch_dataset::stages::generate::{GenerateOptions, generate};
use activetouch_shards::Dataset;
use rand::{RngExt, SeedableRng};

fn run(recipe_text: &str, dir: &Path, name: &str) -> f64 {
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, recipe_text).unwrap();
    let recipe = load_recipe(&path).unwrap();
    let out = dir.join(name);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let start = Instant::now();
    let report = pool
        .install(|| generate(&recipe, &GenerateOptions::everything(out.clone())))
        .unwrap();
    let secs = start.elapsed().as_secs_f64();
    let n = report.objects as f64;
    let bytes: u64 = report.made.iter().map(|e| e.bytes).sum();
    let per_stage = |stage: &str| -> f64 {
        report
            .made
            .iter()
            .filter(|e| e.stage == stage)
            .map(|e| e.bytes)
            .sum::<u64>() as f64
            / n
            / 1e6
    };
    println!(
        "generate {name}: {} objects in {secs:.1} s on 1 thread: {:.2} objects/s, {:.0} ms/object; \
         {:.2} MB/object (objects {:.2}, vision {:.3}, grasps {:.2}); renderer {}",
        report.objects,
        n / secs,
        secs / n * 1e3,
        bytes as f64 / n / 1e6,
        per_stage("objects"),
        per_stage("vision"),
        per_stage("grasps"),
        report.renderer.unwrap_or_default()
    );
    secs
}

fn read(dir: &Path) {
    let dataset = Dataset::open(dir).unwrap();
    let objects = dataset.manifest().identity.objects;
    // Open (and hash-check) every shard first, so the timing is of reads.
    for id in (0..objects).step_by(dataset.manifest().identity.objects_per_shard as usize) {
        dataset.touch(id, 0, 0).unwrap();
    }
    let draws = 20_000;
    for threads in [1usize, 2] {
        let start = Instant::now();
        let total: usize = std::thread::scope(|s| {
            (0..threads)
                .map(|t| {
                    let dataset = &dataset;
                    s.spawn(move || {
                        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(t as u64);
                        let mut points = 0;
                        for _ in 0..draws / threads {
                            let id = rng.random_range(0..objects);
                            let (a, f) =
                                (rng.random_range(0..50), rng.random_range(0..FINGER_COUNT));
                            points += dataset.touch(id, a, f).unwrap().local_points.len();
                        }
                        points
                    })
                })
                .collect::<Vec<_>>()
                .into_iter()
                .map(|h| h.join().unwrap())
                .sum()
        });
        let secs = start.elapsed().as_secs_f64();
        println!(
            "read random touches, {threads} thread(s): {:.0} touches/s ({draws} reads, {:.0} points each on average)",
            draws as f64 / secs,
            total as f64 / draws as f64
        );
    }
    let start = Instant::now();
    let mut n = 0usize;
    let mut touches = 0usize;
    for t in dataset
        .touches(activetouch_shards::Split::ReconstructionTrain)
        .unwrap()
    {
        let t = t.unwrap();
        n += 1;
        touches += usize::from(!t.local_points.is_empty());
    }
    let secs = start.elapsed().as_secs_f64();
    println!(
        "read sequential (reconstruction_train, streamed): {:.0} touches/s ({n} records, {touches} with contact)",
        n as f64 / secs
    );
}

fn main() {
    // `cargo bench` passes --bench; nothing else to parse.
    let tmp = tempfile::tempdir().unwrap();
    let recipe = std::env::var("ACTIVETOUCH_BENCH_RECIPE").unwrap_or_else(|_| {
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../datasets/quickstart.toml"
        )
        .to_string()
    });
    let quickstart = std::fs::read_to_string(recipe).unwrap();
    run(&quickstart, tmp.path(), "quickstart");
    read(&tmp.path().join("quickstart"));
    let two_hundred = quickstart
        .replace("count = 40", "count = 200")
        .replace("reconstruction_train = 16", "reconstruction_train = 80")
        .replace("autoencoder_train = 8", "autoencoder_train = 40")
        .replace("policy_train = 8", "policy_train = 40")
        .replace("validation = 4", "validation = 20")
        .replace("test = 4", "test = 20");
    if std::env::var_os("ACTIVETOUCH_BENCH_QUICK").is_none() {
        run(&two_hundred, tmp.path(), "objects200");
        read(&tmp.path().join("objects200"));
    }
}
