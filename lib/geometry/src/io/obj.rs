//! Wavefront OBJ, read with `tobj` and written as plain text.
//!
//! Reading triangulates polygons (fans from the first corner), builds a single
//! index (a position used with different texture coordinates or normals
//! becomes several vertices; [`super::load_mesh`] welds them again) and merges
//! all objects and groups into one mesh. Materials are ignored: a missing
//! `.mtl` file is not an error. Points (`p`, one-corner `f`) and lines (`l`,
//! two-corner `f`) are skipped; so are polylines, which `tobj` would otherwise
//! read as polygons. Vertices that no face uses are dropped.

use std::io::Write;
use std::path::Path;

use crate::error::MeshError;
use crate::mesh::TriMesh;

/// Parses an OBJ file into one mesh (no welding or validation).
pub fn read(path: &Path) -> Result<TriMesh, MeshError> {
    let data = super::read_bytes(path)?;
    parse(data).map_err(|message| MeshError::parse(path, message))
}

fn parse(mut data: Vec<u8>) -> Result<TriMesh, String> {
    skip_polylines(&mut data);
    check_face_indices(&data)?;
    // The update fills fields that exist only with tobj's `merging` and
    // `reordering` features (another crate could turn them on).
    #[allow(clippy::needless_update)]
    let options = tobj::LoadOptions {
        triangulate: true,
        single_index: true,
        ignore_points: true,
        ignore_lines: true,
        ..Default::default()
    };
    let mut rest: &[u8] = &data;
    let loaded = tobj::load_obj_buf(&mut rest, &options, |_| {
        Err(tobj::LoadError::OpenFileFailed)
    });
    let models = match loaded {
        Ok((models, _materials)) => models,
        Err(error) => {
            let consumed = data.len() - rest.len();
            return Err(describe(error, line_number(&data, consumed)));
        }
    };

    let mut positions: Vec<[f32; 3]> = Vec::new();
    let mut triangles: Vec<[u32; 3]> = Vec::new();
    for model in models {
        let mesh = model.mesh;
        let offset =
            u32::try_from(positions.len()).map_err(|_| "more than 2^32 vertices".to_string())?;
        positions.extend(mesh.positions.chunks_exact(3).map(|c| [c[0], c[1], c[2]]));
        for tri in mesh.indices.chunks_exact(3) {
            let shifted: Option<Vec<u32>> = tri.iter().map(|&i| i.checked_add(offset)).collect();
            let shifted = shifted.ok_or_else(|| "more than 2^32 vertices".to_string())?;
            triangles.push([shifted[0], shifted[1], shifted[2]]);
        }
    }
    Ok(TriMesh::new(positions, triangles))
}

