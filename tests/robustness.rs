//! What a cluster and a damaged disk do to a dataset: workers started at the
//! same moment on one folder, and `verify` and the reader on shards with
//! flipped bytes and truncations (they must report, never crash).

use std::path::Path;
use std::process::Command;

#[path = "support/cli.rs"]
mod cli;
use cli::*;

/// N workers of a Slurm array started at once on one empty folder, ten
/// times over: every worker succeeds and the merged dataset is byte-identical
/// to one process's.
#[test]
fn workers_started_together_on_one_folder_all_succeed_with_the_same_bytes() {
    let tmp = tempfile::tempdir().unwrap();
    let recipe = write_recipe(tmp.path(), &sharded_recipe("workers", 3, 4, 300));
    let reference = tmp.path().join("reference");
    generate(
        &recipe,
        &reference,
        &["--stage", "objects", "--threads", "1"],
    );
    let expected = files_under(&reference);
    let (trials, workers) = (10, 5);
    let mut failures = Vec::new();
    for trial in 0..trials {
        let out = tmp.path().join(format!("trial_{trial}"));
        let children: Vec<_> = (0..workers)
            .map(|i| {
                gen_dataset()
                    .arg("--recipe")
                    .arg(&recipe)
                    .arg("--out")
                    .arg(&out)
                    .args(["--stage", "objects", "--threads", "1"])
                    .args(["--shard-index", &i.to_string()])
                    .args(["--num-shards", &workers.to_string()])
                    .stdout(std::process::Stdio::piped())
                    .stderr(std::process::Stdio::piped())
                    .spawn()
                    .unwrap()
            })
            .collect();
        for (i, child) in children.into_iter().enumerate() {
            let result = child.wait_with_output().unwrap();
            if !result.status.success() {
                failures.push(format!(
                    "trial {trial} worker {i}: {}",
                    String::from_utf8_lossy(&result.stderr)
                ));
            }
        }
        ok(&gen_dataset().arg("manifest").arg(&out).output().unwrap());
        assert_eq!(
            files_under(&out),
            expected,
            "trial {trial}: not one worker's bytes"
        );
    }
    println!(
        "{} of {} worker runs failed",
        failures.len(),
        trials * workers
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));

    // A worker of another recipe on the same folder is refused.
    let other = write_recipe(
        &tmp.path().join("other"),
        &sharded_recipe("workers", 4, 4, 300),
    );
    let worker = [
        "--stage",
        "objects",
        "--shard-index",
        "0",
        "--num-shards",
        "2",
    ];
    let stderr = generate_err(&other, &tmp.path().join("trial_0"), &worker);
    assert!(stderr.contains("holds a dataset of recipe"), "{stderr}");
}

#[path = "support/fuzz.rs"]
mod fuzz;
use fuzz::fuzz_dataset;

#[test]
fn verify_and_the_reader_never_crash_on_damaged_shards() {
    let tmp = tempfile::tempdir().unwrap();
    let Generated { dataset, .. } =
        generated(tmp.path(), &sharded_recipe("fuzz", 11, 2, 300), "data", &[]);
    // ACTIVETOUCH_FUZZ_TRIALS / _SEED run a longer or another loop by hand.
    let trials = std::env::var("ACTIVETOUCH_FUZZ_TRIALS")
        .ok()
        .and_then(|t| t.parse().ok())
        .unwrap_or(300);
    let seed = std::env::var("ACTIVETOUCH_FUZZ_SEED")
        .ok()
        .and_then(|t| t.parse().ok())
        .unwrap_or(0x5eed);
    let (crashes, reported) = fuzz_dataset(&dataset, trials, seed);
    println!(
        "fuzz: {trials} damaged shards (objects, vision, grasps), {} crashes, {reported} reported",
        crashes.len()
    );
    assert!(crashes.is_empty(), "{}", crashes.join("\n"));
    assert!(reported as u64 >= trials / 2, "only {reported} reported");
}

