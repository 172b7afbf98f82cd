//! End-to-end: `gen-dataset` on small recipes, as a user runs it.

use std::path::Path;

use activetouch_geometry::io::{load_mesh, obj};
use activetouch_geometry::primitives::icosphere;

#[path = "support/cli.rs"]
mod cli;
use cli::*;

/// Every file of a dataset folder's base stages (relative path, bytes),
/// sorted: the top-level files and those of objects/, vision/ and grasps/.
fn dataset_files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let base_stage_file = |rel: &str| match rel.split_once('/') {
        None => true,
        Some((stage, name)) => {
            ["objects", "vision", "grasps"].contains(&stage) && !name.contains('/')
        }
    };
    files_under(dir)
        .into_iter()
        .filter(|(rel, _)| base_stage_file(rel))
        .collect()
}

/// Runs the generator until it reaches `point` (`ACTIVETOUCH_PAUSE_AT`),
/// then kills it with SIGKILL.
fn kill_at(recipe: &Path, out: &Path, point: &str) {
    use std::io::BufRead;
    let mut child = gen_dataset()
        .arg("--recipe")
        .arg(recipe)
        .arg("--out")
        .arg(out)
        .args(["--threads", "1"])
        .env("ACTIVETOUCH_PAUSE_AT", point)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = std::io::BufReader::new(child.stderr.take().unwrap());
    let mut seen = Vec::new();
    for line in stderr.lines() {
        let line = line.unwrap();
        if line.contains("activetouch: paused at") {
            child.kill().unwrap();
            child.wait().unwrap();
            return;
        }
        seen.push(line);
    }
    let _ = child.kill();
    child.wait().unwrap();
    panic!("never paused at {point}: {}", seen.join("\n"));
}

