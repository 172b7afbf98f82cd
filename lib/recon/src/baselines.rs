//! What the touches give without learning, and the best the chart sphere
//! can do: the yardsticks a trained model is placed between (not part of
//! the paper; its Table 1 compares models only).
//!
//! - [`convex_hull_of_touches`]: the convex hull of every touched chart
//!   vertex of the actions taken, as the prediction.
//! - [`nearest_training_shape`]: the training object whose ground-truth
//!   surface lies closest to the touched vertices (mean squared distance),
//!   its ground truth as the prediction: shape retrieval by touch.
//! - [`direct_fit`]: the vision charts' sphere (the mesh the model deforms)
//!   fitted to the object's own ground truth by Adam on its vertices, no
//!   network and no touch: how well the chart mesh can represent the object
//!   in `steps` steps, the floor of what the model's output can reach.
//!
//! Every CD here is the evaluation's ([`mesh_chamfer`], or its point-cloud
//! form for the retrieved shape), so it pairs with the model's per-object
//! CDs.

use activetouch_geometry::TriMesh;
use activetouch_geometry::chamfer::{IndexedCloud, chamfer_distance};
use activetouch_geometry::error::MeshSource;
use activetouch_geometry::hull::ConvexHull;
use activetouch_geometry::point::Point;
use activetouch_geometry::rng::{derive_seed_path, rng};
use activetouch_geometry::sample::{draw_triangle, padded_area_cdf};
use rand::RngExt;

use crate::data::ObjectData;
use crate::graph::MeshGraph;
use crate::layers::MASK_TOUCH;
use crate::train::{ReconConfig, mesh_chamfer, subsample};

/// Every touched chart vertex (object frame, metres) of `actions` on
/// `object`: the slots whose class is a touch (a finger that touched
/// nothing contributes none).
pub fn touched_points(object: &ObjectData, actions: &[usize]) -> Vec<Point> {
    actions
        .iter()
        .flat_map(|&a| &object.charts[a])
        .filter(|slot| slot.class == MASK_TOUCH)
        .flat_map(|slot| slot.vertices.iter().copied())
        .collect()
}

/// The convex hull of the touched points of `actions` (a flat one for
/// touches in a plane), or `None` when there are too few to make one.
pub fn convex_hull_of_touches(object: &ObjectData, actions: &[usize]) -> Option<TriMesh> {
    let points = touched_points(object, actions);
    let source = MeshSource::generated(format!("touches of object {}", object.id));
    ConvexHull::of_points(&points, &source)
        .ok()
        .map(|hull| hull.mesh().clone())
}

/// The evaluation CD (m²) of the convex hull of `actions`' touches against
/// `object`'s ground truth, with the evaluation's `seed`; `None` without a
/// hull.
pub fn convex_hull_chamfer(
    object: &ObjectData,
    actions: &[usize],
    config: &ReconConfig,
    seed: u64,
) -> Option<f64> {
    convex_hull_of_touches(object, actions)
        .map(|hull| mesh_chamfer(&hull, &object.ground_truth, config, seed))
}

/// Training shapes to retrieve from: each training object's ground truth
/// with its k-d tree.
pub struct TrainingShapes<'a> {
    objects: Vec<&'a ObjectData>,
    clouds: Vec<IndexedCloud<'a>>,
}

impl<'a> TrainingShapes<'a> {
    /// Indexes the ground truth of every object of `objects` (those with
    /// an empty ground truth are left out).
    pub fn new(objects: &'a [ObjectData]) -> TrainingShapes<'a> {
        let objects: Vec<&'a ObjectData> = objects
            .iter()
            .filter(|o| !o.ground_truth.is_empty())
            .collect();
        let clouds = objects
            .iter()
            .map(|o| IndexedCloud::new(&o.ground_truth))
            .collect();
        TrainingShapes { objects, clouds }
    }

    /// The number of shapes.
    pub fn len(&self) -> usize {
        self.clouds.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.clouds.is_empty()
    }

    /// The object whose ground truth lies closest to `touched` (the mean
    /// squared distance of the touched points to its nearest ground-truth
    /// point, lowest first; ties to the first), or `None` without touches.
    pub fn nearest(&self, touched: &[Point]) -> Option<&'a ObjectData> {
        if touched.is_empty() {
            return None;
        }
        self.clouds
            .iter()
            .map(|cloud| cloud.mean_squared_distance_from(touched))
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| self.objects[i])
    }
}

/// The CD (m²) of the training object closest to `actions`' touches
/// ([`TrainingShapes::nearest`]) against `object`'s ground truth: both
/// clouds subsampled to the evaluation's size with `seed`, averaged over
/// its samplings as [`mesh_chamfer`] does. `None` without touches.
pub fn nearest_training_shape_chamfer(
    shapes: &TrainingShapes<'_>,
    object: &ObjectData,
    actions: &[usize],
    config: &ReconConfig,
    seed: u64,
) -> Option<f64> {
    let retrieved = shapes.nearest(&touched_points(object, actions))?;
    let samplings = config.eval_samplings.max(1);
    Some(
        (0..samplings)
            .map(|s| {
                let seed = derive_seed_path(seed, &[s as u64]);
                chamfer_distance(
                    &subsample(&retrieved.ground_truth, config.eval_points, seed),
                    &subsample(&object.ground_truth, config.eval_points, seed),
                )
            })
            .sum::<f64>()
            / samplings as f64,
    )
}

