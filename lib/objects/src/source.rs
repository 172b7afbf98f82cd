//! The `[objects]` table of a dataset recipe and the catalogue of objects it
//! describes.

use std::path::{Path, PathBuf};

use activetouch_geometry::{MeshError, TriMesh};
use serde::{Deserialize, Serialize};

use crate::folder::{list_mesh_files, prepare_user_mesh};
use crate::generate::{GenerateError, ProceduralSettings, generate_object};
use crate::procedural::Family;

/// Where objects come from.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum SourceKind {
    /// The procedural CAD-like generator (the embedded default).
    #[default]
    Procedural,
    /// Every mesh file below `folder`.
    Folder,
}

/// The `[objects]` table of a recipe. Defaults are the paper's scale.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct ObjectsConfig {
    pub source: SourceKind,
    /// The folder of meshes when `source = "folder"` (relative paths are
    /// relative to the recipe file).
    pub folder: Option<PathBuf>,
    /// Number of objects (for a folder: at most this many of its files,
    /// 0 = all).
    pub count: usize,
    /// Most vertices per object mesh (appendix: about 500).
    pub vertex_budget: usize,
    /// Points of each ground-truth cloud (appendix B: 30,000).
    pub ground_truth_points: usize,
    /// Procedural: grid cells along the longest side when meshing.
    pub grid_resolution: usize,
    /// Procedural: probability that an object is a union of 2–4 parts.
    pub union_probability: f64,
    /// Procedural: the families to draw from (default: all).
    pub families: Vec<Family>,
    /// Procedural: draws tried per object before it is skipped.
    pub max_attempts: u32,
    /// Every object's longest side after normalisation (metres). The
    /// default is the authors' release's, 1/3.1 ≈ 0.3226 (its
    /// `scale_points` with 3.1, the data the paper's numbers come from);
    /// the appendix (A.1) says 0.5, which makes the objects larger beside
    /// the same Allegro hand (assets/paper.md §2).
    pub longest_side_m: f32,
    /// Folder: skip meshes that are not closed (the grasp and Chamfer
    /// pipelines assume closed surfaces).
    pub require_closed: bool,
}

impl Default for ObjectsConfig {
    fn default() -> Self {
        let p = ProceduralSettings::default();
        Self {
            source: SourceKind::Procedural,
            folder: None,
            count: 26_100,
            vertex_budget: p.vertex_budget,
            ground_truth_points: 30_000,
            grid_resolution: p.grid_resolution,
            union_probability: p.union_probability,
            families: p.families,
            max_attempts: p.max_attempts,
            longest_side_m: p.longest_side,
            require_closed: true,
        }
    }
}

impl activetouch_config::Validate for ObjectsConfig {
    fn validate(&self, c: &mut activetouch_config::Checks) {
        use activetouch_config::limits::{MAX_OBJECTS, MAX_POINTS};
        let max_objects = MAX_OBJECTS as usize;
        c.rule("folder", "must be given exactly when source = \"folder\"");
        match self.source {
            SourceKind::Procedural => {
                c.between("count", self.count, 1, max_objects);
                c.non_empty("families", &self.families);
                if let Some(folder) = &self.folder {
                    c.fail(
                        "folder",
                        format!("{:?}", folder.display().to_string()),
                        "is read only with source = \"folder\" (this recipe's objects are procedural): \
                         remove it, or set source = \"folder\"",
                    );
                }
            }
            SourceKind::Folder => {
                // 0 = every file of the folder.
                c.between("count", self.count, 0, max_objects);
                if self.folder.is_none() {
                    c.fail(
                        "folder",
                        "(none)",
                        "source = \"folder\" needs folder = \"PATH\"",
                    );
                }
            }
        }
        c.between("vertex_budget", self.vertex_budget, 4, MAX_POINTS);
        c.between(
            "ground_truth_points",
            self.ground_truth_points,
            1,
            MAX_POINTS,
        );
        // The signed-distance grid holds resolution³ values: 512³ is half a
        // GB and several seconds an object (the default: 48).
        c.between("grid_resolution", self.grid_resolution, 4, 512);
        c.within("union_probability", self.union_probability, 0.0, 1.0);
        c.between("max_attempts", self.max_attempts, 1, 1_000);
        c.within("longest_side_m", self.longest_side_m, 0.01, 10.0);
    }
}

impl ObjectsConfig {
    pub fn procedural_settings(&self) -> ProceduralSettings {
        ProceduralSettings {
            grid_resolution: self.grid_resolution,
            vertex_budget: self.vertex_budget,
            union_probability: self.union_probability,
            families: self.families.clone(),
            max_attempts: self.max_attempts,
            longest_side: self.longest_side_m,
        }
    }
}

/// Where an object came from.
#[derive(Debug, Clone, PartialEq)]
pub enum ObjectOrigin {
    Procedural {
        family: Family,
        /// Family of each part (one for single primitives).
        parts: Vec<Family>,
        /// The draw that succeeded.
        attempt: u32,
    },
    File {
        path: PathBuf,
    },
}

