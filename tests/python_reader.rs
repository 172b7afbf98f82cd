//! The official Python `mcap` reader with `mcap-protobuf-support` opens a
//! generated dataset and decodes every message from the embedded schemas
//! (tests/python/read_dataset.py). `#[ignore]`d, since it needs
//! `ACTIVETOUCH_PYTHON` naming a Python with those packages: `.ci/run` sets
//! one up in a venv and runs it with `--include-ignored`, where a missing
//! interpreter fails it.

use std::process::Command;

#[test]
#[ignore = "needs ACTIVETOUCH_PYTHON (a Python with mcap, mcap-protobuf-support); .ci/run runs it"]
fn python_mcap_reads_a_generated_dataset() {
    let python = std::env::var_os("ACTIVETOUCH_PYTHON")
        .expect("ACTIVETOUCH_PYTHON must name a python with mcap and mcap-protobuf-support");
    let tmp = tempfile::tempdir().unwrap();
    let recipe = tmp.path().join("py.toml");
    std::fs::write(
        &recipe,
        "name = \"py\"\nseed = 3\n[objects]\ncount = 2\nground_truth_points = 300\n[shards]\nobjects_per_shard = 1\n",
    )
    .unwrap();
    let out = tmp.path().join("ds");
    let made = Command::new(env!("CARGO_BIN_EXE_gen-dataset"))
        .arg("--recipe")
        .arg(&recipe)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        made.status.success(),
        "{}",
        String::from_utf8_lossy(&made.stderr)
    );
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/read_dataset.py");
    let read = Command::new(python).arg(script).arg(&out).output().unwrap();
    let stdout = String::from_utf8_lossy(&read.stdout);
    assert!(
        read.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&read.stderr)
    );
    assert!(
        stdout.contains("activetouch.GraspOutcome 100") && stdout.contains("foxglove.RawImage"),
        "{stdout}"
    );
}
