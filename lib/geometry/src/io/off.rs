//! OFF (Object File Format), ASCII, with a hand-written parser.
//!
//! Layout: the header `OFF` (the variants `COFF`, `NOFF`, `CNOFF`, `STOFF`, …
//! are accepted and their extra per-vertex values ignored), the counts
//! `vertices faces edges` (on the header line or the next line; the edge count
//! may be left out and is ignored), one vertex per line (`x y z`, extra values
//! ignored), one face per line (`n i1 … in`, 0-based, extra values such as
//! colours ignored). `#` starts a comment; blank lines are skipped. Faces
//! with more than three corners are fan-triangulated from the first corner.
//! Parse errors say on which line they are.

use std::path::Path;

use crate::error::MeshError;
use crate::mesh::TriMesh;

/// Parses an OFF file (no welding or validation).
pub fn read(path: &Path) -> Result<TriMesh, MeshError> {
    let data = super::read_bytes(path)?;
    let text = std::str::from_utf8(&data)
        .map_err(|e| MeshError::parse(path, format!("not valid UTF-8 text: {e}")))?;
    parse(text).map_err(|message| MeshError::parse(path, message))
}

/// The lines that hold data: comments removed, blank lines skipped.
struct DataLines<'a> {
    lines: std::iter::Enumerate<std::str::Lines<'a>>,
    /// The number of the last line read (1-based), 0 before the first.
    last: usize,
}

impl<'a> DataLines<'a> {
    fn new(text: &'a str) -> Self {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        Self {
            lines: text.lines().enumerate(),
            last: 0,
        }
    }

    /// The next line with data: its number and its tokens.
    fn next(&mut self) -> Option<(usize, Vec<&'a str>)> {
        for (index, line) in self.lines.by_ref() {
            self.last = index + 1;
            let content = line.split('#').next().unwrap_or("");
            let tokens: Vec<&str> = content.split_whitespace().collect();
            if !tokens.is_empty() {
                return Some((index + 1, tokens));
            }
        }
        None
    }
}

fn is_off_keyword(word: &str) -> bool {
    let Some(prefix) = word.strip_suffix("OFF") else {
        return false;
    };
    let prefix = prefix.strip_prefix("ST").unwrap_or(prefix);
    let prefix = prefix.strip_prefix('C').unwrap_or(prefix);
    let prefix = prefix.strip_prefix('N').unwrap_or(prefix);
    prefix.is_empty()
}

fn parse(text: &str) -> Result<TriMesh, String> {
    let mut lines = DataLines::new(text);

    let Some((header_line, header)) = lines.next() else {
        return Err("the file is empty; expected the header `OFF`".to_string());
    };
    if !is_off_keyword(header[0]) {
        return Err(format!(
            "line {header_line}: expected the header `OFF`, found `{}`",
            header[0]
        ));
    }
    if header.get(1) == Some(&"BINARY") {
        return Err(format!(
            "line {header_line}: binary OFF files are not supported"
        ));
    }
    let (counts_line, counts) = if header.len() > 1 {
        (header_line, header[1..].to_vec())
    } else {
        lines.next().ok_or_else(|| {
            format!(
                "the file ends after the header (line {}); expected the counts `vertices faces edges`",
                lines.last
            )
        })?
    };
    let bad_counts = || {
        format!(
            "line {counts_line}: expected the counts `vertices faces edges`, found `{}`",
            counts.join(" ")
        )
    };
    if !(2..=3).contains(&counts.len()) {
        return Err(bad_counts());
    }
    let parsed: Vec<usize> = counts
        .iter()
        .map(|c| c.parse::<usize>())
        .collect::<Result<_, _>>()
        .map_err(|_| bad_counts())?;
    let (vertex_count, face_count) = (parsed[0], parsed[1]);
    if u32::try_from(vertex_count).is_err() {
        return Err(format!(
            "line {counts_line}: {vertex_count} vertices are more than 32-bit indices can address"
        ));
    }

    // Reserve no more than the file could hold: counts may be bogus.
    let mut positions = Vec::with_capacity(vertex_count.min(text.len() / 6));
    for vertex in 0..vertex_count {
        let Some((line, tokens)) = lines.next() else {
            return Err(format!(
                "the header announces {vertex_count} vertices but the file ends after {vertex} \
                 (line {})",
                lines.last
            ));
        };
        if tokens.len() < 3 {
            return Err(format!(
                "line {line}: vertex {vertex} needs 3 coordinates, found {}",
                tokens.len()
            ));
        }
        let mut p = [0f32; 3];
        for (c, token) in p.iter_mut().zip(&tokens) {
            *c = token
                .parse()
                .map_err(|_| format!("line {line}: vertex {vertex}: `{token}` is not a number"))?;
        }
        positions.push(p);
    }

    let mut triangles = Vec::with_capacity(face_count.min(text.len() / 6));
    let mut corners = Vec::new();
    for face in 0..face_count {
        let Some((line, tokens)) = lines.next() else {
            return Err(format!(
                "the header announces {face_count} faces but the file ends after {face} (line {})",
                lines.last
            ));
        };
        let n: usize = tokens[0].parse().map_err(|_| {
            format!(
                "line {line}: face {face}: `{}` is not a corner count",
                tokens[0]
            )
        })?;
        if n < 3 {
            return Err(format!(
                "line {line}: face {face} has {n} corners; at least 3 are needed"
            ));
        }
        if tokens.len() < 1 + n {
            return Err(format!(
                "line {line}: face {face} announces {n} corners but lists {}",
                tokens.len() - 1
            ));
        }
        corners.clear();
        for token in &tokens[1..=n] {
            let index: u32 = token.parse().map_err(|_| {
                format!("line {line}: face {face}: `{token}` is not a vertex index")
            })?;
            corners.push(index);
        }
        super::push_fan(&corners, &mut triangles);
    }
    Ok(TriMesh::new(positions, triangles))
}