/// One finished object.
#[derive(Debug, Clone)]
pub struct Object {
    /// Index in the dataset (0-based), the object's id.
    pub index: u64,
    pub origin: ObjectOrigin,
    /// Closed (for procedural objects; checked for files when required),
    /// normalised mesh: metres, object frame, longest side the recipe's
    /// `longest_side_m`.
    pub mesh: TriMesh,
}

impl Object {
    /// A short human-readable description (family or file name).
    pub fn describe(&self) -> String {
        match &self.origin {
            ObjectOrigin::Procedural { family, parts, .. } if parts.len() > 1 => {
                let names: Vec<&str> = parts.iter().map(|f| f.name()).collect();
                format!("{family} of {}", names.join(" + "))
            }
            ObjectOrigin::Procedural { family, .. } => family.to_string(),
            ObjectOrigin::File { path } => path.display().to_string(),
        }
    }
}

/// Why an object or the catalogue could not be made.
#[derive(Debug, Clone, thiserror::Error)]
pub enum ObjectError {
    #[error(transparent)]
    Generate(#[from] GenerateError),
    #[error(transparent)]
    Mesh(#[from] MeshError),
    #[error("objects config: {0}")]
    Config(String),
}

/// The objects a config describes, made one at a time on demand (each
/// independent of the others, so they can be made in any order, in parallel).
#[derive(Debug, Clone)]
pub struct ObjectCatalog {
    config: ObjectsConfig,
    seed: u64,
    files: Vec<PathBuf>,
    /// The folder of a folder source (resolved against the recipe).
    folder: Option<PathBuf>,
}

impl ObjectCatalog {
    /// `recipe_dir` resolves a relative `folder`.
    pub fn new(config: &ObjectsConfig, seed: u64, recipe_dir: &Path) -> Result<Self, ObjectError> {
        let mut checks = activetouch_config::Checks::new();
        activetouch_config::Validate::validate(config, &mut checks);
        if !checks.problems().is_empty() {
            return Err(ObjectError::Config(checks.problems().join("; ")));
        }
        let (files, folder) = match config.source {
            SourceKind::Procedural => (Vec::new(), None),
            SourceKind::Folder => {
                let folder = config.folder.as_ref().ok_or_else(|| {
                    ObjectError::Config("source = \"folder\" needs folder = \"PATH\"".into())
                })?;
                let folder = recipe_dir.join(folder);
                let mut files = list_mesh_files(&folder).map_err(|e| {
                    ObjectError::Config(format!(
                        "cannot read mesh folder {}: {e}",
                        folder.display()
                    ))
                })?;
                if files.is_empty() {
                    return Err(ObjectError::Config(format!(
                        "mesh folder {} holds no .obj, .stl, .ply or .off file",
                        folder.display()
                    )));
                }
                if config.count > 0 {
                    files.truncate(config.count);
                }
                (files, Some(folder))
            }
        };
        Ok(Self {
            config: config.clone(),
            seed,
            files,
            folder,
        })
    }

    /// For a folder source whose `count` asks for more files than the
    /// folder holds: a warning saying how many objects the dataset gets.
    /// (A count left at its default, the paper's 26,100, reads as "at most
    /// that many" and says nothing.)
    pub fn shortfall(&self) -> Option<String> {
        let folder = self.folder.as_ref()?;
        let asked = self.config.count != ObjectsConfig::default().count;
        (asked && self.config.count > self.files.len()).then(|| {
            format!(
                "[objects] count = {} but {} holds {} mesh file{}: the dataset has {} object{}",
                self.config.count,
                folder.display(),
                self.files.len(),
                if self.files.len() == 1 { "" } else { "s" },
                self.files.len(),
                if self.files.len() == 1 { "" } else { "s" },
            )
        })
    }

    pub fn len(&self) -> usize {
        match self.config.source {
            SourceKind::Procedural => self.config.count,
            SourceKind::Folder => self.files.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn config(&self) -> &ObjectsConfig {
        &self.config
    }

    /// Makes object `index`.
    pub fn object(&self, index: u64) -> Result<Object, ObjectError> {
        match self.config.source {
            SourceKind::Procedural => {
                let o = generate_object(self.seed, index, &self.config.procedural_settings())?;
                Ok(Object {
                    index,
                    origin: ObjectOrigin::Procedural {
                        family: o.shape.family,
                        parts: o.shape.parts.iter().map(|p| p.family).collect(),
                        attempt: o.attempt,
                    },
                    mesh: o.mesh,
                })
            }
            SourceKind::Folder => {
                let path = &self.files[index as usize];
                let mesh = prepare_user_mesh(
                    path,
                    self.config.vertex_budget,
                    self.config.longest_side_m,
                    self.config.require_closed,
                )?;
                Ok(Object {
                    index,
                    origin: ObjectOrigin::File { path: path.clone() },
                    mesh,
                })
            }
        }
    }
}