#[test]
fn datasets_are_identical_whatever_the_threads_the_worker_split_or_an_interruption() {
    let tmp = tempfile::tempdir().unwrap();
    // Reference: one process, two threads.
    let Generated {
        recipe,
        dataset: reference,
        output: out,
        ..
    } = generated(
        tmp.path(),
        &sharded_recipe("tiny", 7, 3, 500),
        "reference",
        &["--threads", "2"],
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("9 shards made") && stdout.contains("dataset ready"),
        "{stdout}"
    );
    let expected = dataset_files(&reference);
    let names: Vec<&str> = expected.iter().map(|(n, _)| n.as_str()).collect();
    assert!(
        names.contains(&"manifest.json") && names.contains(&"grasps/shard-00002.mcap"),
        "{names:?}"
    );
    // A rerun of a complete dataset writes nothing, the manifest included
    // (the same inode and modification time: not even rewritten in place).
    let stamp = |p: &Path| {
        use std::os::unix::fs::MetadataExt;
        let m = std::fs::metadata(p).unwrap();
        (m.ino(), m.modified().unwrap())
    };
    let before = stamp(&reference.join("manifest.json"));
    generate(&recipe, &reference, &["--threads", "2"]);
    assert_eq!(stamp(&reference.join("manifest.json")), before);

    // Three workers of one thread each, then the merge.
    let split = tmp.path().join("split");
    for i in 0..3 {
        let out = generate(
            &recipe,
            &split,
            &[
                "--threads",
                "1",
                "--shard-index",
                &i.to_string(),
                "--num-shards",
                "3",
            ],
        );
        assert!(String::from_utf8_lossy(&out.stdout).contains("gen-dataset manifest"));
    }
    let merged = gen_dataset().arg("manifest").arg(&split).output().unwrap();
    assert!(
        merged.status.success(),
        "{}",
        String::from_utf8_lossy(&merged.stderr)
    );
    assert_eq!(
        dataset_files(&split),
        expected,
        "3 workers × 1 thread vs 1 process × 2 threads"
    );

    // Killed (SIGKILL) at points the test chooses — while the 1st, 4th and
    // 8th shards are half written, right after the 2nd and the 6th — then
    // rerun: the same dataset, byte for byte.
    for point in [
        "writing:1",
        "written:2",
        "writing:4",
        "written:6",
        "writing:8",
    ] {
        let resumed = tmp
            .path()
            .join(format!("resumed_{}", point.replace(':', "_")));
        kill_at(&recipe, &resumed, point);
        assert!(
            !resumed.join("manifest.json").exists(),
            "killed at {point}: interrupted"
        );
        let out = generate(&recipe, &resumed, &["--threads", "2"]);
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(stdout.contains("dataset ready"), "{stdout}");
        assert_eq!(
            dataset_files(&resumed),
            expected,
            "killed at {point}, then rerun"
        );
    }
    // A rerun of a complete dataset keeps every shard.
    let again = generate(&recipe, &reference, &[]);
    assert!(
        String::from_utf8_lossy(&again.stdout)
            .contains("0 shards made (0 messages, 0.0 MB), 9 kept"),
        "{}",
        String::from_utf8_lossy(&again.stdout)
    );
    assert_eq!(dataset_files(&reference), expected);

    // A later stage interrupted half way (one oracle shard of three made)
    // does not stop a rerun of the base stages: the manifest leaves it out
    // with a note; `gen-dataset manifest`, told every worker is done,
    // refuses and lists the missing shards.
    let partial = tmp.path().join("partial");
    std::fs::create_dir_all(&partial).unwrap();
    for (name, bytes) in &expected {
        let path = partial.join(name.trim_start_matches('/'));
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, bytes).unwrap();
    }
    std::fs::create_dir_all(partial.join("oracle_t_g")).unwrap();
    std::fs::copy(
        partial.join("grasps/shard-00000.json"),
        partial.join("oracle_t_g/shard-00000.json"),
    )
    .unwrap();
    let rerun = generate(&recipe, &partial, &[]);
    let stderr = String::from_utf8_lossy(&rerun.stderr);
    assert!(
        stderr.contains("left out") && stderr.contains("oracle_t_g: shards [1, 2]"),
        "{stderr}"
    );
    assert_eq!(dataset_files(&partial), expected, "the manifest as before");
    let stderr = run_err(gen_dataset().arg("manifest").arg(&partial));
    assert!(
        stderr.contains("not every shard is made yet")
            && stderr.contains("oracle_t_g: shards [1, 2]"),
        "{stderr}"
    );
    assert_eq!(dataset_files(&partial), expected, "nothing touched");

    // Verify passes; inspect prints and writes the object's files.
    let verify = run_ok(gen_dataset().arg("verify").arg(&reference));
    assert!(verify.contains("no problems"));
    let inspect_dir = tmp.path().join("inspect");
    let text = run_ok(
        gen_dataset()
            .arg("inspect")
            .arg(&reference)
            .args(["--object", "1", "--out"])
            .arg(&inspect_dir),
    );
    assert!(
        text.contains("object 1:") && text.contains("action 49:"),
        "{text}"
    );
    for f in ["vision.png", "touches.png", "mesh.ply", "ground_truth.ply"] {
        assert!(
            inspect_dir.join(format!("object_00001_{f}")).exists(),
            "{f}"
        );
    }
    let mesh = load_mesh(&inspect_dir.join("object_00001_mesh.ply")).unwrap();
    assert!(mesh.is_closed());
    let cloud = std::fs::read(inspect_dir.join("object_00001_ground_truth.ply")).unwrap();
    assert!(String::from_utf8_lossy(&cloud[..200]).contains("element vertex 500"));

    // Another recipe into the same folder is refused, nothing touched.
    let other = write_recipe(
        &tmp.path().join("other"),
        &sharded_recipe("tiny", 8, 3, 500),
    );
    let stderr = generate_err(&other, &reference, &[]);
    assert!(
        stderr.contains("holds a dataset of recipe") && stderr.contains("another --out"),
        "{stderr}"
    );
    assert_eq!(dataset_files(&reference), expected);
}