/// `tobj` reads `l` (polyline) records like faces: a three-point polyline would
/// become a triangle. Turn them into comments, keeping the line numbers.
fn skip_polylines(data: &mut [u8]) {
    let mut start = 0;
    while start < data.len() {
        let end = data[start..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(data.len(), |p| start + p);
        let line = &data[start..end];
        if let Some(first) = line.iter().position(|b| !b.is_ascii_whitespace())
            && line[first] == b'l'
            && line.get(first + 1).is_none_or(|b| b.is_ascii_whitespace())
        {
            data[start + first] = b'#';
        }
        start = end + 1;
    }
}

/// The lines of an OBJ file (split at `\n`, as `tobj` does), as words.
fn word_lines(data: &[u8]) -> impl Iterator<Item = Vec<&[u8]>> {
    data.split(|&b| b == b'\n').map(|line| {
        line.split(u8::is_ascii_whitespace)
            .filter(|w| !w.is_empty())
            .collect()
    })
}

/// Checks every face corner's indices before `tobj` sees them: `tobj` turns
/// an index that resolves outside the file (`0`, a relative index reaching
/// before the first vertex, a huge one) into a huge `usize` and overflows on
/// it (a panic in debug builds). Reports the line instead.
fn check_face_indices(data: &[u8]) -> Result<(), String> {
    // (keyword, singular, plural)
    const KINDS: [(&[u8], &str, &str); 3] = [
        (b"v", "vertex", "vertices"),
        (b"vt", "texture coordinate", "texture coordinates"),
        (b"vn", "normal", "normals"),
    ];
    let mut totals = [0i64; 3];
    for words in word_lines(data) {
        if let Some(k) = words
            .first()
            .and_then(|w| KINDS.iter().position(|(kw, _, _)| kw == w))
        {
            totals[k] += 1;
        }
    }
    let mut seen = [0i64; 3];
    for (index, words) in word_lines(data).enumerate() {
        let Some(&keyword) = words.first() else {
            continue;
        };
        if let Some(k) = KINDS.iter().position(|(kw, _, _)| *kw == keyword) {
            seen[k] += 1;
            continue;
        }
        if keyword != b"f" {
            continue;
        }
        for corner in &words[1..] {
            for (k, part) in corner.split(|&b| b == b'/').take(3).enumerate() {
                // Unparsable parts are left to tobj (a face parse error).
                let Some(value) = std::str::from_utf8(part)
                    .ok()
                    .and_then(|p| p.parse::<i64>().ok())
                else {
                    continue;
                };
                let exists = match value {
                    v if v > 0 => v <= totals[k],
                    v if v < 0 => seen[k] + v >= 0,
                    _ => false,
                };
                if !exists {
                    let (_, kind, kinds) = KINDS[k];
                    let total = if totals[k] == 1 { kind } else { kinds };
                    return Err(format!(
                        "line {}: face corner `{}` refers to {kind} {value}, which does not \
                         exist (the file has {} {total}, {} before this line)",
                        index + 1,
                        String::from_utf8_lossy(corner),
                        totals[k],
                        seen[k],
                    ));
                }
            }
        }
    }
    Ok(())
}

/// The 1-based number of the line that ends at byte `consumed` (the line
/// `tobj` was reading when it failed).
fn line_number(data: &[u8], consumed: usize) -> usize {
    let consumed = consumed.min(data.len());
    let newlines = data[..consumed].iter().filter(|&&b| b == b'\n').count();
    if consumed > 0 && data[consumed - 1] != b'\n' {
        newlines + 1
    } else {
        newlines.max(1)
    }
}

fn describe(error: tobj::LoadError, line: usize) -> String {
    use tobj::LoadError as E;
    match error {
        // Raised while the offending line is parsed: the line number is right.
        E::PositionParseError
        | E::ScalingByZeroError
        | E::ColorParseError
        | E::NormalParseError
        | E::TexcoordParseError
        | E::FaceParseError
        | E::MaterialParseError
        | E::InvalidObjectName => format!("line {line}: {error}"),
        E::ReadError => format!("line {line}: not valid UTF-8 text"),
        // Raised when an object is assembled (at the next object or at the end
        // of the file), so no line number.
        E::FaceVertexOutOfBounds => {
            "a face refers to a vertex that does not exist (face vertex index out of bounds)"
                .to_string()
        }
        E::FaceTexCoordOutOfBounds
        | E::FaceNormalOutOfBounds
        | E::FaceColorOutOfBounds
        | E::InvalidPolygon => format!("a face is invalid: {error}"),
        _ => error.to_string(),
    }
}

/// Writes a mesh as text: a comment header, `v x y z` lines (shortest decimal
/// form that reads back to the same `f32`) and `f a b c` lines (1-based).
pub fn write_mesh(path: &Path, mesh: &TriMesh) -> Result<(), MeshError> {
    super::check_indices(path, mesh)?;
    super::write_file(path, |out| {
        writeln!(
            out,
            "# activetouch-geometry mesh: {} vertices, {} triangles",
            mesh.positions.len(),
            mesh.triangles.len()
        )?;
        write_vertices(out, &mesh.positions)?;
        for &[a, b, c] in &mesh.triangles {
            writeln!(
                out,
                "f {} {} {}",
                u64::from(a) + 1,
                u64::from(b) + 1,
                u64::from(c) + 1
            )?;
        }
        Ok(())
    })
}

/// Writes a point cloud as text: a comment header and one `v x y z` line per
/// point. (Readers that keep only face vertices, [`read`] included, see no
/// points in such a file.)
pub fn write_points(path: &Path, points: &[[f32; 3]]) -> Result<(), MeshError> {
    super::write_file(path, |out| {
        writeln!(
            out,
            "# activetouch-geometry point cloud: {} points",
            points.len()
        )?;
        write_vertices(out, points)
    })
}

fn write_vertices(out: &mut impl Write, points: &[[f32; 3]]) -> std::io::Result<()> {
    for &[x, y, z] in points {
        // `Display` of f32 prints the shortest decimal that parses back to
        // the same value, without an exponent.
        writeln!(out, "v {x} {y} {z}")?;
    }
    Ok(())
}