/// The retrieval itself, for pictures and tests: the id of the training
/// object [`nearest_training_shape_chamfer`] uses.
pub fn nearest_training_shape(
    shapes: &TrainingShapes<'_>,
    object: &ObjectData,
    actions: &[usize],
) -> Option<u64> {
    shapes
        .nearest(&touched_points(object, actions))
        .map(|o| o.id)
}

/// The direct fit's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DirectFit {
    /// Adam steps.
    pub steps: usize,
    /// Points drawn on the mesh and from the ground truth at each step.
    pub points: usize,
    /// Adam's step size (metres: the vertices are the parameters).
    pub learning_rate: f32,
}

impl Default for DirectFit {
    /// 600 steps of 3,000 points a side at 1 mm.
    fn default() -> Self {
        DirectFit {
            steps: 600,
            points: 3000,
            learning_rate: 1e-3,
        }
    }
}

/// The vision charts of `graph` (the sphere the model deforms, without its
/// touch slots) with their vertices fitted to `ground_truth` by Adam on the
/// Chamfer distance ([`DirectFit`]; β = 0.9, 0.999, ε = 1e-8). Each step
/// draws `points` points on the current surface (faces by area, uniform
/// barycentric weights) and as many from the ground truth; the gradient of
/// each squared distance flows to the three corners of its point's face by
/// its weights (the draw's dependence on the areas is not differentiated,
/// as in the model's loss).
pub fn direct_fit(graph: &MeshGraph, ground_truth: &[Point], fit: DirectFit, seed: u64) -> TriMesh {
    let faces: Vec<[u32; 3]> = graph.faces[..graph.vision_faces].to_vec();
    let mut vertices: Vec<Point> = graph.initial[..graph.vision_vertices].to_vec();
    if ground_truth.is_empty() || fit.points == 0 {
        return TriMesh::new(vertices, faces);
    }
    let (beta1, beta2, eps) = (0.9f32, 0.999f32, 1e-8f32);
    let mut m = vec![[0.0f32; 3]; vertices.len()];
    let mut v = vec![[0.0f32; 3]; vertices.len()];
    for step in 0..fit.steps {
        let mut r = rng(derive_seed_path(
            seed,
            &[activetouch_geometry::rng::streams::DIRECT_FIT, step as u64],
        ));
        let cdf = padded_area_cdf(faces.iter().map(|f| f.map(|i| vertices[i as usize])));
        // Each drawn point: its face and corner weights.
        let draws: Vec<(usize, [f32; 3])> = (0..fit.points)
            .map(|_| {
                let t = draw_triangle(&cdf, &mut r);
                let s = r.random::<f32>().sqrt();
                let w = r.random::<f32>();
                (t, [1.0 - s, s * (1.0 - w), s * w])
            })
            .collect();
        let predicted: Vec<Point> = draws
            .iter()
            .map(|&(t, w)| {
                let [a, b, c] = faces[t].map(|i| vertices[i as usize]);
                [0, 1, 2].map(|k| w[0] * a[k] + w[1] * b[k] + w[2] * c[k])
            })
            .collect();
        let truth: Vec<Point> = (0..fit.points)
            .map(|_| ground_truth[r.random_range(0..ground_truth.len())])
            .collect();
        let truth_cloud = IndexedCloud::new(&truth);
        let predicted_cloud = IndexedCloud::new(&predicted);
        // dCD/dp for every drawn point p.
        let mut grad_points = vec![[0.0f32; 3]; predicted.len()];
        let (np, nt) = (predicted.len() as f32, truth.len() as f32);
        for (i, p) in predicted.iter().enumerate() {
            let q = truth[truth_cloud.nearest_index(p)];
            for k in 0..3 {
                grad_points[i][k] += 2.0 * (p[k] - q[k]) / np;
            }
        }
        for q in &truth {
            let i = predicted_cloud.nearest_index(q);
            for k in 0..3 {
                grad_points[i][k] += 2.0 * (predicted[i][k] - q[k]) / nt;
            }
        }
        let mut grad = vec![[0.0f32; 3]; vertices.len()];
        for (&(t, w), g) in draws.iter().zip(&grad_points) {
            for (corner, &weight) in faces[t].iter().zip(&w) {
                for k in 0..3 {
                    grad[*corner as usize][k] += weight * g[k];
                }
            }
        }
        let t = (step + 1) as i32;
        let (c1, c2) = (1.0 - beta1.powi(t), 1.0 - beta2.powi(t));
        for ((x, g), (m, v)) in vertices.iter_mut().zip(&grad).zip(m.iter_mut().zip(&mut v)) {
            for k in 0..3 {
                m[k] = beta1 * m[k] + (1.0 - beta1) * g[k];
                v[k] = beta2 * v[k] + (1.0 - beta2) * g[k] * g[k];
                x[k] -= fit.learning_rate * (m[k] / c1) / ((v[k] / c2).sqrt() + eps);
            }
        }
    }
    TriMesh::new(vertices, faces)
}

#[cfg(test)]
mod tests;
