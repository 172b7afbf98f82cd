//! Chamfer distance and F1 scores between point clouds (assets/paper.md §7):
//!
//! CD(S, Ŝ) = mean_{p∈S} min_{q∈Ŝ} ‖p − q‖² + mean_{q∈Ŝ} min_{p∈S} ‖q − p‖²
//!
//! (squared L2, the mean in each direction, the two directions summed; units
//! are square metres for clouds in metres). Nearest neighbours come from a
//! k-d tree (kiddo); queries run on rayon's pool. Per-point distances are
//! summed sequentially in f64, so the result does not depend on thread count.

use kiddo::leaf_strategy::FlatVec;
use kiddo::{Eytzinger, KdTree, SquaredEuclidean};
use rayon::prelude::*;

use crate::mesh::TriMesh;
use crate::point::Point;
use crate::rng::derive_seed;
use crate::sample::SurfaceSampler;

/// The k-d tree: flat leaves of 16 points. On 30,000 surface samples this
/// queried 30–35 % faster than kiddo's default `ImmutableKdTree` (arenas of 32)
/// for a build about as fast (see `benches/chamfer.rs`).
type Tree = KdTree<f32, u32, Eytzinger, FlatVec<f32, u32, 3, 16>, 3, 16>;

/// Points per chunk of parallel queries.
const QUERY_CHUNK: usize = 2048;

/// A point cloud with its k-d tree, built once and queried many times (for
/// example a ground-truth cloud compared with many predictions).
pub struct IndexedCloud<'a> {
    points: &'a [Point],
    tree: Tree,
}

impl<'a> IndexedCloud<'a> {
    /// Builds the tree. Panics on an empty cloud: nearest neighbours of
    /// nothing are undefined, and callers check sizes first.
    pub fn new(points: &'a [Point]) -> Self {
        assert!(!points.is_empty(), "cannot index an empty point cloud");
        let tree = Tree::new_from_slice(points).expect("k-d tree construction");
        Self { points, tree }
    }

    pub fn points(&self) -> &'a [Point] {
        self.points
    }

    /// Squared distance from `p` to its nearest point in the cloud.
    #[inline]
    pub fn nearest_squared_distance(&self, p: &Point) -> f32 {
        self.tree
            .query(p)
            .nearest_one::<SquaredEuclidean<f32>>()
            .execute()
            .distance
    }

    /// The index (into [`points`](Self::points)) of the point nearest to
    /// `p` (a gradient of the Chamfer distance needs which point, not only
    /// how far).
    #[inline]
    pub fn nearest_index(&self, p: &Point) -> usize {
        self.tree
            .query(p)
            .nearest_one::<SquaredEuclidean<f32>>()
            .execute()
            .item as usize
    }

    /// Squared nearest-neighbour distance of every query point, in order.
    pub fn nearest_squared_distances(&self, queries: &[Point]) -> Vec<f32> {
        let mut out = vec![0.0f32; queries.len()];
        out.par_chunks_mut(QUERY_CHUNK)
            .zip(queries.par_chunks(QUERY_CHUNK))
            .for_each(|(dst, src)| {
                for (d, q) in dst.iter_mut().zip(src) {
                    *d = self.nearest_squared_distance(q);
                }
            });
        out
    }

    /// Mean squared nearest-neighbour distance from `queries` to this cloud
    /// (one direction of the Chamfer distance).
    pub fn mean_squared_distance_from(&self, queries: &[Point]) -> f64 {
        mean(&self.nearest_squared_distances(queries))
    }
}

fn mean(values: &[f32]) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    values.iter().map(|&v| v as f64).sum::<f64>() / values.len() as f64
}

/// The two directions of a Chamfer distance (square metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChamferParts {
    /// mean over `a` of the squared distance to the nearest point of `b`.
    pub a_to_b: f64,
    /// mean over `b` of the squared distance to the nearest point of `a`.
    pub b_to_a: f64,
}

impl ChamferParts {
    pub fn total(&self) -> f64 {
        self.a_to_b + self.b_to_a
    }
}

