//! Mesh and point-cloud files: loaders on hand-written fixtures (tests/data),
//! their errors on broken files, and writer round trips.

use std::path::{Path, PathBuf};

use activetouch_geometry::io::{self, load_mesh, write_mesh, write_points};
use activetouch_geometry::{MeshError, MeshProblem, MeshSource, TriMesh};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

/// The unit cube of the fixtures, in file order.
const CUBE: [[f32; 3]; 8] = [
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
const CUBE_TRIANGLES: [[u32; 3]; 12] = [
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
fn canonical(mesh: &TriMesh) -> Vec<[[u32; 3]; 3]> {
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

fn expected_cube() -> TriMesh {
    TriMesh::new(CUBE.to_vec(), CUBE_TRIANGLES.to_vec())
}

fn sorted_positions(mesh: &TriMesh) -> Vec<[u32; 3]> {
    let mut p: Vec<[u32; 3]> = mesh.positions.iter().map(|p| p.map(f32::to_bits)).collect();
    p.sort();
    p
}

/// Checks what every loader must give for the cube fixtures.
fn assert_is_cube(mesh: &TriMesh) {
    assert_eq!(mesh.vertex_count(), 8);
    assert_eq!(mesh.triangle_count(), 12);
    assert!(mesh.is_closed(), "{:?}", mesh.edge_report());
    assert!((mesh.signed_volume() - 1.0).abs() < 1e-9, "wound inwards?");
    assert_eq!(sorted_positions(mesh), sorted_positions(&expected_cube()));
    assert_eq!(canonical(mesh), canonical(&expected_cube()));
}

fn assert_error(error: &MeshError, file_name: &str) {
    assert!(
        error.to_string().contains(file_name),
        "error does not name {file_name}: {error}"
    );
    assert_eq!(error.source, MeshSource::file(data(file_name)));
}

fn load_err(name: &str) -> MeshError {
    let e = load_mesh(&data(name)).expect_err(name);
    assert_error(&e, name);
    e
}

fn write_tmp(dir: &tempfile::TempDir, name: &str, contents: impl AsRef<[u8]>) -> PathBuf {
    let path = dir.path().join(name);
    std::fs::write(&path, contents).unwrap();
    path
}

fn parse_message(e: &MeshError) -> &str {
    match &e.problem {
        MeshProblem::Parse(m) => m,
        other => panic!("expected a parse error, got {other:?} ({e})"),
    }
}

/// Loading the fixture `name` fails with a parse error whose message
/// contains each of `fragments`.
fn assert_parse_error_says(name: &str, fragments: &[&str]) {
    let e = load_err(name);
    let message = parse_message(&e);
    for fragment in fragments {
        assert!(message.contains(fragment), "{fragment:?}: {message}");
    }
}

/// Each case (file name, contents, fragment), written into `dir`, fails to
/// load with a one-line parse error that contains the fragment, in an
/// error that names the file.
fn assert_parse_errors<C: AsRef<[u8]>>(
    dir: &tempfile::TempDir,
    cases: impl IntoIterator<Item = (&'static str, C, &'static str)>,
) {
    for (name, contents, expected) in cases {
        let e = load_mesh(&write_tmp(dir, name, contents)).expect_err(name);
        let message = parse_message(&e);
        assert!(message.contains(expected), "{name}: {message}");
        assert!(!message.contains('\n'), "{name}: {message}");
        assert!(e.to_string().contains(name), "{e}");
    }
}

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

// ---------------------------------------------------------- broken files

#[test]
fn truncated_binary_stl_is_a_parse_error() {
    assert_parse_error_says("broken_truncated.stl", &["truncated", "12 triangles"]);
}

#[test]
fn ply_face_index_out_of_range() {
    let e = load_err("broken_index.ply");
    assert_eq!(
        e.problem,
        MeshProblem::IndexOutOfRange {
            triangle: 3,
            index: 4,
            vertex_count: 4
        }
    );
}

#[test]
fn off_with_too_few_vertices() {
    assert_parse_error_says(
        "broken_few_vertices.off",
        &["8 vertices", "after 5", "line 8"],
    );
}

#[test]
fn obj_with_nan_coordinate() {
    let e = load_err("broken_nan.obj");
    assert!(
        matches!(e.problem, MeshProblem::NonFiniteVertex { position, .. } if position[1].is_nan()),
        "{e}"
    );
}

#[test]
fn degenerate_faces_are_rejected() {
    let e = load_err("broken_degenerate.off");
    assert!(
        matches!(
            e.problem,
            MeshProblem::DegenerateTriangle {
                triangle: 4,
                indices: [0, 1, 4],
                why: "zero area"
            }
        ),
        "{e}"
    );

    let dir = tempfile::tempdir().unwrap();
    let path = write_tmp(
        &dir,
        "repeated.obj",
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 4\nf 2 3 4\n",
    );
    let e = load_mesh(&path).unwrap_err();
    assert!(
        matches!(
            e.problem,
            MeshProblem::DegenerateTriangle {
                triangle: 2,
                why: "a vertex is repeated",
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("repeated.obj"), "{e}");
}

#[test]
fn point_cloud_ply_is_not_a_mesh() {
    let raw = io::ply::read(&data("points.ply")).unwrap();
    assert_eq!(raw.vertex_count(), 5);
    assert_eq!(raw.triangle_count(), 0);
    assert_eq!(raw.positions[4], [0.25, 0.25, 0.25]);
    let e = load_err("points.ply");
    assert_eq!(
        e.problem,
        MeshProblem::Empty {
            vertices: 5,
            triangles: 0
        }
    );
}

#[test]
fn garbage_is_rejected_by_every_loader() {
    let dir = tempfile::tempdir().unwrap();
    let text = "This is not a mesh file at all.\nJust some text, 1 2 3.\n";
    let binary: Vec<u8> = (0u32..300).map(|i| (i * 7919 % 251) as u8).collect();
    for (name, contents) in [
        ("text.stl", text.as_bytes()),
        ("text.ply", text.as_bytes()),
        ("text.off", text.as_bytes()),
        ("binary.stl", &binary[..]),
        ("binary.ply", &binary[..]),
        ("binary.off", &binary[..]),
        ("binary.obj", &binary[..]),
        ("empty.stl", b""),
        ("empty.ply", b""),
        ("empty.off", b""),
    ] {
        let path = write_tmp(&dir, name, contents);
        let e = load_mesh(&path).expect_err(name);
        assert!(matches!(e.problem, MeshProblem::Parse(_)), "{name}: {e}");
        assert!(e.to_string().contains(name), "{e}");
    }
    // tobj skips lines it does not know: text and empty files read as empty.
    for (name, contents) in [("text.obj", text), ("empty.obj", "")] {
        let path = write_tmp(&dir, name, contents);
        let e = load_mesh(&path).expect_err(name);
        assert!(
            matches!(e.problem, MeshProblem::Empty { .. }),
            "{name}: {e}"
        );
    }
}

#[test]
fn obj_parse_errors_name_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("coordinate.obj", "v 0 0 0\nv 1 0 zero\n", "line 2"),
        (
            "face.obj",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\n\nf 1 2 x\n",
            "line 5",
        ),
        ("no_newline.obj", "v 0 0 0\nv 1", "line 2"),
        (
            "bounds.obj",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n",
            "line 4: face corner `9` refers to vertex 9, which does not exist (the file has 3 \
             vertices, 3 before this line)",
        ),
        ("zero.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", "line 4"),
        // Indices that tobj would overflow on.
        (
            "relative.obj",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/-5 2/1 3/1\n",
            "line 5: face corner `1/-5` refers to texture coordinate -5",
        ),
        (
            "huge.obj",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//9223372036854775807 2//1 3//1\n",
            "refers to normal 9223372036854775807",
        ),
        // Forward references are fine.
        // (see obj_forward_and_relative_references)
    ];
    assert_parse_errors(&dir, cases);
}

/// Hostile files are refused before they are read whole: a binary STL
/// much longer than its header's triangle count (a sparse or damaged
/// file), any mesh file over 1 GiB; coordinates that overflow the area
/// arithmetic are named as out of range, not as a degenerate triangle.
#[test]
fn oversized_files_and_huge_coordinates_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let sparse = |name: &str, len: u64| {
        let path = dir.path().join(name);
        let f = std::fs::File::create(&path).unwrap();
        f.set_len(len).unwrap();
        path
    };
    let e = load_mesh(&sparse("zeros.stl", 10 << 20)).unwrap_err();
    assert!(
        parse_message(&e).contains(
            "not a binary STL: the header announces 0 triangles (84 bytes) but the file has \
             10485760 bytes"
        ),
        "{e}"
    );
    for name in ["huge.stl", "huge.obj", "huge.ply", "huge.off"] {
        let e = load_mesh(&sparse(name, 2 << 30)).unwrap_err();
        assert!(
            parse_message(&e).contains("the file has 2147483648 bytes, more than the 1073741824"),
            "{name}: {e}"
        );
    }
    let text = "v 0 0 0\nv 1e38 0 0\nv 0 1e38 0\nv 0 0 1e38\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";
    let e = load_mesh(&write_tmp(&dir, "far.obj", text)).unwrap_err();
    assert!(
        matches!(e.problem, MeshProblem::OutOfRangeVertex { vertex: 1, .. }),
        "{e}"
    );
    assert!(e.to_string().contains("out of range"), "{e}");
}

#[test]
fn obj_forward_and_relative_references() {
    let dir = tempfile::tempdir().unwrap();
    let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -1 -2\nf 1 2 4\nv 0 0 1\nf 1 4 3\nf -3 -2 -1\n";
    let mesh = load_mesh(&write_tmp(&dir, "refs.obj", text)).unwrap();
    assert!(mesh.is_closed());
    assert!((mesh.signed_volume() - 1.0 / 6.0).abs() < 1e-9);
}

#[test]
fn off_parse_errors_name_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let tet_vertices = "0 0 0\n1 0 0\n0 1 0\n0 0 1\n";
    let cases = [
        (
            "no_header.off",
            "4 4 6\n0 0 0\n".to_string(),
            "line 1: expected the header `OFF`",
        ),
        (
            "bad_counts.off",
            "OFF\n# comment\n4 four 6\n".to_string(),
            "line 3: expected the counts",
        ),
        (
            "many_counts.off",
            "OFF\n4 4 6 1\n".to_string(),
            "line 2: expected the counts",
        ),
        (
            "no_counts.off",
            "OFF\n# nothing else\n".to_string(),
            "ends after the header",
        ),
        (
            "few_faces.off",
            format!("OFF\n4 4 6\n{tet_vertices}3 0 2 1\n"),
            "announces 4 faces but the file ends after 1",
        ),
        (
            "word.off",
            "OFF\n4 4 6\n0 0 0\n1 zero 0\n".to_string(),
            "line 4: vertex 1: `zero` is not a number",
        ),
        (
            "short_vertex.off",
            "OFF\n4 4 6\n0 0\n".to_string(),
            "line 3: vertex 0 needs 3",
        ),
        (
            "index.off",
            format!("OFF\n4 1 6\n{tet_vertices}3 0 -2 1\n"),
            "line 7: face 0: `-2` is not a vertex index",
        ),
        (
            "short_face.off",
            format!("OFF\n4 1 6\n{tet_vertices}4 0 2 1\n"),
            "line 7: face 0 announces 4 corners but lists 3",
        ),
        (
            "edge.off",
            format!("OFF\n4 1 6\n{tet_vertices}2 0 2\n"),
            "line 7: face 0 has 2 corners",
        ),
        ("binary.off", "OFF BINARY\n".to_string(), "binary OFF"),
    ];
    assert_parse_errors(&dir, cases);
}

#[test]
fn off_variants() {
    let dir = tempfile::tempdir().unwrap();
    let cube = std::fs::read_to_string(data("cube.off")).unwrap();
    // Counts on the header line.
    let inline = cube
        .replacen("8 6 12\n", "", 1)
        .replacen("OFF\n", "OFF 8 6 12\n", 1);
    assert!(inline.starts_with("OFF 8 6 12\n#"));
    let path = write_tmp(&dir, "inline.off", &inline);
    assert_eq!(io::off::read(&path).unwrap(), expected_cube());
    // Leading comments, no edge count, colours after vertices and faces.
    let mut coloured = String::from("# a coloured cube\n\nCOFF\n8 6\n");
    for p in CUBE {
        coloured += &format!("{} {} {} 255 0 0 255\n", p[0], p[1], p[2]);
    }
    for quad in [
        [0, 3, 2, 1],
        [4, 5, 6, 7],
        [0, 1, 5, 4],
        [3, 7, 6, 2],
        [0, 4, 7, 3],
        [1, 2, 6, 5],
    ] {
        coloured += &format!(
            "4 {} {} {} {} 0.5 0.5 0.5\n",
            quad[0], quad[1], quad[2], quad[3]
        );
    }
    let path = write_tmp(&dir, "coloured.off", &coloured);
    assert_eq!(io::off::read(&path).unwrap(), expected_cube());
}

#[test]
fn ply_header_errors() {
    let dir = tempfile::tempdir().unwrap();
    let head = "ply\nformat ascii 1.0\n";
    let cases = [
        (
            "float_list.ply",
            format!(
                "{head}element vertex 3\nproperty float x\nproperty float y\nproperty float z\n\
                 element face 1\nproperty list uchar float vertex_indices\nend_header\n\
                 0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"
            ),
            "list of floats",
        ),
        (
            "no_z.ply",
            format!(
                "{head}element vertex 1\nproperty float x\nproperty float y\nend_header\n0 0\n"
            ),
            "no `z` property",
        ),
        (
            "no_indices.ply",
            format!(
                "{head}element vertex 1\nproperty float x\nproperty float y\nproperty float z\n\
                 element face 1\nproperty list uchar int corners\nend_header\n0 0 0\n1 0\n"
            ),
            "no `vertex_indices` or `vertex_index`",
        ),
        (
            "no_vertex.ply",
            format!("{head}end_header\n"),
            "no `vertex` element",
        ),
        (
            "huge_count.ply",
            format!("{head}element vertex 123456789012345678901234567890\nend_header\n"),
            // (ply-rs-bw refuses a count that does not fit a u64.)
            "Line 3: Invalid element",
        ),
        (
            "short_payload.ply",
            format!(
                "{head}element vertex 3\nproperty float x\nproperty float y\nproperty float z\n\
                 end_header\n0 0 0\n1 0 0\n"
            ),
            "truncated?): ",
        ),
        (
            "two_corners.ply",
            format!(
                "{head}element vertex 2\nproperty float x\nproperty float y\nproperty float z\n\
                 element face 1\nproperty list uchar int vertex_indices\nend_header\n\
                 0 0 0\n1 0 0\n2 0 1\n"
            ),
            "face 0 has 2 corners",
        ),
    ];
    assert_parse_errors(&dir, cases);
}

#[test]
fn truncated_binary_ply_is_a_parse_error() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(data("cube_binary.ply")).unwrap();
    let path = write_tmp(&dir, "cut.ply", &bytes[..bytes.len() - 10]);
    let e = load_mesh(&path).unwrap_err();
    assert!(parse_message(&e).contains("truncated"), "{e}");
}

