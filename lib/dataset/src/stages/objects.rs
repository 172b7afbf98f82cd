//! The `objects` stage: every object's mesh and its ground-truth point cloud.
//!
//! Output (until the sharded format replaces it), under `OUT/objects/`:
//! - `object_NNNNN.obj`: the closed, normalised mesh (metres, object frame);
//! - `object_NNNNN_ground_truth.ply`: the ground-truth cloud (binary PLY,
//!   `ground_truth_points` points sampled area-weighted on the mesh);
//! - `objects.json`: the recipe hash and one record per object, plus the
//!   objects skipped and why.
//!
//! Every file is written to a temporary name and renamed, so an interrupted
//! run never leaves a half-written file under a final name.

use std::path::{Path, PathBuf};
use std::time::Duration;

use activetouch_geometry::io::{obj, ply};
use activetouch_geometry::rng::derive_seed_path;
use activetouch_geometry::sample::sample_surface;
use activetouch_objects::{Object, ObjectCatalog, ObjectOrigin};
use anyhow::{Context, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::progress::Progress;
use crate::recipe::LoadedRecipe;

/// Stream label of the ground-truth sampling ("gt").
const GROUND_TRUTH_STREAM: u64 = 0x6774;

/// The record of one written object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectRecord {
    pub id: u64,
    /// Family (procedural) or file (user mesh).
    pub description: String,
    pub family: Option<String>,
    pub part_families: Vec<String>,
    /// The procedural draw that succeeded (0 = first).
    pub attempt: Option<u32>,
    pub source_file: Option<PathBuf>,
    pub vertices: usize,
    pub triangles: usize,
    pub surface_area_m2: f64,
    pub volume_m3: f64,
    /// Relative to the output folder.
    pub mesh_file: PathBuf,
    pub ground_truth_file: PathBuf,
    pub ground_truth_points: usize,
}

/// An object that could not be made, and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SkippedObject {
    pub id: u64,
    pub reason: String,
}

/// What the stage wrote: `objects.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectsIndex {
    pub recipe_name: String,
    pub recipe_hash: String,
    pub seed: u64,
    pub objects: Vec<ObjectRecord>,
    pub skipped: Vec<SkippedObject>,
}

/// The stage's outcome.
#[derive(Debug)]
pub struct ObjectsReport {
    pub index: ObjectsIndex,
    pub index_file: PathBuf,
    pub elapsed: Duration,
}

impl ObjectsReport {
    /// The closing summary lines.
    pub fn summary(&self) -> String {
        let mut s = format!(
            "objects: {} written, {} skipped, in {:.1} s → {}",
            self.index.objects.len(),
            self.index.skipped.len(),
            self.elapsed.as_secs_f64(),
            self.index_file.display()
        );
        for skip in &self.index.skipped {
            s.push_str(&format!("\n  skipped object {}: {}", skip.id, skip.reason));
        }
        s
    }
}

fn write_atomically(final_path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let tmp = final_path.with_extension(format!(
        "{}.tmp",
        final_path
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or("")
    ));
    write(&tmp)?;
    std::fs::rename(&tmp, final_path).with_context(|| {
        format!(
            "cannot rename {} to {}",
            tmp.display(),
            final_path.display()
        )
    })
}

fn write_object(out: &Path, object: &Object, points: usize, seed: u64) -> Result<ObjectRecord> {
    let id = object.index;
    let mesh_file = PathBuf::from(format!("objects/object_{id:05}.obj"));
    let gt_file = PathBuf::from(format!("objects/object_{id:05}_ground_truth.ply"));
    let cloud = sample_surface(
        &object.mesh,
        points,
        derive_seed_path(seed, &[GROUND_TRUTH_STREAM, id]),
    );
    write_atomically(&out.join(&mesh_file), |p| {
        Ok(obj::write_mesh(p, &object.mesh)?)
    })?;
    write_atomically(&out.join(&gt_file), |p| Ok(ply::write_points(p, &cloud)?))?;
    let (family, part_families, attempt, source_file) = match &object.origin {
        ObjectOrigin::Procedural {
            family,
            parts,
            attempt,
        } => (
            Some(family.to_string()),
            parts.iter().map(|f| f.to_string()).collect(),
            Some(*attempt),
            None,
        ),
        ObjectOrigin::File { path } => (None, Vec::new(), None, Some(path.clone())),
    };
    Ok(ObjectRecord {
        id,
        description: object.describe(),
        family,
        part_families,
        attempt,
        source_file,
        vertices: object.mesh.vertex_count(),
        triangles: object.mesh.triangle_count(),
        surface_area_m2: object.mesh.surface_area(),
        volume_m3: object.mesh.signed_volume(),
        mesh_file,
        ground_truth_file: gt_file,
        ground_truth_points: cloud.len(),
    })
}

/// Runs the objects stage of `recipe` into `out`. A bad object is skipped
/// with its reason; an I/O failure stops the stage with the file named.
pub fn run(recipe: &LoadedRecipe, out: &Path, progress: &Progress) -> Result<ObjectsReport> {
    let r = &recipe.recipe;
    let catalog = ObjectCatalog::new(&r.objects, r.seed, recipe.dir())
        .with_context(|| format!("recipe {}", recipe.path.display()))?;
    std::fs::create_dir_all(out.join("objects"))
        .with_context(|| format!("cannot create {}", out.join("objects").display()))?;

    let results: Vec<Result<Result<ObjectRecord, SkippedObject>>> = (0..catalog.len() as u64)
        .into_par_iter()
        .map(|id| {
            let outcome = match catalog.object(id) {
                Ok(object) => Ok(write_object(
                    out,
                    &object,
                    r.objects.ground_truth_points,
                    r.seed,
                )?),
                Err(e) => {
                    progress.println(&format!("skipping object {id}: {e}"));
                    Err(SkippedObject {
                        id,
                        reason: e.to_string(),
                    })
                }
            };
            progress.inc(1);
            Ok(outcome)
        })
        .collect();

    let mut index = ObjectsIndex {
        recipe_name: r.name.clone(),
        recipe_hash: recipe.hash.clone(),
        seed: r.seed,
        objects: Vec::new(),
        skipped: Vec::new(),
    };
    for result in results {
        match result? {
            Ok(record) => index.objects.push(record),
            Err(skip) => index.skipped.push(skip),
        }
    }
    let index_file = out.join("objects").join("objects.json");
    write_atomically(&index_file, |p| {
        let text = serde_json::to_string_pretty(&index)?;
        std::fs::write(p, text).with_context(|| format!("cannot write {}", p.display()))
    })?;
    Ok(ObjectsReport {
        index,
        index_file,
        elapsed: progress.finish(),
    })
}
