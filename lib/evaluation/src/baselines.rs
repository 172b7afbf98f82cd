//! Where the learned model stands between trivial uses of the touches and
//! the best its output can do, per setting, on the test objects and the
//! random actions of its own test evaluation (`activetouch_recon::
//! baselines`): the convex hull of the touched points, the training object
//! nearest to them, and the chart sphere fitted directly to the ground
//! truth; beside them the model's CD with no touch and after 5 actions.

use activetouch_shards::Split;
use std::collections::BTreeMap;

use activetouch_recon::baselines::{
    DirectFit, TrainingShapes, convex_hull_chamfer, direct_fit, nearest_training_shape_chamfer,
};
use activetouch_recon::data::BUDGET;
use activetouch_recon::model::Setting;
use activetouch_recon::train::{evaluation_actions, evaluation_seed, load_split, mesh_chamfer};
use activetouch_shards::Dataset;
use anyhow::Result;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::statistics::confidence;
use crate::test_sets::TestSet;

/// A mean over test objects (m²) with the half-width of its 95% interval.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct MeanCd {
    /// The mean CD (m²).
    pub mean: f64,
    /// Half-width of its 95% confidence interval (m²).
    pub ci95: f64,
    /// The objects it is over.
    pub objects: usize,
}

impl MeanCd {
    fn of(values: &[f64]) -> Option<MeanCd> {
        (!values.is_empty()).then(|| {
            let (mean, ci95) = confidence(values);
            MeanCd {
                mean,
                ci95,
                objects: values.len(),
            }
        })
    }
}

/// One setting's yardsticks, CD (m²) after [`BUDGET`] random actions (the
/// model's test evaluation's actions and sampling seeds).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Baselines {
    /// The random actions taken (the budget).
    pub actions: usize,
    /// The model with no touch and after the actions.
    pub model_no_touch: Option<MeanCd>,
    /// The model after the actions.
    pub model: Option<MeanCd>,
    /// The convex hull of the touched chart vertices (objects with one).
    pub convex_hull: Option<MeanCd>,
    /// The training object nearest to the touched vertices.
    pub nearest_training_object: Option<MeanCd>,
    /// The vision charts' sphere fitted to the ground truth (no touch, no
    /// network; `steps` Adam steps): the representation's floor.
    pub direct_fit: Option<MeanCd>,
    /// Adam steps of the direct fit.
    pub direct_fit_steps: usize,
}

/// The baselines of every setting's test set on `data`. The direct fit
/// depends only on the sphere and the object, so it is computed once per
/// sphere radius.
pub fn baselines(
    data: &Dataset,
    sets: &[TestSet<'_>],
    fit: DirectFit,
    progress: &dyn Fn(&str),
) -> Result<BTreeMap<Setting, Baselines>> {
    let mut fits: BTreeMap<(u64, u64), f64> = BTreeMap::new();
    let mut out = BTreeMap::new();
    for set in sets {
        let (setting, config, test, test_objects) =
            (set.setting, &set.config, set.test, &set.objects);
        let training = load_split(
            config,
            data,
            Split::ReconstructionTrain,
            config.max_train_objects,
        )?;
        let shapes = TrainingShapes::new(&training);
        progress(&format!(
            "baselines {setting}: {} test objects against {} training shapes",
            test_objects.len(),
            shapes.len()
        ));
        let per_object: Vec<(Option<f64>, Option<f64>)> = test_objects
            .par_iter()
            .map(|object| {
                let actions = evaluation_actions(config, object.id, BUDGET);
                let seed = evaluation_seed(config, object.id, BUDGET);
                (
                    convex_hull_chamfer(object, &actions, config, seed),
                    nearest_training_shape_chamfer(&shapes, object, &actions, config, seed),
                )
            })
            .collect();
        let radius = config.architecture.sphere_radius_m.to_bits();
        let missing: Vec<usize> = (0..test_objects.len())
            .filter(|&o| !fits.contains_key(&(radius, test_objects[o].id)))
            .collect();
        if fit.steps > 0 && !missing.is_empty() {
            progress(&format!(
                "baselines {setting}: the sphere fitted to {} objects ({} steps each)",
                missing.len(),
                fit.steps
            ));
            let graph = config.graph();
            let fitted: Vec<(u64, f64)> = missing
                .par_iter()
                .map(|&o| {
                    let object = &test_objects[o];
                    let seed = evaluation_seed(config, object.id, 0);
                    let mesh = direct_fit(&graph, &object.ground_truth, fit, seed);
                    (
                        object.id,
                        mesh_chamfer(&mesh, &object.ground_truth, config, seed),
                    )
                })
                .collect();
            for (id, cd) in fitted {
                fits.insert((radius, id), cd);
            }
        }
        let column = |k: usize| -> Vec<f64> {
            test.per_object
                .iter()
                .filter_map(|c| c.get(k).copied())
                .collect()
        };
        let hull: Vec<f64> = per_object.iter().filter_map(|p| p.0).collect();
        let nearest: Vec<f64> = per_object.iter().filter_map(|p| p.1).collect();
        let direct: Vec<f64> = test_objects
            .iter()
            .filter_map(|o| fits.get(&(radius, o.id)).copied())
            .collect();
        out.insert(
            setting,
            Baselines {
                actions: BUDGET,
                model_no_touch: MeanCd::of(&column(0)),
                model: MeanCd::of(&column(BUDGET)),
                convex_hull: MeanCd::of(&hull),
                nearest_training_object: MeanCd::of(&nearest),
                direct_fit: if fit.steps > 0 {
                    MeanCd::of(&direct)
                } else {
                    None
                },
                direct_fit_steps: fit.steps,
            },
        );
    }
    Ok(out)
}

/// The report's section on [`Baselines`] (empty without any).
pub fn markdown(baselines: &BTreeMap<Setting, Baselines>) -> String {
    if baselines.is_empty() {
        return String::new();
    }
    let cell = |c: &Option<MeanCd>| match c {
        Some(c) if c.ci95.is_finite() => format!("{:.3e} ± {:.1e}", c.mean, c.ci95),
        Some(c) => format!("{:.3e}", c.mean),
        None => "–".into(),
    };
    let steps = baselines
        .values()
        .map(|b| b.direct_fit_steps)
        .max()
        .unwrap_or(0);
    let mut md = format!(
        "## Where the model stands: CD (m²) after {BUDGET} random actions against what the touches give without learning\n\n\
         On the test objects and actions of each setting's reconstruction run (mean ± 95% CI over test objects). \
         *Convex hull*: the hull of every touched chart vertex as the prediction (on the objects \
         with touches). *Nearest training object*: the reconstruction_train object whose ground truth lies closest to \
         the touched vertices (mean squared distance), its ground truth as the prediction. *Sphere fitted to the \
         truth*: the vision charts' sphere the model deforms, fitted by {steps} Adam steps on the Chamfer \
         distance to the object's own ground truth, no network and no touch: about the best the model's output \
         can do.\n\n\
         | setting | model, no touch | model, {BUDGET} actions | convex hull of touches | nearest training object | sphere fitted to the truth |\n\
         |---|---|---|---|---|---|\n"
    );
    for s in Setting::ALL {
        if let Some(b) = baselines.get(&s) {
            md.push_str(&format!(
                "| {} | {} | {} | {} | {} | {} |\n",
                s.label(),
                cell(&b.model_no_touch),
                cell(&b.model),
                cell(&b.convex_hull),
                cell(&b.nearest_training_object),
                cell(&b.direct_fit)
            ));
        }
    }
    md.push('\n');
    md
}
