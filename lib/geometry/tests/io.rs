//! Mesh and point-cloud files: loaders on hand-written fixtures (tests/data)
//! and writer round trips (broken files: `io_broken.rs`).

use activetouch_geometry::io::{self, load_mesh, write_mesh, write_points};
use activetouch_geometry::{MeshProblem, MeshSource, TriMesh};

mod io_support;
use io_support::*;

// ---------------------------------------------------------------- loaders

#[test]
fn every_format_loads_the_cube() {
    for name in [
        "cube.obj",
        "cube_ascii.stl",
        "cube_binary.stl",
        "cube_ascii.ply",
        "cube_binary.ply",
        "cube.off",
    ] {
        let mesh = load_mesh(&data(name)).unwrap_or_else(|e| panic!("{e}"));
        assert_is_cube(&mesh);
    }
}

#[test]
fn obj_merges_objects_and_splits_at_seams() {
    let raw = io::obj::read(&data("cube.obj")).unwrap();
    // Each object has 12 distinct (position, uv, normal) corners; the polyline
    // `l 1 7 3` is not a triangle.
    assert_eq!(raw.vertex_count(), 24);
    assert_eq!(raw.triangle_count(), 12);
    assert!(!raw.is_closed());
    // Both objects' indices point into their own vertices.
    assert!(raw.triangles[..6].iter().flatten().all(|&i| i < 12));
    assert!(
        raw.triangles[6..]
            .iter()
            .flatten()
            .all(|&i| (12..24).contains(&i))
    );
    assert_eq!(canonical(&raw), canonical(&expected_cube()));
    assert_is_cube(&raw.welded());
}

#[test]
fn ply_and_off_keep_file_order() {
    for name in ["cube_ascii.ply", "cube_binary.ply", "cube.off"] {
        let raw = match name.rsplit('.').next() {
            Some("ply") => io::ply::read(&data(name)),
            _ => io::off::read(&data(name)),
        }
        .unwrap();
        assert_eq!(raw, expected_cube(), "{name}");
    }
}

#[test]
fn stl_readers_index_the_corners() {
    for name in ["cube_ascii.stl", "cube_binary.stl"] {
        let raw = io::stl::read(&data(name)).unwrap();
        assert_eq!(raw.vertex_count(), 8, "{name}");
        assert_eq!(canonical(&raw), canonical(&expected_cube()), "{name}");
    }
}

#[test]
fn extension_is_case_insensitive() {
    let dir = tempfile::tempdir().unwrap();
    for (fixture, name) in [("cube.off", "CUBE.OFF"), ("cube_binary.stl", "Cube.Stl")] {
        let path = write_tmp(&dir, name, std::fs::read(data(fixture)).unwrap());
        assert_is_cube(&load_mesh(&path).unwrap());
    }
}

#[test]
fn unknown_extension_is_unsupported() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_tmp(&dir, "cube.xyz", "0 0 0\n");
    let e = load_mesh(&path).unwrap_err();
    assert_eq!(e.problem, MeshProblem::UnsupportedFormat("xyz".into()));
    assert!(e.to_string().contains("cube.xyz"), "{e}");
    let e = load_mesh(&dir.path().join("no_extension")).unwrap_err();
    assert_eq!(e.problem, MeshProblem::UnsupportedFormat(String::new()));
    for e in [
        write_mesh(&dir.path().join("out.stl"), &expected_cube()).unwrap_err(),
        write_points(&dir.path().join("out.off"), &CUBE).unwrap_err(),
    ] {
        assert!(
            matches!(e.problem, MeshProblem::UnsupportedFormat(_)),
            "{e}"
        );
    }
}

#[test]
fn missing_file_is_an_io_error() {
    for name in ["missing.obj", "missing.stl", "missing.ply", "missing.off"] {
        let e = load_err(name);
        assert!(matches!(e.problem, MeshProblem::Io(_)), "{e}");
    }
}

// ----------------------------------------------------------------- writers

/// A tetrahedron with awkward coordinates: f32 values must survive text.
fn awkward_tetrahedron() -> TriMesh {
    TriMesh::new(
        vec![
            [0.1, -1.0 / 3.0, 1e-7],
            [12345.679, 0.1, -2.5e-3],
            [0.1, 7.0e5, f32::MIN_POSITIVE],
            [-3.0e-2, 0.2, 9.876_543],
        ],
        vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
    )
}

