//! Mesh and point-cloud files.
//!
//! Reading: Wavefront OBJ, STL (ASCII and binary), PLY (ASCII and binary) and
//! OFF, chosen by the file's extension (case-insensitive). Writing: OBJ (text)
//! and PLY (binary little endian), for meshes and for point clouds.
//!
//! [`load_mesh`] is what consumers want: it parses, welds vertices with
//! bit-identical positions (STL stores every corner separately, OBJ splits
//! vertices at texture and normal seams) and validates the result, so that an
//! empty mesh, non-finite coordinates, out-of-range indices and degenerate
//! faces are reported with the file's name. The per-format `read` functions
//! in [`obj`], [`stl`], [`ply`] and [`off`] only parse: vertices come in the
//! file's order (OBJ: first-use order), polygons are fan-triangulated from
//! their first corner, and face winding is kept as in the file.
//!
//! Every error is a [`MeshError`] whose source is the file: failures to open,
//! read or write it are [`MeshProblem::Io`], malformed contents are
//! [`MeshProblem::Parse`].

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use crate::error::{MeshError, MeshProblem, MeshSource};
use crate::mesh::TriMesh;

pub mod obj;
pub mod off;
pub mod ply;
pub mod stl;

/// Reads a triangle mesh from an `.obj`, `.stl`, `.ply` or `.off` file (the
/// extension is matched case-insensitively), welds vertices with identical
/// positions and validates the mesh.
///
/// Errors name the file: [`MeshProblem::UnsupportedFormat`] for any other
/// extension, [`MeshProblem::Io`] when the file cannot be read,
/// [`MeshProblem::Parse`] for malformed contents, and the problems of
/// [`TriMesh::validate`] ([`MeshProblem::Empty`] for a file without faces,
/// such as a point-cloud PLY). Vertex and triangle numbers in validation errors
/// count in the file's order (triangles after fan triangulation; OBJ vertices
/// in first-use order).
pub fn load_mesh(path: &Path) -> Result<TriMesh, MeshError> {
    let raw = match extension(path).as_str() {
        "obj" => obj::read(path)?,
        "stl" => stl::read(path)?,
        "ply" => ply::read(path)?,
        "off" => off::read(path)?,
        other => return Err(unsupported(path, other)),
    };
    let source = MeshSource::file(path);
    // Validate before welding too: welding needs indices in range, and the
    // numbers in the error then refer to the file's own vertices.
    raw.validate(&source)?;
    let mesh = raw.welded();
    mesh.validate(&source)?;
    Ok(mesh)
}

/// Writes a triangle mesh to an `.obj` (text) or `.ply` (binary little endian)
/// file, chosen by the extension (case-insensitive). The mesh is written as
/// given (no welding or validation), except that every index must be in range.
pub fn write_mesh(path: &Path, mesh: &TriMesh) -> Result<(), MeshError> {
    match extension(path).as_str() {
        "obj" => obj::write_mesh(path, mesh),
        "ply" => ply::write_mesh(path, mesh),
        other => Err(unsupported(path, other)),
    }
}

/// Writes a point cloud (vertices only) to an `.obj` or `.ply` file, chosen by
/// the extension (case-insensitive).
pub fn write_points(path: &Path, points: &[[f32; 3]]) -> Result<(), MeshError> {
    match extension(path).as_str() {
        "obj" => obj::write_points(path, points),
        "ply" => ply::write_points(path, points),
        other => Err(unsupported(path, other)),
    }
}

/// The lower-cased extension of `path`, empty when there is none.
fn extension(path: &Path) -> String {
    path.extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default()
}

fn unsupported(path: &Path, ext: &str) -> MeshError {
    MeshError::new(
        MeshSource::file(path),
        MeshProblem::UnsupportedFormat(ext.to_string()),
    )
}

/// The largest mesh file read (bytes): a binary STL of 21 million
/// triangles; objects are simplified to about 500 vertices anyway.
pub const MAX_FILE_BYTES: u64 = 1 << 30;

/// The size of `path` in bytes, refused above [`MAX_FILE_BYTES`] (before
/// anything is read).
pub(crate) fn file_size(path: &Path) -> Result<u64, MeshError> {
    let len = std::fs::metadata(path)
        .map_err(|e| MeshError::io(path, &e))?
        .len();
    if len > MAX_FILE_BYTES {
        return Err(MeshError::parse(
            path,
            format!(
                "the file has {len} bytes, more than the {MAX_FILE_BYTES} a mesh file may have \
                 (simplify it first)"
            ),
        ));
    }
    Ok(len)
}

/// The whole file (at most [`MAX_FILE_BYTES`]), or an error naming it.
pub(crate) fn read_bytes(path: &Path) -> Result<Vec<u8>, MeshError> {
    file_size(path)?;
    std::fs::read(path).map_err(|e| MeshError::io(path, &e))
}

/// Creates `path` and hands a buffered writer to `body`; flushes at the end.
/// I/O errors name the file.
pub(crate) fn write_file(
    path: &Path,
    body: impl FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
) -> Result<(), MeshError> {
    let io_err = |e: std::io::Error| MeshError::io(path, &e);
    let file = File::create(path).map_err(io_err)?;
    let mut out = BufWriter::new(file);
    body(&mut out).map_err(io_err)?;
    out.flush().map_err(io_err)
}

/// Refuses to write a mesh whose indices point past its vertices (the file
/// could not be read back).
pub(crate) fn check_indices(path: &Path, mesh: &TriMesh) -> Result<(), MeshError> {
    let vertex_count = mesh.positions.len();
    for (triangle, tri) in mesh.triangles.iter().enumerate() {
        if let Some(&index) = tri.iter().find(|&&i| i as usize >= vertex_count) {
            return Err(MeshError::new(
                MeshSource::file(path),
                MeshProblem::IndexOutOfRange {
                    triangle,
                    index,
                    vertex_count,
                },
            ));
        }
    }
    Ok(())
}

/// Appends the fan triangulation of a polygon, (c0, c1, c2), (c0, c2, c3), …,
/// keeping the polygon's winding. The caller ensures at least three corners.
pub(crate) fn push_fan(corners: &[u32], triangles: &mut Vec<[u32; 3]>) {
    let first = corners[0];
    triangles.extend(corners[1..].windows(2).map(|w| [first, w[0], w[1]]));
}