#[test]
fn corrupt_shards_and_a_wrong_manifest_are_reported_by_verify_and_the_reader() {
    let tmp = tempfile::tempdir().unwrap();
    let Generated { dataset: clean, .. } = generated(
        tmp.path(),
        &sharded_recipe("tiny", 7, 2, 500),
        "clean",
        &["--stage", "objects"],
    );
    let copy = |name: &str| {
        let dir = tmp.path().join(name);
        for (rel, bytes) in dataset_files(&clean) {
            let path = dir.join(rel);
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            std::fs::write(path, bytes).unwrap();
        }
        dir
    };
    let verify = |dir: &Path| {
        let out = gen_dataset().arg("verify").arg(dir).output().unwrap();
        assert!(
            !out.status.success(),
            "verify must fail on {}",
            dir.display()
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let shard = "objects/shard-00001.mcap";

    // Truncated shard.
    let truncated = copy("truncated");
    let bytes = std::fs::read(truncated.join(shard)).unwrap();
    std::fs::write(truncated.join(shard), &bytes[..bytes.len() * 2 / 3]).unwrap();
    let report = verify(&truncated);
    assert!(
        report.contains(shard) && report.contains("truncated or replaced"),
        "{report}"
    );
    assert!(report.contains("MCAP structure"), "{report}");
    let dataset = activetouch_shards::Dataset::open(&truncated).unwrap();
    assert!(dataset.object(0).is_ok(), "the other shard still reads");
    let e = dataset.object(1).unwrap_err().to_string();
    assert!(e.contains(shard) && e.contains("bytes"), "{e}");

    // One flipped byte in the middle of the data.
    let flipped = copy("flipped");
    let mut bytes = std::fs::read(flipped.join(shard)).unwrap();
    let at = bytes.len() / 2;
    bytes[at] ^= 0x40;
    std::fs::write(flipped.join(shard), &bytes).unwrap();
    let report = verify(&flipped);
    assert!(
        report.contains(shard) && report.contains("SHA-256"),
        "{report}"
    );
    let e = activetouch_shards::Dataset::open(&flipped)
        .unwrap()
        .object(1)
        .unwrap_err()
        .to_string();
    assert!(e.contains(shard) && e.contains("SHA-256"), "{e}");

    // A manifest that disagrees with the shards.
    let wrong = copy("wrong");
    let path = wrong.join("manifest.json");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut manifest: serde_json::Value = serde_json::from_str(&text).unwrap();
    manifest["stages"]["objects"][0]["messages"]["/object/ground_truth"] = 5.into();
    std::fs::write(&path, serde_json::to_string(&manifest).unwrap()).unwrap();
    let report = verify(&wrong);
    assert!(
        report.contains("objects/shard-00000.mcap")
            && report.contains("topic /object/ground_truth")
            && report.contains("1 messages, the manifest says 5"),
        "{report}"
    );
    // Not a manifest at all.
    std::fs::write(&path, "{").unwrap();
    let stderr = run_err(gen_dataset().arg("verify").arg(&wrong));
    assert!(
        stderr.contains("manifest.json") && stderr.contains("not a valid manifest"),
        "{stderr}"
    );
    let e = activetouch_shards::Dataset::open(&wrong)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("manifest.json"), "{e}");
}

#[test]
fn a_folder_of_user_meshes_is_normalised_and_bad_files_are_skipped_with_reasons() {
    let tmp = tempfile::tempdir().unwrap();
    let meshes = tmp.path().join("meshes");
    std::fs::create_dir_all(meshes.join("nested")).unwrap();
    obj::write_mesh(&meshes.join("a_sphere.obj"), &icosphere(3.0, 4)).unwrap();
    obj::write_mesh(&meshes.join("nested/b_small.obj"), &icosphere(0.01, 1)).unwrap();
    std::fs::write(meshes.join("c_broken.off"), "OFF\n4 1 0\n0 0 0\n1 0 0\n").unwrap();
    let mut open = icosphere(1.0, 2);
    open.triangles.pop();
    obj::write_mesh(&meshes.join("d_open.obj"), &open).unwrap();
    std::fs::write(meshes.join("notes.txt"), "not a mesh").unwrap();
    let recipe = write_recipe(
        tmp.path(),
        "name = \"mine\"\nseed = 1\n[objects]\nsource = \"folder\"\nfolder = \"meshes\"\ncount = 0\nground_truth_points = 500\n",
    );
    let out = tmp.path().join("out");
    let result = generate(&recipe, &out, &["--stage", "objects"]);
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(
        stderr.contains("c_broken.off") && stderr.contains("line"),
        "{stderr}"
    );
    assert!(
        stderr.contains("d_open.obj") && stderr.contains("not closed"),
        "{stderr}"
    );
    let dataset = activetouch_shards::Dataset::open(&out).unwrap();
    let manifest = dataset.manifest();
    // Ids follow the sorted paths: a_sphere 0, c_broken 1, d_open 2, nested/b_small 3.
    let skipped: Vec<u64> = manifest.skipped.iter().map(|s| s.id).collect();
    assert_eq!(skipped, [1, 2]);
    assert_eq!(
        manifest.splits.values().map(|v| v.len()).sum::<usize>(),
        2,
        "skipped objects are in no split"
    );
    let sphere = dataset.object(0).unwrap().mesh;
    assert!(sphere.vertex_count() <= 500 && sphere.vertex_count() > 400);
    assert!(sphere.is_closed());
    assert!((sphere.aabb().unwrap().longest_side() - 1.0 / 3.1).abs() < 1e-5);
    let small = dataset.object(3).unwrap();
    assert_eq!(
        small.mesh.vertex_count(),
        42,
        "already within budget: kept as is"
    );
    assert!(small.info.source_file.ends_with("b_small.obj"));
    let e = dataset.object(1).unwrap_err().to_string();
    assert!(e.contains("skipped") && e.contains("c_broken.off"), "{e}");

    // Asking for more objects than the folder has files is said.
    let recipe = write_recipe(
        &tmp.path().join("more"),
        &format!(
            "name = \"mine\"\nseed = 1\n[objects]\nsource = \"folder\"\nfolder = \"{}\"\ncount = 10\nground_truth_points = 500\n",
            meshes.display()
        ),
    );
    let result = generate(
        &recipe,
        &tmp.path().join("more/out"),
        &["--stage", "objects"],
    );
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(
        stderr.contains("warning")
            && stderr.contains("count = 10 but")
            && stderr.contains("holds 4 mesh files: the dataset has 4 objects"),
        "{stderr}"
    );
}

#[test]
fn a_bad_recipe_is_refused_with_the_file_and_the_field_named() {
    let tmp = tempfile::tempdir().unwrap();
    let recipe = write_recipe(
        tmp.path(),
        "name = \"x\"\nseed = 1\n[objects]\nvertex_budgett = 3\n",
    );
    let result = gen_dataset().arg("--recipe").arg(&recipe).output().unwrap();
    assert!(!result.status.success());
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(
        stderr.contains("recipe.toml") && stderr.contains("vertex_budgett"),
        "{stderr}"
    );

    let missing = gen_dataset()
        .args(["--recipe", "no/such/recipe.toml"])
        .output()
        .unwrap();
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("no/such/recipe.toml"));
}

