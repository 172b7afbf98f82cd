//! End-to-end: `gen-dataset objects` on small recipes, as a user runs it.

use std::path::Path;
use std::process::Command;

use activetouch_geometry::io::{load_mesh, obj, ply};
use activetouch_geometry::primitives::icosphere;

fn gen_dataset() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gen-dataset"))
}

fn write_recipe(dir: &Path, body: &str) -> std::path::PathBuf {
    let path = dir.join("recipe.toml");
    std::fs::write(&path, body).unwrap();
    path
}

fn read_dir_bytes(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .map(|p| {
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect();
    files.sort();
    files
}

#[test]
fn objects_stage_writes_closed_meshes_and_clouds_deterministically() {
    let tmp = tempfile::tempdir().unwrap();
    let recipe = write_recipe(
        tmp.path(),
        "name = \"tiny\"\nseed = 5\n[objects]\ncount = 6\nground_truth_points = 3000\n",
    );
    let mut outputs = Vec::new();
    for (run, threads) in [("a", "1"), ("b", "2")] {
        let out = tmp.path().join(run);
        let result = gen_dataset()
            .args(["objects", "--recipe"])
            .arg(&recipe)
            .arg("--out")
            .arg(&out)
            .args(["--threads", threads])
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&result.stdout);
        let stderr = String::from_utf8_lossy(&result.stderr);
        assert!(result.status.success(), "{stdout}\n{stderr}");
        assert!(stdout.contains("objects: 6 written, 0 skipped"), "{stdout}");
        // Not a terminal: plain progress lines, no bar.
        assert!(stderr.contains("objects: 6/6 objects"), "{stderr}");
        outputs.push(out);
    }
    let objects = outputs[0].join("objects");
    let index: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(objects.join("objects.json")).unwrap())
            .unwrap();
    assert_eq!(index["objects"].as_array().unwrap().len(), 6);
    for id in 0..6 {
        let mesh = load_mesh(&objects.join(format!("object_{id:05}.obj"))).unwrap();
        assert!(mesh.is_closed());
        assert!(mesh.vertex_count() <= 500);
        assert!((mesh.aabb().unwrap().longest_side() - 0.5).abs() < 1e-5);
        let cloud = ply::read(&objects.join(format!("object_{id:05}_ground_truth.ply"))).unwrap();
        assert_eq!(cloud.positions.len(), 3000);
        assert!(cloud.triangles.is_empty());
    }
    assert!(
        !read_dir_bytes(&objects)
            .iter()
            .any(|(n, _)| n.ends_with(".tmp"))
    );
    // Same recipe and seed, 1 vs 2 threads: identical bytes.
    assert_eq!(
        read_dir_bytes(&objects),
        read_dir_bytes(&outputs[1].join("objects"))
    );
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
    let result = gen_dataset()
        .args(["objects", "--recipe"])
        .arg(&recipe)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&result.stdout);
    assert!(result.status.success(), "{stdout}");
    assert!(stdout.contains("objects: 2 written, 2 skipped"), "{stdout}");
    assert!(
        stdout.contains("c_broken.off") && stdout.contains("line"),
        "{stdout}"
    );
    assert!(
        stdout.contains("d_open.obj") && stdout.contains("not closed"),
        "{stdout}"
    );
    let sphere = load_mesh(&out.join("objects/object_00000.obj")).unwrap();
    assert!(sphere.vertex_count() <= 500 && sphere.vertex_count() > 400);
    assert!(sphere.is_closed());
    assert!((sphere.aabb().unwrap().longest_side() - 0.5).abs() < 1e-5);
    // Ids follow the sorted paths: a_sphere 0, c_broken 1, d_open 2, nested/b_small 3.
    let small = load_mesh(&out.join("objects/object_00003.obj")).unwrap();
    assert_eq!(
        small.vertex_count(),
        42,
        "already within budget: kept as is"
    );
}

#[test]
fn a_bad_recipe_is_refused_with_the_file_and_the_field_named() {
    let tmp = tempfile::tempdir().unwrap();
    let recipe = write_recipe(
        tmp.path(),
        "name = \"x\"\nseed = 1\n[objects]\nvertex_budgett = 3\n",
    );
    let result = gen_dataset()
        .args(["objects", "--recipe"])
        .arg(&recipe)
        .output()
        .unwrap();
    assert!(!result.status.success());
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(
        stderr.contains("recipe.toml") && stderr.contains("vertex_budgett"),
        "{stderr}"
    );

    let missing = gen_dataset()
        .args(["objects", "--recipe", "no/such/recipe.toml"])
        .output()
        .unwrap();
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("no/such/recipe.toml"));
}

#[test]
fn grasp_viewer_writes_one_objects_grasps_as_mcap() {
    let tmp = tempfile::tempdir().unwrap();
    let recipe = write_recipe(
        tmp.path(),
        "name = \"tiny\"\nseed = 5\n[objects]\ncount = 3\n",
    );
    let out = tmp.path().join("viewer.mcap");
    let result = gen_dataset()
        .args(["grasp-viewer", "--recipe"])
        .arg(&recipe)
        .args(["--object", "1", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&result.stdout);
    assert!(
        result.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&result.stderr)
    );
    assert!(
        stdout.contains("middle:") && stdout.contains("touch"),
        "{stdout}"
    );
    let bytes = std::fs::read(&out).unwrap();
    assert_eq!(&bytes[..8], b"\x89MCAP0\r\n", "an MCAP file");

    let missing = gen_dataset()
        .args(["grasp-viewer", "--recipe"])
        .arg(&recipe)
        .args(["--object", "7"])
        .output()
        .unwrap();
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("object 7 does not exist"));
}

#[test]
fn preview_writes_the_vision_and_touch_sheets() {
    let tmp = tempfile::tempdir().unwrap();
    let recipe = write_recipe(
        tmp.path(),
        "name = \"tiny\"\nseed = 5\n[objects]\ncount = 4\n",
    );
    let out = tmp.path().join("preview");
    let result = gen_dataset()
        .args(["preview", "--recipe"])
        .arg(&recipe)
        .args(["--cpu", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(result.status.success(), "{stderr}");
    assert!(stderr.contains("renderer: CPU ray casting"), "{stderr}");
    for name in ["vision_sheet.png", "touch_sheet_object_00000.png"] {
        let bytes = std::fs::read(out.join(name)).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{name} is a PNG");
    }
}