/// Both directions between two indexed clouds.
pub fn chamfer_parts(a: &IndexedCloud<'_>, b: &IndexedCloud<'_>) -> ChamferParts {
    let (a_to_b, b_to_a) = rayon::join(
        || b.mean_squared_distance_from(a.points),
        || a.mean_squared_distance_from(b.points),
    );
    ChamferParts { a_to_b, b_to_a }
}

/// Chamfer distance between two point clouds (square metres), trees included.
/// Panics when either cloud is empty.
pub fn chamfer_distance(a: &[Point], b: &[Point]) -> f64 {
    let (ia, ib) = rayon::join(|| IndexedCloud::new(a), || IndexedCloud::new(b));
    chamfer_parts(&ia, &ib).total()
}

/// The Chamfer distance by brute force, O(|a|·|b|): the reference the k-d tree
/// version is tested against.
pub fn chamfer_distance_brute_force(a: &[Point], b: &[Point]) -> f64 {
    let one_way = |from: &[Point], to: &[Point]| -> f64 {
        let d: Vec<f32> = from
            .par_iter()
            .map(|p| {
                to.iter()
                    .map(|q| crate::point::squared_distance(*p, *q))
                    .fold(f32::INFINITY, f32::min)
            })
            .collect();
        mean(&d)
    };
    one_way(a, b) + one_way(b, a)
}

/// Precision, recall and their harmonic mean at a distance threshold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct F1Score {
    /// Distance threshold τ (metres, not squared).
    pub threshold: f32,
    /// Share of predicted points within τ of a ground-truth point.
    pub precision: f64,
    /// Share of ground-truth points within τ of a predicted point.
    pub recall: f64,
    /// 2PR/(P+R), 0 when both are 0.
    pub f1: f64,
}

fn share_within(squared: &[f32], threshold: f32) -> f64 {
    let t2 = threshold * threshold;
    if squared.is_empty() {
        return 0.0;
    }
    squared.iter().filter(|&&d| d <= t2).count() as f64 / squared.len() as f64
}

fn f1_from(pred_to_gt: &[f32], gt_to_pred: &[f32], threshold: f32) -> F1Score {
    let precision = share_within(pred_to_gt, threshold);
    let recall = share_within(gt_to_pred, threshold);
    let f1 = if precision + recall > 0.0 {
        2.0 * precision * recall / (precision + recall)
    } else {
        0.0
    };
    F1Score {
        threshold,
        precision,
        recall,
        f1,
    }
}

/// F1 at distance threshold `threshold` (metres) of `predicted` against
/// `ground_truth`.
pub fn f1_score(predicted: &[Point], ground_truth: &[Point], threshold: f32) -> F1Score {
    let (ip, ig) = rayon::join(
        || IndexedCloud::new(predicted),
        || IndexedCloud::new(ground_truth),
    );
    let (p2g, g2p) = rayon::join(
        || ig.nearest_squared_distances(predicted),
        || ip.nearest_squared_distances(ground_truth),
    );
    f1_from(&p2g, &g2p, threshold)
}

/// The appendix's evaluation protocol: 30,000 points per mesh, the mean over
/// 3 independent samplings; and the F1 threshold τ (metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvaluationProtocol {
    pub points: usize,
    pub samplings: usize,
    /// τ of F1^τ (metres); F1^2τ uses twice this.
    pub f1_threshold: f32,
}

impl Default for EvaluationProtocol {
    fn default() -> Self {
        Self {
            points: 30_000,
            samplings: 3,
            // 1 cm: 3 % of the default objects' longest side (0.3226 m; 2 % of
            // the appendix's 0.5 m).
            f1_threshold: 0.01,
        }
    }
}

/// Metrics of a predicted mesh against a target mesh, each the mean over the
/// protocol's samplings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeshComparison {
    /// Chamfer distance (square metres).
    pub chamfer: f64,
    /// F1 at τ.
    pub f1_tau: f64,
    /// F1 at 2τ.
    pub f1_2tau: f64,
}

