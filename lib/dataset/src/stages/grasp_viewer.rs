//! `gen-dataset grasp-viewer`: one object of a recipe, its 50 grasps
//! simulated, written as an MCAP file to scrub through in Foxglove.

use std::path::{Path, PathBuf};

use activetouch_geometry::MeshSource;
use activetouch_objects::ObjectCatalog;
use activetouch_shards::grasp_viewer::write_grasp_viewer;
use activetouch_simulation::actions::paper_actions;
use activetouch_simulation::grasp::{FingerOutcome, GraspWorld};
use activetouch_simulation::hand::FINGER_NAMES;
use anyhow::{Context, Result, bail};

use crate::recipe::LoadedRecipe;

/// What was written.
pub struct ViewerReport {
    pub path: PathBuf,
    /// Per finger: (touch, no touch, no intersection) counts over 50 grasps.
    pub outcomes: [[usize; 3]; 4],
}

impl ViewerReport {
    pub fn summary(&self) -> String {
        let mut s = format!("grasp viewer written: {}\n", self.path.display());
        for (f, name) in FINGER_NAMES.iter().enumerate() {
            let [t, n, x] = self.outcomes[f];
            s.push_str(&format!(
                "  {name:>6}: {t} touch, {n} no touch, {x} no intersection\n"
            ));
        }
        s.push_str("open it in Foxglove (File > Open local file) and scrub the timeline: grasp k is at t = k s");
        s
    }
}

/// Simulates object `id`'s 50 grasps and writes the viewer file to `out`.
pub fn run(recipe: &LoadedRecipe, id: u64, out: &Path) -> Result<ViewerReport> {
    let r = &recipe.recipe;
    let catalog = ObjectCatalog::new(&r.objects, r.seed, recipe.dir())
        .with_context(|| format!("recipe {}", recipe.path.display()))?;
    if id as usize >= catalog.len() {
        bail!(
            "object {id} does not exist: the recipe has {} objects (0..{})",
            catalog.len(),
            catalog.len()
        );
    }
    let object = catalog.object(id)?;
    let hand = r.hand.load(recipe.dir())?;
    let source = MeshSource::generated(format!("object {id}"));
    let mut world = GraspWorld::new(&hand, &object.mesh, &source, &r.grasps)?;
    let grasps: Vec<_> = paper_actions().iter().map(|a| world.grasp(a)).collect();
    let mut outcomes = [[0usize; 3]; 4];
    for g in &grasps {
        for (counts, outcome) in outcomes.iter_mut().zip(g.fingers) {
            let k = match outcome {
                FingerOutcome::Touch => 0,
                FingerOutcome::NoTouch => 1,
                FingerOutcome::NoIntersection => 2,
            };
            counts[k] += 1;
        }
    }
    let path = write_grasp_viewer(out, &object.mesh, &hand, &grasps)?;
    Ok(ViewerReport { path, outcomes })
}
