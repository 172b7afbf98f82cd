//! The official Python `mcap` reader with `mcap-protobuf-support` opens a
//! generated dataset and decodes every message from the embedded schemas
//! (tests/python/read_dataset.py), and recovers touch images and points from
//! the depth codes equal to activetouch's reader's. `#[ignore]`d, since it
//! needs `ACTIVETOUCH_PYTHON` naming a Python with those packages (and numpy,
//! pillow): `.ci/run` sets
//! one up in a venv and runs it with `--include-ignored`, where a missing
//! interpreter fails it.

#[path = "support/cli.rs"]
mod cli;
use cli::*;

use std::process::Command;

#[test]
#[ignore = "needs ACTIVETOUCH_PYTHON (a Python with mcap, mcap-protobuf-support, numpy, pillow); .ci/run runs it"]
fn python_mcap_reads_a_generated_dataset() {
    let python = std::env::var_os("ACTIVETOUCH_PYTHON")
        .expect("ACTIVETOUCH_PYTHON must name a python with mcap and mcap-protobuf-support");
    let tmp = tempfile::tempdir().unwrap();
    let Generated { dataset: out, .. } =
        generated(tmp.path(), &sharded_recipe("py", 3, 2, 300), "ds", &[]);
    // Some touches as activetouch's reader returns them, for the script to
    // recover from the depth codes alone and compare.
    let expected = tmp.path().join("expected");
    std::fs::create_dir_all(&expected).unwrap();
    let dataset = activetouch_shards::Dataset::open(&out).unwrap();
    let mut written = 0;
    for object in 0..2 {
        for action in (0..50).step_by(7) {
            for finger in 0..4 {
                let t = dataset.touch(object, action, finger).unwrap();
                if t.local_points.is_empty() {
                    continue;
                }
                let stem = expected.join(format!("{object}_{action}_{finger}"));
                std::fs::write(stem.with_extension("image"), &t.image).unwrap();
                let points: Vec<u8> = t
                    .local_points
                    .iter()
                    .flatten()
                    .flat_map(|v| v.to_le_bytes())
                    .collect();
                std::fs::write(stem.with_extension("points"), points).unwrap();
                written += 1;
            }
        }
    }
    assert!(written >= 5, "only {written} touches to compare");
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/read_dataset.py");
    let read = Command::new(python)
        .arg(script)
        .arg(&out)
        .arg(&expected)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&read.stdout);
    println!("{stdout}");
    assert!(
        read.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&read.stderr)
    );
    assert!(
        stdout.contains("activetouch.GraspOutcome 100")
            && stdout.contains("foxglove.CompressedImage")
            && stdout.contains("touches equal activetouch's reader"),
        "{stdout}"
    );
}