/// A sidecar the generator would trust on a rerun must be what the manifest
/// says; a garbage one is a problem, not "no problems".
#[test]
fn verify_checks_the_sidecars() {
    let tmp = tempfile::tempdir().unwrap();
    let Generated { dataset, .. } = generated(
        tmp.path(),
        &sharded_recipe("workers", 3, 2, 300),
        "data",
        &["--stage", "objects"],
    );
    let sidecar = dataset.join("objects/shard-00001.json");
    std::fs::write(&sidecar, "garbage {").unwrap();
    // `verify` must fail, and say why.
    let verify = || {
        let out = gen_dataset().arg("verify").arg(&dataset).output().unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
        assert!(!out.status.success(), "{stdout}");
        stdout
    };
    let stdout = verify();
    assert!(
        stdout.contains("objects/shard-00001.json: sidecar: not a valid shard entry"),
        "{stdout}"
    );
    // Valid JSON of another shard's entry.
    std::fs::copy(dataset.join("objects/shard-00000.json"), &sidecar).unwrap();
    let stdout = verify();
    assert!(
        stdout.contains("differs from the manifest's entry"),
        "{stdout}"
    );
    std::fs::remove_file(&sidecar).unwrap();
    let stdout = verify();
    assert!(stdout.contains("shard-00001.json: sidecar"), "{stdout}");
}

/// A folder of meshes none of which is usable is an error (exit code 1,
/// each reason named), not "dataset ready" with no object.
#[test]
fn a_mesh_folder_with_no_usable_mesh_fails() {
    let tmp = tempfile::tempdir().unwrap();
    let meshes = tmp.path().join("meshes");
    std::fs::create_dir_all(&meshes).unwrap();
    std::fs::write(meshes.join("a.off"), "OFF\n4 1 0\n0 0 0\n1 0 0\n").unwrap();
    std::fs::write(meshes.join("b.obj"), "v 0 0 0\nf 1 2 3\n").unwrap();
    let recipe = write_recipe(
        tmp.path(),
        "name = \"bad\"\nseed = 1\n[objects]\nsource = \"folder\"\nfolder = \"meshes\"\ncount = 0\n",
    );
    let out = gen_dataset()
        .arg("--recipe")
        .arg(&recipe)
        .args(["--stage", "objects", "--out"])
        .arg(tmp.path().join("out"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stdout}{stderr}");
    assert!(!stdout.contains("dataset ready"), "{stdout}");
    assert!(
        stderr.contains("no usable object: all 2 were skipped") && stderr.contains("a.off"),
        "{stderr}"
    );
}

/// A tmpfs of a given size mounted on a fresh folder (unmounted on drop).
struct SmallDisk {
    dir: tempfile::TempDir,
}

impl SmallDisk {
    fn mount(megabytes: u32) -> SmallDisk {
        let dir = tempfile::tempdir().unwrap();
        let status = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={megabytes}m"), "tmpfs"])
            .arg(dir.path())
            .status()
            .unwrap();
        assert!(status.success(), "mount needs root");
        SmallDisk { dir }
    }

    fn grow(&self, megabytes: u32) {
        let status = Command::new("mount")
            .args(["-o", &format!("remount,size={megabytes}m")])
            .arg(self.dir.path())
            .status()
            .unwrap();
        assert!(status.success());
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(self.dir.path()).status();
    }
}

/// Every file whose name ends in `.tmp` under `dir`.
fn tmp_files(dir: &Path) -> Vec<String> {
    files_under(dir)
        .into_iter()
        .map(|(n, _)| n)
        .filter(|n| n.ends_with(".tmp"))
        .collect()
}

/// A disk that fills up mid-stage: the error names the cause, no temporary
/// file is left, nothing complete is lost, and once there is space a rerun
/// finishes with the same bytes as a run that never ran out.
#[test]
#[ignore = "needs root to mount a small tmpfs (a full disk); .ci/run runs it"]
fn a_full_disk_is_named_and_cleaned_up_and_a_rerun_finishes() {
    let tmp = tempfile::tempdir().unwrap();
    let Generated {
        recipe,
        dataset: reference,
        ..
    } = generated(
        tmp.path(),
        &sharded_recipe("workers", 3, 3, 300),
        "reference",
        &[],
    );
    let expected = files_under(&reference);
    let total: usize = expected.iter().map(|(_, b)| b.len()).sum();
    // Room for about a third of the dataset.
    let disk = SmallDisk::mount((total / 3 / 1_000_000).max(1) as u32);
    let out = disk.dir.path().join("data");
    let full = gen_dataset()
        .arg("--recipe")
        .arg(&recipe)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&full.stderr);
    assert_eq!(full.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("the disk is full"), "{stderr}");
    assert_eq!(
        tmp_files(&out),
        Vec::<String>::new(),
        "temporary files left"
    );
    let kept = files_under(&out);
    assert!(
        kept.iter().any(|(n, _)| n.ends_with(".mcap")),
        "the shards made before the disk filled are kept"
    );
    disk.grow(4 * (total / 1_000_000 + 1) as u32);
    let text = ok(&generate(&recipe, &out, &[]));
    assert!(text.contains("kept as complete"), "{text}");
    assert_eq!(files_under(&out), expected);
}
