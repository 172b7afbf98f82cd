//! Errors of the geometry crate. Every mesh error names its source (a file path,
//! or a label such as `procedural object 12` for meshes made in memory).

use std::fmt;
use std::path::{Path, PathBuf};

/// Where a mesh came from: shown first in every error message.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum MeshSource {
    /// Read from this file.
    File(PathBuf),
    /// Built in memory; the label says by whom (e.g. `procedural object 12`).
    Generated(String),
}

impl MeshSource {
    /// A source for a mesh read from `path`.
    pub fn file(path: impl AsRef<Path>) -> Self {
        Self::File(path.as_ref().to_path_buf())
    }

    /// A source for a mesh built in memory.
    pub fn generated(label: impl Into<String>) -> Self {
        Self::Generated(label.into())
    }
}

impl fmt::Display for MeshSource {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::File(path) => write!(f, "{}", path.display()),
            Self::Generated(label) => write!(f, "<{label}>"),
        }
    }
}

/// What is wrong with a mesh or a mesh file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MeshProblem {
    #[error("the mesh is empty ({vertices} vertices, {triangles} triangles)")]
    Empty { vertices: usize, triangles: usize },
    #[error("vertex {vertex} has a non-finite coordinate {position:?}")]
    NonFiniteVertex { vertex: usize, position: [f32; 3] },
    #[error(
        "vertex {vertex} has a coordinate out of range {position:?}: coordinates must be within \
         ±{limit:e} (in the file's units; beyond it areas overflow f32)"
    )]
    OutOfRangeVertex {
        vertex: usize,
        position: [f32; 3],
        limit: f32,
    },
    #[error(
        "triangle {triangle} refers to vertex {index}, but there are only {vertex_count} vertices"
    )]
    IndexOutOfRange {
        triangle: usize,
        index: u32,
        vertex_count: usize,
    },
    #[error("triangle {triangle} {indices:?} is degenerate ({why})")]
    DegenerateTriangle {
        triangle: usize,
        indices: [u32; 3],
        why: &'static str,
    },
    #[error(
        "the mesh is not closed: {boundary_edges} boundary edges and {non_manifold_edges} edges shared by more than two triangles"
    )]
    NotClosed {
        boundary_edges: usize,
        non_manifold_edges: usize,
    },
    #[error("unsupported mesh file extension {0:?} (expected obj, stl, ply or off)")]
    UnsupportedFormat(String),
    #[error("cannot parse the file: {0}")]
    Parse(String),
    #[error("I/O error: {0}")]
    Io(String),
    #[error("simplification failed: {0}")]
    Simplification(String),
}

/// A mesh error: the source it came from and the problem.
#[derive(Debug, Clone, PartialEq)]
pub struct MeshError {
    pub source: MeshSource,
    pub problem: MeshProblem,
}

impl MeshError {
    pub fn new(source: MeshSource, problem: MeshProblem) -> Self {
        Self { source, problem }
    }

    /// Convenience for parse errors of a file.
    pub fn parse(path: impl AsRef<Path>, message: impl fmt::Display) -> Self {
        Self::new(
            MeshSource::file(path),
            MeshProblem::Parse(message.to_string()),
        )
    }

    /// Convenience for I/O errors of a file.
    pub fn io(path: impl AsRef<Path>, error: &std::io::Error) -> Self {
        Self::new(MeshSource::file(path), MeshProblem::Io(error.to_string()))
    }
}

impl fmt::Display for MeshError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.source, self.problem)
    }
}

impl std::error::Error for MeshError {}