#[test]
fn mesh_writers_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let cube = load_mesh(&data("cube.obj")).unwrap();
    let mut tet = awkward_tetrahedron();
    if tet.signed_volume() < 0.0 {
        for t in &mut tet.triangles {
            t.swap(1, 2);
        }
    }
    // Vertices in first-use order, as welding (load_mesh) and tobj number them.
    let tet = tet.welded();
    tet.validate(&MeshSource::generated("tet")).unwrap();
    for (label, mesh) in [("cube", &cube), ("tet", &tet)] {
        for ext in ["obj", "ply", "PLY"] {
            let path = dir.path().join(format!("{label}.{ext}"));
            write_mesh(&path, mesh).unwrap();
            assert_eq!(&load_mesh(&path).unwrap(), mesh, "{label}.{ext}");
            let raw = if ext == "obj" {
                io::obj::read(&path)
            } else {
                io::ply::read(&path)
            }
            .unwrap();
            assert_eq!(&raw, mesh, "{label}.{ext}");
        }
    }
}

#[test]
fn ply_writer_keeps_vertex_order_and_unused_vertices() {
    let dir = tempfile::tempdir().unwrap();
    let mut mesh = expected_cube();
    mesh.positions.push([5.0, 5.0, 5.0]); // unused
    mesh.triangles.reverse();
    let path = dir.path().join("out.ply");
    io::ply::write_mesh(&path, &mesh).unwrap();
    assert_eq!(io::ply::read(&path).unwrap(), mesh);
    let bytes = std::fs::read(&path).unwrap();
    let text = String::from_utf8_lossy(&bytes);
    assert!(
        text.starts_with("ply\nformat binary_little_endian 1.0\n"),
        "{text}"
    );
    assert!(text.contains("element vertex 9\n"), "{text}");
    assert!(text.contains("element face 12\nproperty list uchar int vertex_indices\n"));
}

#[test]
fn obj_writer_writes_plain_text() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("tet.obj");
    write_mesh(&path, &awkward_tetrahedron()).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert!(lines[0].starts_with('#'));
    assert_eq!(lines[1], "v 0.1 -0.33333334 0.0000001");
    assert_eq!(lines[5], "f 1 3 2");
    assert_eq!(lines.len(), 1 + 4 + 4);
}

#[test]
fn writers_refuse_out_of_range_indices() {
    let dir = tempfile::tempdir().unwrap();
    let mut mesh = expected_cube();
    mesh.triangles[5] = [0, 1, 8];
    for name in ["bad.obj", "bad.ply"] {
        let path = dir.path().join(name);
        let e = write_mesh(&path, &mesh).unwrap_err();
        assert_eq!(
            e.problem,
            MeshProblem::IndexOutOfRange {
                triangle: 5,
                index: 8,
                vertex_count: 8
            }
        );
        assert!(e.to_string().contains(name), "{e}");
        assert!(!path.exists());
    }
}

#[test]
fn writing_into_a_missing_folder_is_an_io_error() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["mesh.obj", "mesh.ply"] {
        let path = dir.path().join("missing").join(name);
        let e = write_mesh(&path, &expected_cube()).unwrap_err();
        assert!(matches!(e.problem, MeshProblem::Io(_)), "{e}");
        assert!(e.to_string().contains(name), "{e}");
        let e = write_points(&path, &CUBE).unwrap_err();
        assert!(matches!(e.problem, MeshProblem::Io(_)), "{e}");
    }
}

#[test]
fn point_writers() {
    let dir = tempfile::tempdir().unwrap();
    let points: Vec<[f32; 3]> = (0..100)
        .map(|i| {
            let t = i as f32 * 0.37;
            [t.sin(), t.cos() * 1e-3, t * 1234.5]
        })
        .collect();

    let ply = dir.path().join("cloud.ply");
    write_points(&ply, &points).unwrap();
    let read = io::ply::read(&ply).unwrap();
    assert_eq!(read.positions, points);
    assert!(read.triangles.is_empty());
    let e = load_mesh(&ply).unwrap_err();
    assert_eq!(
        e.problem,
        MeshProblem::Empty {
            vertices: 100,
            triangles: 0
        }
    );

    let obj = dir.path().join("cloud.obj");
    write_points(&obj, &points).unwrap();
    let text = std::fs::read_to_string(&obj).unwrap();
    let read: Vec<[f32; 3]> = text
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| {
            let mut words = l.split_whitespace();
            assert_eq!(words.next(), Some("v"));
            let p: Vec<f32> = words.map(|w| w.parse().unwrap()).collect();
            [p[0], p[1], p[2]]
        })
        .collect();
    assert_eq!(read, points);

    // An empty cloud is a valid file with no points.
    let empty = dir.path().join("empty.ply");
    io::ply::write_points(&empty, &[]).unwrap();
    assert_eq!(io::ply::read(&empty).unwrap(), TriMesh::default());
}
