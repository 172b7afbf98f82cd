//! STL, ASCII and binary, read with `stl_io`.
//!
//! `stl_io` decides between the two by whether the file starts with `solid `.
//! That misreads binary files whose 80-byte header happens to start with
//! `solid ` (several exporters write one) and ASCII files whose first line is
//! a bare `solid`. Here a file starting with `solid` is read as ASCII first
//! and, if that fails and its size fits the binary triangle count (84 + 50 ×
//! count bytes), as binary; `stl_io` is handed a buffer it classifies the
//! same way. A truncated binary file is reported, never read past.

use std::borrow::Cow;
use std::io::Cursor;
use std::path::Path;

use crate::error::MeshError;
use crate::mesh::TriMesh;

const HEADER_LEN: usize = 80;
const PREFIX_LEN: usize = HEADER_LEN + 4;
const FACET_LEN: u64 = 50;

/// Parses an STL file. `stl_io` already merges corners with bit-identical
/// positions; there is no further welding or validation here.
pub fn read(path: &Path) -> Result<TriMesh, MeshError> {
    check_binary_size(path)?;
    let data = super::read_bytes(path)?;
    parse(&data).map_err(|message| MeshError::parse(path, message))
}

/// Bytes a binary STL may have after its last triangle (some exporters pad).
const TRAILING_SLACK: u64 = 4096;

/// Before the file is read: a binary STL (one not starting with `solid`)
/// must be as long as its header's triangle count says, give or take
/// [`TRAILING_SLACK`] bytes of padding after it, so a damaged, truncated or
/// sparse file is refused without reading it.
fn check_binary_size(path: &Path) -> Result<(), MeshError> {
    use std::io::Read;
    let len = super::file_size(path)?;
    let mut prefix = [0u8; PREFIX_LEN];
    let mut file = std::fs::File::open(path).map_err(|e| MeshError::io(path, &e))?;
    if len < PREFIX_LEN as u64
        || file.read_exact(&mut prefix).is_err()
        || prefix.starts_with(b"solid")
    {
        // Too short for a binary header (parse reports it), or ASCII.
        return Ok(());
    }
    let count = u32::from_le_bytes([prefix[80], prefix[81], prefix[82], prefix[83]]);
    let needed = PREFIX_LEN as u64 + FACET_LEN * u64::from(count);
    if len < needed {
        return Err(MeshError::parse(
            path,
            format!(
                "truncated binary STL: the header announces {count} triangles ({needed} bytes) \
                 but the file has {len} bytes"
            ),
        ));
    }
    if len > needed + TRAILING_SLACK {
        return Err(MeshError::parse(
            path,
            format!(
                "not a binary STL: the header announces {count} triangles ({needed} bytes) but the \
                 file has {len} bytes"
            ),
        ));
    }
    Ok(())
}

fn parse(data: &[u8]) -> Result<TriMesh, String> {
    // The byte length a binary STL with this header would have.
    let binary_len = (data.len() >= PREFIX_LEN).then(|| {
        let count = u32::from_le_bytes([data[80], data[81], data[82], data[83]]);
        PREFIX_LEN as u64 + FACET_LEN * u64::from(count)
    });
    let ascii_header =
        data.starts_with(b"solid") && data.get(5).is_none_or(|b| b.is_ascii_whitespace());

    if !ascii_header {
        return parse_binary(data);
    }
    match parse_ascii(data) {
        Ok(mesh) => Ok(mesh),
        // A binary file whose header starts with `solid`: as long as the size
        // fits the triangle count (text never does: bytes 80..84 of text
        // announce hundreds of millions of triangles).
        Err(ascii_error) => match binary_len {
            Some(len) if len <= data.len() as u64 => parse_binary(data).map_err(|_| ascii_error),
            _ => Err(ascii_error),
        },
    }
}

fn parse_ascii(data: &[u8]) -> Result<TriMesh, String> {
    // `stl_io` wants `solid ` with a space: give a bare `solid` one.
    let data: Cow<[u8]> = if data.get(5) == Some(&b' ') {
        Cow::Borrowed(data)
    } else {
        let mut patched = b"solid ".to_vec();
        patched.extend_from_slice(&data[5..]);
        Cow::Owned(patched)
    };
    let mesh = stl_io::read_stl(&mut Cursor::new(&data[..]))
        .map_err(|e| format!("invalid ASCII STL: {e}"))?;
    convert(mesh)
}

fn parse_binary(data: &[u8]) -> Result<TriMesh, String> {
    if data.len() < PREFIX_LEN {
        return Err(format!(
            "not an ASCII STL (it does not start with \"solid\") and too short for a binary \
             STL ({} bytes; the header alone is {PREFIX_LEN})",
            data.len()
        ));
    }
    let count = u32::from_le_bytes([data[80], data[81], data[82], data[83]]);
    let needed = PREFIX_LEN as u64 + FACET_LEN * u64::from(count);
    if (data.len() as u64) < needed {
        return Err(format!(
            "truncated binary STL: the header announces {count} triangles ({needed} bytes) \
             but the file has {} bytes",
            data.len()
        ));
    }
    // `stl_io` would read a header starting with `solid ` as ASCII.
    let data: Cow<[u8]> = if data.starts_with(b"solid ") {
        let mut patched = data.to_vec();
        patched[..5].copy_from_slice(b"SOLID");
        Cow::Owned(patched)
    } else {
        Cow::Borrowed(data)
    };
    let mesh = stl_io::read_stl(&mut Cursor::new(&data[..]))
        .map_err(|e| format!("invalid binary STL: {e}"))?;
    convert(mesh)
}

fn convert(mesh: stl_io::IndexedMesh) -> Result<TriMesh, String> {
    let positions = mesh.vertices.iter().map(|v| v.0).collect();
    let triangles = mesh
        .faces
        .iter()
        .map(|f| {
            let [a, b, c] = f.vertices;
            match (u32::try_from(a), u32::try_from(b), u32::try_from(c)) {
                (Ok(a), Ok(b), Ok(c)) => Ok([a, b, c]),
                _ => Err("more than 2^32 vertices".to_string()),
            }
        })
        .collect::<Result<_, _>>()?;
    Ok(TriMesh::new(positions, triangles))
}