/// Compares two meshes by the protocol: for each sampling `s`, both meshes are
/// sampled with seeds derived from `(seed, s)`; CD and F1 are averaged.
pub fn compare_meshes(
    predicted: &TriMesh,
    target: &TriMesh,
    protocol: &EvaluationProtocol,
    seed: u64,
) -> MeshComparison {
    let sp = SurfaceSampler::new(predicted);
    let st = SurfaceSampler::new(target);
    let mut sum = MeshComparison {
        chamfer: 0.0,
        f1_tau: 0.0,
        f1_2tau: 0.0,
    };
    for s in 0..protocol.samplings {
        let base = derive_seed(seed, s as u64);
        let p = sp.sample(protocol.points, derive_seed(base, 0));
        let t = st.sample(protocol.points, derive_seed(base, 1));
        let (ip, it) = rayon::join(|| IndexedCloud::new(&p), || IndexedCloud::new(&t));
        let (p2t, t2p) = rayon::join(
            || it.nearest_squared_distances(&p),
            || ip.nearest_squared_distances(&t),
        );
        sum.chamfer += mean(&p2t) + mean(&t2p);
        sum.f1_tau += f1_from(&p2t, &t2p, protocol.f1_threshold).f1;
        sum.f1_2tau += f1_from(&p2t, &t2p, 2.0 * protocol.f1_threshold).f1;
    }
    let n = protocol.samplings.max(1) as f64;
    MeshComparison {
        chamfer: sum.chamfer / n,
        f1_tau: sum.f1_tau / n,
        f1_2tau: sum.f1_2tau / n,
    }
}

/// Chamfer distance of a predicted mesh against a fixed ground-truth cloud
/// (already indexed): the prediction is sampled `protocol.samplings` times
/// with seeds derived from `seed`, and the CDs averaged. This is the form the
/// oracle and the policies use, with the stored 30,000-point ground truth.
pub fn chamfer_mesh_to_cloud(
    predicted: &TriMesh,
    ground_truth: &IndexedCloud<'_>,
    protocol: &EvaluationProtocol,
    seed: u64,
) -> f64 {
    let sp = SurfaceSampler::new(predicted);
    let mut total = 0.0;
    for s in 0..protocol.samplings {
        let p = sp.sample(protocol.points, derive_seed(seed, s as u64));
        let ip = IndexedCloud::new(&p);
        total += chamfer_parts(&ip, ground_truth).total();
    }
    total / protocol.samplings.max(1) as f64
}

/// The paper's measure of CD curves, one per object (its CD after 0, 1, …
/// actions): the mean over objects of each object's 100·CD_k / CD_0, as the
/// authors' release computes "CD after k actions as % of the initial CD".
/// Objects whose initial CD is not a positive number are left out; no
/// object gives an empty curve.
pub fn mean_percent_of_initial(curves: &[Vec<f64>]) -> Vec<f64> {
    let used: Vec<&Vec<f64>> = curves
        .iter()
        .filter(|c| c.first().is_some_and(|&c0| c0.is_finite() && c0 > 0.0))
        .collect();
    let len = used.iter().map(|c| c.len()).min().unwrap_or(0);
    (0..len)
        .map(|k| used.iter().map(|c| 100.0 * c[k] / c[0]).sum::<f64>() / used.len() as f64)
        .collect()
}

/// The mean curve: mean over objects of CD_k, k up to the shortest curve.
pub fn mean_curve(curves: &[Vec<f64>]) -> Vec<f64> {
    let len = curves.iter().map(|c| c.len()).min().unwrap_or(0);
    (0..len)
        .map(|k| curves.iter().map(|c| c[k]).sum::<f64>() / curves.len() as f64)
        .collect()
}

/// The ratio of the mean CDs, 100·mean(CD_k) / mean(CD_0): not the paper's
/// measure (a few objects with large CDs dominate it), kept beside it.
pub fn percent_of_mean_initial(curves: &[Vec<f64>]) -> Vec<f64> {
    let mean = mean_curve(curves);
    mean.iter().map(|m| 100.0 * m / mean[0]).collect()
}
