//! Folders of the user's own meshes (ABC, ShapeNet, YCB…): every OBJ, STL,
//! PLY or OFF file below a folder, in sorted path order, through the same
//! validation, simplification and normalisation as the procedural objects.

use std::path::{Path, PathBuf};

use activetouch_geometry::io::load_mesh;
use activetouch_geometry::normalize::normalize_to;
use activetouch_geometry::simplify::simplify_to_vertex_budget;
use activetouch_geometry::{MeshError, MeshProblem, MeshSource, TriMesh};

/// File extensions read as meshes (compared lower-cased).
pub const MESH_EXTENSIONS: [&str; 4] = ["obj", "stl", "ply", "off"];

/// Every mesh file below `root` (recursively), sorted by path so the order is
/// the same on every machine.
pub fn list_mesh_files(root: &Path) -> std::io::Result<Vec<PathBuf>> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
        for entry in std::fs::read_dir(dir)? {
            let path = entry?.path();
            if path.is_dir() {
                walk(&path, out)?;
            } else if path
                .extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| MESH_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
            {
                out.push(path);
            }
        }
        Ok(())
    }
    let mut files = Vec::new();
    walk(root, &mut files)?;
    files.sort();
    Ok(files)
}

/// Loads a user mesh and makes it an object mesh: validated (errors name the
/// file), optionally required to be closed, simplified to `vertex_budget`
/// vertices and normalised to a longest side of `longest_side` metres.
pub fn prepare_user_mesh(
    path: &Path,
    vertex_budget: usize,
    longest_side: f32,
    require_closed: bool,
) -> Result<TriMesh, MeshError> {
    let source = MeshSource::file(path);
    let mesh = load_mesh(path)?;
    if require_closed {
        mesh.require_closed(&source)?;
    }
    // Normalise first so the simplifier sees the same scale for every file.
    let (mesh, _) = normalize_to(&mesh, longest_side);
    let simplified = simplify_to_vertex_budget(&mesh, vertex_budget, &source)?;
    let (finished, _) = normalize_to(&simplified, longest_side);
    finished.validate(&source)?;
    if finished.triangles.is_empty() {
        return Err(MeshError::new(
            source,
            MeshProblem::Empty {
                vertices: 0,
                triangles: 0,
            },
        ));
    }
    Ok(finished)
}