#[test]
fn stl_header_quirks() {
    let dir = tempfile::tempdir().unwrap();
    // A binary STL whose header starts with "solid " (stl_io alone would read
    // it as ASCII).
    let mut binary = std::fs::read(data("cube_binary.stl")).unwrap();
    binary[..12].copy_from_slice(b"solid cube  ");
    let path = write_tmp(&dir, "solid_header.stl", &binary);
    assert_is_cube(&load_mesh(&path).unwrap());
    // The same with trailing bytes after the triangles.
    binary.extend_from_slice(b"\0\0\0\0");
    let path = write_tmp(&dir, "solid_header_padded.stl", &binary);
    assert_is_cube(&load_mesh(&path).unwrap());
    // An ASCII STL whose first line is a bare `solid`.
    let ascii = std::fs::read_to_string(data("cube_ascii.stl")).unwrap();
    let path = write_tmp(
        &dir,
        "bare_solid.stl",
        ascii.replacen("solid cube", "solid", 1),
    );
    assert_is_cube(&load_mesh(&path).unwrap());
    // A broken ASCII STL is reported as ASCII.
    let path = write_tmp(
        &dir,
        "bad_ascii.stl",
        ascii.replacen("vertex 0 0 0", "vertex 0 0", 1),
    );
    let e = load_mesh(&path).unwrap_err();
    assert!(parse_message(&e).contains("ASCII"), "{e}");
    // A binary STL without triangles is empty.
    let mut empty = vec![0u8; 84];
    empty[..5].copy_from_slice(b"empty");
    let e = load_mesh(&write_tmp(&dir, "empty_binary.stl", &empty)).unwrap_err();
    assert!(matches!(e.problem, MeshProblem::Empty { .. }), "{e}");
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
