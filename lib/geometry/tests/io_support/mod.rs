//! What the mesh-file tests share: the fixtures, the cube they hold, and
//! assertions on loaders' errors.
#![allow(dead_code)] // each test file uses some of them

use std::path::{Path, PathBuf};

use activetouch_geometry::io::load_mesh;
use activetouch_geometry::{MeshError, MeshProblem, MeshSource, TriMesh};

pub fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

/// The unit cube of the fixtures, in file order.
pub const CUBE: [[f32; 3]; 8] = [
    [0., 0., 0.],
    [1., 0., 0.],
    [1., 1., 0.],
    [0., 1., 0.],
    [0., 0., 1.],
    [1., 0., 1.],
    [1., 1., 1.],
    [0., 1., 1.],
];

/// Its quads (counter-clockwise seen from outside) fan-triangulated.
pub const CUBE_TRIANGLES: [[u32; 3]; 12] = [
    [0, 3, 2],
    [0, 2, 1],
    [4, 5, 6],
    [4, 6, 7],
    [0, 1, 5],
    [0, 5, 4],
    [3, 7, 6],
    [3, 6, 2],
    [0, 4, 7],
    [0, 7, 3],
    [1, 2, 6],
    [1, 6, 5],
];

/// A mesh as a sorted list of triangles given by corner positions, each
/// rotated (winding kept) to start at its smallest corner: equal for two
/// meshes with the same triangles whatever the vertex numbering.
pub fn canonical(mesh: &TriMesh) -> Vec<[[u32; 3]; 3]> {
    let mut tris: Vec<[[u32; 3]; 3]> = (0..mesh.triangle_count())
        .map(|t| {
            let c = mesh.triangle_corners(t).map(|p| p.map(f32::to_bits));
            let first = (0..3).min_by_key(|&k| c[k]).unwrap();
            [c[first], c[(first + 1) % 3], c[(first + 2) % 3]]
        })
        .collect();
    tris.sort();
    tris
}

pub fn expected_cube() -> TriMesh {
    TriMesh::new(CUBE.to_vec(), CUBE_TRIANGLES.to_vec())
}

pub fn sorted_positions(mesh: &TriMesh) -> Vec<[u32; 3]> {
    let mut p: Vec<[u32; 3]> = mesh.positions.iter().map(|p| p.map(f32::to_bits)).collect();
    p.sort();
    p
}

/// Checks what every loader must give for the cube fixtures.
pub fn assert_is_cube(mesh: &TriMesh) {
    assert_eq!(mesh.vertex_count(), 8);
    assert_eq!(mesh.triangle_count(), 12);
    assert!(mesh.is_closed(), "{:?}", mesh.edge_report());
    assert!((mesh.signed_volume() - 1.0).abs() < 1e-9, "wound inwards?");
    assert_eq!(sorted_positions(mesh), sorted_positions(&expected_cube()));
    assert_eq!(canonical(mesh), canonical(&expected_cube()));
}

pub fn assert_error(error: &MeshError, file_name: &str) {
    assert!(
        error.to_string().contains(file_name),
        "error does not name {file_name}: {error}"
    );
    assert_eq!(error.source, MeshSource::file(data(file_name)));
}

pub fn load_err(name: &str) -> MeshError {
    let e = load_mesh(&data(name)).expect_err(name);
    assert_error(&e, name);
    e
}

pub fn write_tmp(dir: &tempfile::TempDir, name: &str, contents: impl AsRef<[u8]>) -> PathBuf {
    let path = dir.path().join(name);
    std::fs::write(&path, contents).unwrap();
    path
}

pub fn parse_message(e: &MeshError) -> &str {
    match &e.problem {
        MeshProblem::Parse(m) => m,
        other => panic!("expected a parse error, got {other:?} ({e})"),
    }
}

/// Loading the fixture `name` fails with a parse error whose message
/// contains each of `fragments`.
pub fn assert_parse_error_says(name: &str, fragments: &[&str]) {
    let e = load_err(name);
    let message = parse_message(&e);
    for fragment in fragments {
        assert!(message.contains(fragment), "{fragment:?}: {message}");
    }
}

/// Each case (file name, contents, fragment), written into `dir`, fails to
/// load with a one-line parse error that contains the fragment, in an
/// error that names the file.
pub fn assert_parse_errors<C: AsRef<[u8]>>(
    cases: impl IntoIterator<Item = (&'static str, C, &'static str)>,
) {
    let dir = tempfile::tempdir().unwrap();
    for (name, contents, expected) in cases {
        let e = load_mesh(&write_tmp(&dir, name, contents)).expect_err(name);
        let message = parse_message(&e);
        assert!(message.contains(expected), "{name}: {message}");
        assert!(!message.contains('\n'), "{name}: {message}");
        assert!(e.to_string().contains(name), "{e}");
    }
}
