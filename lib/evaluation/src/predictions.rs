//! The test objects' predicted shapes, per setting: whether the model takes
//! an object's shape (its thinness against the ground truth's, over the
//! test objects, with no touch and after the random actions of the test
//! evaluation), and the meshes themselves to look at: PLY files beside the
//! ground truth and an MCAP of Foxglove `SceneUpdate`s to scrub through.
//!
//! `report/predictions/<setting>/`:
//! - `object<id>_truth.ply`, `object<id>_<k>actions.ply` (k = 0..=5; object
//!   frame, metres), `object<id>_touches_<k>actions.ply` (the touched chart
//!   vertices, a point cloud);
//! - `predictions.mcap`: test object `i` after `k` actions at time
//!   `6·i + k` seconds: `/truth` and `/prediction` (SceneUpdate, frame
//!   `object`), `/touches` (PointCloud of the touched chart vertices).

use std::collections::BTreeMap;
use std::path::Path;

use activetouch_geometry::extent::{surface_thinness, thinness};
use activetouch_geometry::io::{write_mesh, write_points};
use activetouch_recon::baselines::touched_points;
use activetouch_recon::data::{BUDGET, Instance};
use activetouch_recon::model::Setting;
use activetouch_recon::train::{Predictor, evaluation_instance, evaluation_seed, load_run};
use activetouch_shards::Dataset;
use activetouch_shards::foxglove_convert::{color, mesh_scene, point_cloud};
use activetouch_shards::writer::McapFile;
use activetouch_training::burn::tensor::Device;
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

use crate::statistics::pearson;
use crate::test_sets::TestSet;

/// Whether the predictions take the objects' shapes: thinness (smallest
/// over largest principal extent) of the predicted surface against the
/// ground truth's, over the test objects.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ShapeTaken {
    /// Pearson's r of predicted against true thinness with no touch.
    pub thinness_r_no_touch: f64,
    /// The same after [`BUDGET`] random actions.
    pub thinness_r: f64,
    /// The test objects' ids.
    pub objects: Vec<u64>,
    /// Each object's true thinness.
    pub truth_thinness: Vec<f64>,
    /// Each object's predicted thinness with no touch.
    pub predicted_thinness_no_touch: Vec<f64>,
    /// Each object's predicted thinness after the actions.
    pub predicted_thinness: Vec<f64>,
    /// The test evaluation's per-object CD after k actions as % of its
    /// CD with none, by the ground truth's thinness class.
    #[serde(default)]
    pub classes: Vec<ThinnessClass>,
}

/// The test objects of one thinness class (`lower` ≤ thinness < `upper`)
/// and their CD after k = 0..=5 random actions as % of none: the mean over
/// the class's objects and its 95% CI's half-width.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ThinnessClass {
    /// The class's lowest thinness.
    pub lower: f64,
    /// Its bound (exclusive).
    pub upper: f64,
    /// Test objects in the class.
    pub objects: usize,
    /// Mean CD after k = 0..=5 actions as % of none.
    pub percent_of_none: Vec<f64>,
    /// Half-width of each mean's 95% interval.
    pub half_width: Vec<f64>,
}

/// The thinness classes' bounds: sheets and rods, slabs, chunky, round.
pub const THINNESS_BOUNDS: [f64; 5] = [0.0, 0.15, 0.3, 0.5, 1.0 + 1e-9];

/// The classes of `thinness` (per object) over `per_object` (per object,
/// CD after k = 0..=5 actions).
pub fn thinness_classes(thinness: &[f64], per_object: &[Vec<f64>]) -> Vec<ThinnessClass> {
    THINNESS_BOUNDS
        .windows(2)
        .filter_map(|w| {
            let members: Vec<&Vec<f64>> = thinness
                .iter()
                .zip(per_object)
                .filter(|(t, cd)| (w[0]..w[1]).contains(*t) && cd.first().is_some_and(|&c| c > 0.0))
                .map(|(_, cd)| cd)
                .collect();
            if members.is_empty() {
                return None;
            }
            let (percent_of_none, half_width) = (0..=BUDGET)
                .map(|k| {
                    let values: Vec<f64> = members
                        .iter()
                        .filter_map(|cd| cd.get(k).map(|c| 100.0 * c / cd[0]))
                        .collect();
                    crate::statistics::confidence(&values)
                })
                .unzip();
            Some(ThinnessClass {
                lower: w[0],
                upper: w[1].min(1.0),
                objects: members.len(),
                percent_of_none,
                half_width,
            })
        })
        .collect()
}

