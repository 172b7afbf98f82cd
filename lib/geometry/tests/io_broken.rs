//! Broken mesh files: every loader's errors name the file and the problem.

use activetouch_geometry::MeshProblem;
use activetouch_geometry::io::{self, load_mesh};

mod io_support;
use io_support::*;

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
    assert_parse_errors(cases);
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
    assert_parse_errors(cases);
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
    assert_parse_errors(cases);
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