#[test]
fn grasp_viewer_writes_one_objects_grasps_as_mcap() {
    let tmp = tempfile::tempdir().unwrap();
    let recipe = write_recipe(tmp.path(), &procedural_recipe("tiny", 5, 3));
    let out = tmp.path().join("viewer.mcap");
    let viewer = || {
        let mut c = gen_dataset();
        c.args(["grasp-viewer", "--recipe"]).arg(&recipe);
        c
    };
    let text = run_ok(viewer().args(["--object", "1", "--out"]).arg(&out));
    assert!(text.contains("middle:") && text.contains("touch"), "{text}");
    let bytes = std::fs::read(&out).unwrap();
    assert_eq!(&bytes[..8], b"\x89MCAP0\r\n", "an MCAP file");

    let missing = run_err(viewer().args(["--object", "7"]));
    assert!(missing.contains("object 7 does not exist"), "{missing}");
}

#[test]
fn preview_writes_the_vision_and_touch_sheets() {
    let tmp = tempfile::tempdir().unwrap();
    let recipe = write_recipe(tmp.path(), &procedural_recipe("tiny", 5, 4));
    let out = tmp.path().join("preview");
    let mut preview = gen_dataset();
    preview.args(["preview", "--recipe"]).arg(&recipe);
    let text = run_ok(preview.args(["--cpu", "--out"]).arg(&out));
    assert!(text.contains("renderer: CPU rasteriser"), "{text}");
    for name in ["vision_sheet.png", "touch_sheet_object_00000.png"] {
        let bytes = std::fs::read(out.join(name)).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{name} is a PNG");
    }
}