/// Time between two frames of `predictions.mcap` (one second).
const SECOND: u64 = 1_000_000_000;

/// The shapes of every setting's test set on `data`, and the first
/// `export` objects' meshes written below `out/predictions/`.
pub fn predictions(
    out: &Path,
    data: &Dataset,
    sets: &[TestSet<'_>],
    export: usize,
    device: &Device,
    progress: &dyn Fn(&str),
) -> Result<BTreeMap<Setting, ShapeTaken>> {
    let mut shapes = BTreeMap::new();
    for set in sets {
        let (setting, config, objects) = (set.setting, &set.config, &set.objects);
        let (_, model) = load_run(set.folder, device)?;
        let graph = config.graph();
        progress(&format!(
            "predictions {setting}: {} test objects, {} exported",
            objects.len(),
            export.min(objects.len())
        ));
        let dir = out.join("predictions").join(setting.name());
        if export > 0 && !objects.is_empty() {
            std::fs::create_dir_all(&dir)
                .with_context(|| format!("cannot create {}", dir.display()))?;
        }
        let mut mcap = if export > 0 && !objects.is_empty() {
            Some(McapFile::create(&dir.join("predictions.mcap"))?)
        } else {
            None
        };
        let mut taken = ShapeTaken {
            thinness_r_no_touch: f64::NAN,
            thinness_r: f64::NAN,
            objects: Vec::new(),
            truth_thinness: Vec::new(),
            predicted_thinness_no_touch: Vec::new(),
            predicted_thinness: Vec::new(),
            classes: Vec::new(),
        };
        for (i, object) in objects.iter().enumerate() {
            let exported = i < export;
            let counts: Vec<usize> = if exported {
                (0..=BUDGET).collect()
            } else {
                vec![0, BUDGET]
            };
            let instances: Vec<Instance> = counts
                .iter()
                .map(|&n| evaluation_instance(config, i, object.id, n))
                .collect();
            let meshes =
                Predictor::new(&model, &graph, config.setting, device).meshes(objects, &instances);
            let bad = meshes
                .iter()
                .flat_map(|m| m.positions.iter().flatten())
                .filter(|v| !v.is_finite())
                .count();
            if bad > 0 {
                anyhow::bail!(
                    "{}: {bad} vertex coordinates of its predictions of object {} are not \
                     finite (NaN or infinite): the model is damaged or diverged; no prediction \
                     of it was written",
                    set.folder.join("best.safetensors").display(),
                    object.id
                );
            }
            let shape_of = |k: usize| {
                let mesh = &meshes[counts.iter().position(|&n| n == k).expect("counted")];
                let seed = evaluation_seed(config, object.id, k);
                f64::from(surface_thinness(mesh, seed))
            };
            taken.objects.push(object.id);
            taken
                .truth_thinness
                .push(f64::from(thinness(&object.ground_truth)));
            taken.predicted_thinness_no_touch.push(shape_of(0));
            taken.predicted_thinness.push(shape_of(BUDGET));
            if !exported {
                continue;
            }
            let truth = data.object(object.id)?.mesh;
            let write = |name: &str, mesh: &activetouch_geometry::TriMesh| {
                let path = dir.join(name);
                write_mesh(&path, mesh).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
            };
            write(&format!("object{}_truth.ply", object.id), &truth)?;
            let file = mcap.as_mut().expect("exporting");
            for (&k, mesh) in counts.iter().zip(&meshes) {
                write(&format!("object{}_{k}actions.ply", object.id), mesh)?;
                let touches = touched_points(object, &instances[k].actions);
                if !touches.is_empty() {
                    let path = dir.join(format!("object{}_touches_{k}actions.ply", object.id));
                    write_points(&path, &touches)
                        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
                }
                let t = ((BUDGET as u64 + 1) * i as u64 + k as u64) * SECOND;
                let truth_color = color(0.95, 0.6, 0.25, 0.35);
                file.write(
                    "/truth",
                    t,
                    &mesh_scene(&truth, "truth", "object", truth_color, t),
                )?;
                let predicted_color = color(0.6, 0.7, 0.85, 1.0);
                file.write(
                    "/prediction",
                    t,
                    &mesh_scene(mesh, "prediction", "object", predicted_color, t),
                )?;
                file.write("/touches", t, &point_cloud(&touches, "object", t))?;
            }
        }
        if let Some(file) = mcap {
            file.finish()?;
        }
        taken.thinness_r_no_touch =
            pearson(&taken.truth_thinness, &taken.predicted_thinness_no_touch);
        taken.thinness_r = pearson(&taken.truth_thinness, &taken.predicted_thinness);
        // (The test evaluation's per-object curves are over the same
        // objects in the same order.)
        if set.test.per_object.len() == objects.len() {
            taken.classes = thinness_classes(&taken.truth_thinness, &set.test.per_object);
        }
        shapes.insert(setting, taken);
    }
    Ok(shapes)
}

/// The report's section on [`ShapeTaken`] (empty without any).
pub fn markdown(shapes: &BTreeMap<Setting, ShapeTaken>, exported: bool) -> String {
    if shapes.is_empty() {
        return String::new();
    }
    let mut md = format!(
        "## Is the shape taken? Thinness of the prediction against the ground truth's\n\n\
         Thinness is the smallest over the largest principal extent (1 for a ball, near 0 for a sheet \
         or a rod); Pearson's r over the test objects of the predicted surface's thinness against the \
         ground truth's, with no touch and after {BUDGET} random actions (the test evaluation's).\n\n\
         | setting | objects | r, no touch | r, {BUDGET} actions | mean true thinness | mean predicted, {BUDGET} actions |\n\
         |---|---|---|---|---|---|\n"
    );
    for s in Setting::ALL {
        if let Some(t) = shapes.get(&s) {
            let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
            md.push_str(&format!(
                "| {} | {} | {:.3} | {:.3} | {:.3} | {:.3} |\n",
                s.label(),
                t.objects.len(),
                t.thinness_r_no_touch,
                t.thinness_r,
                mean(&t.truth_thinness),
                mean(&t.predicted_thinness)
            ));
        }
    }
    // (Reports from before the classes, or without a test curve, have none.)
    if shapes.values().any(|t| !t.classes.is_empty()) {
        md.push_str(&format!(
        "\nBy the ground truth's thinness: the test evaluation's CD after k random actions as % of \
         none, mean over the class's objects ± the 95% CI's half-width.\n\n\
         | setting | thinness | objects |{}\n|---|---|---|{}\n",
        (0..=BUDGET).map(|k| format!(" {k} |")).collect::<String>(),
        "---|".repeat(BUDGET + 1)
    ));
        for s in Setting::ALL {
            for c in shapes.get(&s).map_or(&[][..], |t| &t.classes[..]) {
                let cells: String = c
                    .percent_of_none
                    .iter()
                    .zip(&c.half_width)
                    .map(|(m, h)| format!(" {m:.1} ± {h:.1} |"))
                    .collect();
                md.push_str(&format!(
                    "| {} | {:.2}–{:.2} | {} |{cells}\n",
                    s.label(),
                    c.lower,
                    c.upper,
                    c.objects
                ));
            }
        }
    }
    if exported {
        md.push_str(
            "\nThe first test objects' predictions after 0..5 actions are in `predictions/<setting>/` \
             beside their ground truth (PLY), and in `predictions.mcap` there to scrub through in \
             Foxglove (object i after k actions at 6·i + k seconds).\n",
        );
    }
    md.push('\n');
    md
}
