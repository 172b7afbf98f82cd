//! From a drawn [`Shape`] to a finished object mesh: marching tetrahedra on a
//! grid over the shape, simplification to the vertex budget, normalisation,
//! and the checks every object must pass.

use activetouch_geometry::normalize::normalize_to;
use activetouch_geometry::simplify::simplify_to_vertex_budget;
use activetouch_geometry::{MeshError, MeshSource, TriMesh};

use crate::mesher::{Grid, marching_tetrahedra};
use crate::procedural::{Family, Shape, draw_family, draw_shape, part_families, shape_seed};

/// Settings of the procedural generator (the `[objects]` table of a recipe
/// holds them).
#[derive(Debug, Clone, PartialEq)]
pub struct ProceduralSettings {
    /// Grid cells along the shape's longest side.
    pub grid_resolution: usize,
    /// Most vertices of a finished mesh.
    pub vertex_budget: usize,
    /// Probability that an object is a union of parts.
    pub union_probability: f64,
    /// Families to draw from.
    pub families: Vec<Family>,
    /// Draws tried before an object is given up.
    pub max_attempts: u32,
    /// Longest side of a finished object (metres; appendix A.1: 0.5).
    pub longest_side: f32,
}

impl Default for ProceduralSettings {
    fn default() -> Self {
        Self {
            grid_resolution: 48,
            vertex_budget: activetouch_geometry::simplify::DEFAULT_VERTEX_BUDGET,
            union_probability: 0.4,
            families: Family::DEFAULT.to_vec(),
            max_attempts: 8,
            longest_side: activetouch_geometry::normalize::RELEASE_LONGEST_SIDE,
        }
    }
}

/// A finished procedural object.
#[derive(Debug, Clone)]
pub struct ProceduralObject {
    pub index: u64,
    pub shape: Shape,
    /// The draw that succeeded (0 = first).
    pub attempt: u32,
    /// Closed, normalised mesh (metres, object frame, longest side the
    /// settings' `longest_side`).
    pub mesh: TriMesh,
}

/// Meshes a shape: marching tetrahedra on a grid of `resolution` cells along
/// its longest side, padded by two cells on each side.
pub fn mesh_shape(shape: &Shape, resolution: usize) -> TriMesh {
    let b = shape.aabb();
    let spacing = b.longest_side() / resolution.max(4) as f32;
    let pad = 2.0 * spacing;
    let samples =
        [0, 1, 2].map(|k| ((b.max[k] - b.min[k] + 2.0 * pad) / spacing).ceil() as usize + 1);
    let grid = Grid {
        origin: [0, 1, 2].map(|k| b.min[k] - pad),
        spacing,
        samples,
    };
    marching_tetrahedra(&grid, |p| shape.sdf(p))
}

/// Turns a raw closed mesh into a finished object mesh: simplified to the
/// budget, normalised (centred, longest side `longest_side` metres),
/// validated, closed and in one piece.
pub fn finish_mesh(
    raw: &TriMesh,
    vertex_budget: usize,
    longest_side: f32,
    source: &MeshSource,
) -> Result<TriMesh, MeshError> {
    let simplified = simplify_to_vertex_budget(raw, vertex_budget, source)?;
    let (mesh, _) = normalize_to(&simplified, longest_side);
    mesh.validate(source)?;
    mesh.require_closed(source)?;
    Ok(mesh)
}

/// Why an object could not be made.
#[derive(Debug, Clone, thiserror::Error)]
pub enum GenerateError {
    #[error("procedural object {index}: every one of {attempts} draws failed; the last: {last}")]
    AttemptsExhausted {
        index: u64,
        attempts: u32,
        last: String,
    },
}

/// Object `index` of a dataset seeded `seed`, its family drawn per the settings.
pub fn generate_object(
    seed: u64,
    index: u64,
    settings: &ProceduralSettings,
) -> Result<ProceduralObject, GenerateError> {
    let family = draw_family(
        shape_seed(seed, index, u64::MAX),
        &settings.families,
        settings.union_probability,
    );
    generate_object_of_family(seed, index, family, settings)
}

/// Object `index` of a dataset seeded `seed`, of the given family.
pub fn generate_object_of_family(
    seed: u64,
    index: u64,
    family: Family,
    settings: &ProceduralSettings,
) -> Result<ProceduralObject, GenerateError> {
    let source = MeshSource::generated(format!("procedural object {index}"));
    let mut last = String::new();
    let parts = part_families(&settings.families);
    for attempt in 0..settings.max_attempts {
        let shape = draw_shape(family, shape_seed(seed, index, attempt as u64), &parts);
        let raw = mesh_shape(&shape, settings.grid_resolution);
        match finish_mesh(&raw, settings.vertex_budget, settings.longest_side, &source) {
            Ok(mesh) if mesh.connected_components() == 1 => {
                return Ok(ProceduralObject {
                    index,
                    shape,
                    attempt,
                    mesh,
                });
            }
            Ok(mesh) => {
                last = format!(
                    "{source}: {} connected components",
                    mesh.connected_components()
                )
            }
            Err(e) => last = e.to_string(),
        }
    }
    Err(GenerateError::AttemptsExhausted {
        index,
        attempts: settings.max_attempts,
        last,
    })
}
