//! Touch locality: an optional change to the paper's graph (issue 19), not
//! part of the method of appendix C.2.
//!
//! In the paper's graph (assets/paper.md §4) every touch slot's centre is
//! joined to every vision-chart border vertex, and the adjacency is
//! row-normalised, so what a border vertex hears of the touches is one
//! mean over the 20 slot centres, the same for every border vertex: where a
//! touch lies relative to a vertex has to be computed by the ReLUs from
//! that mean and the vertex's own position. `assets/results/mid/ablations.md`
//! measures that the model learns this too slowly for a CPU's training
//! budget. With a locality scale σ > 0 every vision vertex p (all of them,
//! not only borders) also hears the *touched* slots' centres c_j weighted
//! by w_j = softmax_j(−|p − c_j|² / σ²) (the nearest touch dominates), as
//! one extra neighbour in the row normalisation (`messages`), and/or gets
//! the weighted offset Σ_j w_j (c_j − p) / σ as an input feature through a
//! linear layer (`offsets`). The weights are computed from the current
//! positions at every deformation and carry no gradient.

use burn::tensor::activation::softmax;
use burn::tensor::{Device, Int, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use super::graph::MeshGraph;
use super::layers::MASK_TOUCH;

/// Which of the two locality paths are on (with σ > 0).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum LocalityPaths {
    /// The nearest touches' messages in every vision vertex's aggregation.
    Messages,
    /// The weighted offset to the nearest touches as an input feature.
    Offsets,
    /// Both.
    #[default]
    Both,
}

impl LocalityPaths {
    pub fn messages(self) -> bool {
        matches!(self, LocalityPaths::Messages | LocalityPaths::Both)
    }

    pub fn offsets(self) -> bool {
        matches!(self, LocalityPaths::Offsets | LocalityPaths::Both)
    }
}

/// How a vertex's locality weights over the touched slots are normalised.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum LocalityWeights {
    /// w_j = softmax_j(−|p − c_j|² / σ²): the weights of every vision vertex
    /// sum to 1 whenever the instance has a touch, however far the touches
    /// are (with a single touch every vertex hears it with weight 1).
    #[default]
    Softmax,
    /// w_j = e^(−|p − c_j|²/σ²) / (e^(−1) + Σ_k e^(−|p − c_k|²/σ²)): the
    /// softmax with one more, "nothing here", option whose logit is that of
    /// a touch at distance σ. A vertex within σ of a touch mostly hears it;
    /// one far from every touch hears nearly nothing (its weights sum to
    /// about 0), so a touch acts locally however few touches there are.
    Gated,
}

/// Which GCN layers hear the dense touch edges of the paper's graph (every
/// slot centre joined to every vision border vertex, assets/paper.md §4).
/// Without them a layer aggregates over the vision charts' own graph, and
/// hears the touches through the touch locality alone (so "hidden_layers"
/// and "none" need `touch_locality_m` > 0 to hear any touch there).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum TouchEdges {
    /// Every layer (the paper's graph).
    #[default]
    AllLayers,
    /// The hidden layers; the output layer aggregates over the vision
    /// graph (and the locality) only, so a vertex's offset is not the
    /// same mean over the touches for every border vertex.
    HiddenLayers,
    /// No layer: touches reach the vision charts through the locality.
    None,
}

/// The `[architecture]` table of a reconstruction config: departures from
/// the paper's model, all off by default (the paper's values).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ReconArchitecture {
    /// σ of the touch locality (metres); 0 = the paper's graph alone.
    pub touch_locality_m: f64,
    /// Which locality paths σ turns on.
    pub locality_paths: LocalityPaths,
    /// How the weights over the touched slots are normalised.
    pub locality_weights: LocalityWeights,
    /// Standard deviation of the mask embedding's initial N(0, s²) (burn's
    /// and PyTorch's default, the release's: 1).
    pub mask_init_std: f64,
    /// Radius of the sphere the vision charts start on (metres): the
    /// release's 0.25 by default, sized so that it encloses every object of
    /// longest side 1/3.1 m. A model must first pull every vertex in to the
    /// object's surface; a smaller sphere starts closer (a departure for
    /// short trainings, docs/src/guides/reconstruction.md).
    pub sphere_radius_m: f64,
    /// Width of the global touch code's encoder (`recon::touch_code`); 0 =
    /// off, the paper's model.
    pub touch_code_width: usize,
    /// Identity skips around the GCNs' hidden layers (`layers::GcnBlocks`);
    /// false = the paper's plain stack.
    pub gcn_residual: bool,
    /// A layer normalisation in every hidden GCN layer before its ReLU;
    /// false = the paper's.
    pub gcn_layer_norm: bool,
    /// How the GCNs' weights and biases start (`layers::GcnInit`): the
    /// release's by default.
    pub gcn_init: crate::layers::GcnInit,
    /// With `gcn_init = "sphere"`: the output layers' weights as a
    /// fraction of burn's default draw.
    pub start_output_scale: f64,
    /// Which GCN layers hear the paper's dense touch edges.
    pub touch_edges: TouchEdges,
    /// With the locality's offsets: also the touched surfaces' orientation
    /// as input features of every vision vertex, the locality-weighted
    /// normal of the touched charts (3) and the weighted signed distance
    /// to their planes (1, in σ), so that two opposite touches say how
    /// thin the object is there ([`LocalTouch::offsets`]).
    pub touch_planes: bool,
}

impl Default for ReconArchitecture {
    fn default() -> Self {
        ReconArchitecture {
            touch_locality_m: 0.0,
            locality_paths: LocalityPaths::Both,
            locality_weights: LocalityWeights::Softmax,
            mask_init_std: 1.0,
            sphere_radius_m: crate::sphere::RADIUS as f64,
            touch_code_width: 0,
            gcn_residual: false,
            gcn_layer_norm: false,
            gcn_init: crate::layers::GcnInit::Release,
            start_output_scale: 0.01,
            touch_edges: TouchEdges::AllLayers,
            touch_planes: false,
        }
    }
}

impl ReconArchitecture {
    /// Whether the touch locality is on.
    pub fn local(&self) -> bool {
        self.touch_locality_m > 0.0
    }

    /// How the GCNs start.
    pub fn start(&self) -> crate::layers::GcnStart {
        crate::layers::GcnStart {
            init: self.gcn_init,
            output_scale: self.start_output_scale,
        }
    }

    /// How the GCNs' hidden layers are joined.
    pub fn blocks(&self) -> crate::layers::GcnBlocks {
        crate::layers::GcnBlocks {
            residual: self.gcn_residual,
            layer_norm: self.gcn_layer_norm,
        }
    }
}

impl activetouch_config::Validate for ReconArchitecture {
    fn validate(&self, c: &mut activetouch_config::Checks) {
        // 0: off. Beyond 1 m (three times the default objects' longest
        // side) every slot weighs the same, so larger values say nothing.
        c.within("touch_locality_m", self.touch_locality_m, 0.0, 1.0);
        // burn's, PyTorch's and the release's 1; at 1e12 the embedding
        // swamps every other feature and the CDs reach 1e22 m².
        c.within("mask_init_std", self.mask_init_std, 1e-6, 10.0);
        c.within("sphere_radius_m", self.sphere_radius_m, 0.01, 1.0);
        // 0 would give the output layer no gradient to its inputs at the
        // start; above 10 the start is far from the sphere.
        c.within("start_output_scale", self.start_output_scale, 1e-6, 10.0);
        c.rule(
            "touch_planes",
            "must be false unless touch_locality_m > 0 with locality_paths = \"offsets\" or \"both\"",
        );
        c.rule(
            "touch_edges",
            "must not be \"none\" unless touch_locality_m > 0",
        );
        if self.touch_planes && !(self.local() && self.locality_paths.offsets()) {
            c.fail(
                "touch_planes",
                true,
                "is a feature of the locality's offsets: set touch_locality_m > 0 with \
                 locality_paths = \"offsets\" or \"both\"",
            );
        }
        if self.touch_edges == TouchEdges::None && !self.local() {
            c.fail(
                "touch_edges",
                "none",
                "leaves the model no way to hear a touch: set touch_locality_m > 0 or keep the \
                 touch edges",
            );
        }
        c.between(
            "touch_code_width",
            self.touch_code_width,
            0,
            activetouch_config::limits::MAX_WIDTH,
        );
    }
}

/// One deformation's locality weights for a batch.
#[derive(Clone, Debug)]
pub struct LocalTouch {
    /// [B, N, K]: weight of slot k's centre for vertex n (rows of
    /// non-vision vertices and of instances without a touch are zero).
    pub weights: Tensor<3>,
    /// [K]: the vertex index of every slot's centre.
    pub centres: Tensor<1, Int>,
    /// [B, N, 1]: the weights' row sums (1 for vision vertices of an
    /// instance with a touch, else 0).
    pub row_sums: Tensor<3>,
    /// [B, Nv, 3]: Σ_k w_k (c_k − p) / σ for the vision vertices; with the
    /// touch planes [B, Nv, 7]: then Σ_k w_k n_k (the touched charts'
    /// unit normals, pointing away from the object frame's origin) and
    /// Σ_k w_k (p − c_k)·n_k / σ (the signed distance to their planes).
    pub offsets: Tensor<3>,
}

/// The vertex indices of the slot centres.
pub fn centre_indices(graph: &MeshGraph, device: &Device) -> Tensor<1, Int> {
    let idx: Vec<i64> = (0..graph.slots)
        .map(|s| graph.slot_centre(s) as i64)
        .collect();
    let k = idx.len();
    Tensor::<1, Int>::from_data(TensorData::new(idx, [k]), device)
}

/// The locality weights of positions `x [B, N, 3]` (vision vertices, then
/// the slots) with mask `classes [B, N]`, scale `sigma` (metres) and
/// normalisation `normalise`; with `planes`, the offsets carry the touch
/// planes' features too ([`LocalTouch::offsets`]).
pub fn local_touch(
    graph: &MeshGraph,
    x: Tensor<3>,
    classes: Tensor<2, Int>,
    sigma: f64,
    normalise: LocalityWeights,
    planes: bool,
) -> LocalTouch {
    let device = x.device();
    let x = x.detach();
    let [b, n, _] = x.dims();
    let vv = graph.vision_vertices;
    let k = graph.slots;
    let centres = centre_indices(graph, &device);
    let p = x.clone().slice([0..b, 0..vv, 0..3]); // [B, Nv, 3]
    let normals = planes.then(|| slot_normals(graph, &x)); // [B, K, 3]
    let c = x.select(1, centres.clone()); // [B, K, 3]
    // [B, 1, K]: 1 where the slot holds a touch.
    let touched = classes
        .select(1, centres.clone())
        .equal_elem(MASK_TOUCH)
        .float()
        .reshape([b, 1, k]);
    let any = touched.clone().sum_dim(2).clamp_max(1.0); // [B, 1, 1]
    let p2 = p.clone().powf_scalar(2.0).sum_dim(2); // [B, Nv, 1]
    let c2 = c.clone().powf_scalar(2.0).sum_dim(2).reshape([b, 1, k]);
    let pc = p.clone().matmul(c.clone().swap_dims(1, 2)); // [B, Nv, K]
    let d2 = p2 + c2 - pc.mul_scalar(2.0);
    let logits = d2.mul_scalar(-1.0 / (sigma * sigma)) + (touched.clone() - 1.0).mul_scalar(1e9);
    let (w, offsets) = match normalise {
        LocalityWeights::Softmax => {
            let w = softmax(logits, 2) * any.clone(); // [B, Nv, K]
            let offsets = (w.clone().matmul(c.clone()) - p.clone() * any).mul_scalar(1.0 / sigma);
            (w, offsets)
        }
        LocalityWeights::Gated => {
            // The "nothing here" option: logit −1, a touch at distance σ.
            let null = Tensor::<3>::full([b, vv, 1], -1.0, &device);
            let w = softmax(Tensor::cat(vec![logits, null], 2), 2).slice([0..b, 0..vv, 0..k]) * any; // [B, Nv, K]
            let sums = w.clone().sum_dim(2); // [B, Nv, 1]
            let offsets = (w.clone().matmul(c.clone()) - p.clone() * sums).mul_scalar(1.0 / sigma);
            (w, offsets)
        }
    };
    let offsets = match normals {
        Some(normals) => {
            let normal = w.clone().matmul(normals.clone()); // [B, Nv, 3]
            // (p − c_k)·n_k = p·n_k − c_k·n_k, [B, Nv, K].
            let cn = (c * normals.clone()).sum_dim(2).reshape([b, 1, k]);
            let signed = p.matmul(normals.swap_dims(1, 2)) - cn;
            let distance = (w.clone() * signed).sum_dim(2).mul_scalar(1.0 / sigma); // [B, Nv, 1]
            Tensor::cat(vec![offsets, normal, distance], 2)
        }
        None => offsets,
    };
    let weights = if n > vv {
        Tensor::cat(vec![w, Tensor::<3>::zeros([b, n - vv, k], &device)], 1)
    } else {
        w
    };
    let row_sums = weights.clone().sum_dim(2);
    LocalTouch {
        weights,
        centres,
        row_sums,
        offsets,
    }
}

/// Every slot's chart normal [B, K, 3] from positions `x [B, N, 3]`: the
/// unit cross product of the chart's middle row and middle column
/// (5 × 5 grid, row-major), turned to point away from the object frame's
/// origin; 0 for a slot whose chart is degenerate (an empty slot at the
/// origin).
fn slot_normals(graph: &MeshGraph, x: &Tensor<3>) -> Tensor<3> {
    use activetouch_geometry::chart::{CENTRE, SIDE};
    let device = x.device();
    let [b, _, _] = x.dims();
    let k = graph.slots;
    let row = CENTRE / SIDE;
    let col = CENTRE % SIDE;
    let at = |offset: usize| {
        let idx: Vec<i64> = (0..k)
            .map(|s| (graph.vision_vertices + s * crate::graph::SLOT_VERTICES + offset) as i64)
            .collect();
        x.clone().select(
            1,
            Tensor::<1, Int>::from_data(TensorData::new(idx, [k]), &device),
        )
    };
    let across = at(row * SIDE + SIDE - 1) - at(row * SIDE); // [B, K, 3]
    let down = at((SIDE - 1) * SIDE + col) - at(col);
    let part = |t: &Tensor<3>, i: usize| t.clone().slice([0..b, 0..k, i..i + 1]);
    let (a, d) = (&across, &down);
    let cross = Tensor::cat(
        vec![
            part(a, 1) * part(d, 2) - part(a, 2) * part(d, 1),
            part(a, 2) * part(d, 0) - part(a, 0) * part(d, 2),
            part(a, 0) * part(d, 1) - part(a, 1) * part(d, 0),
        ],
        2,
    );
    let length = cross.clone().powf_scalar(2.0).sum_dim(2).sqrt(); // [B, K, 1]
    let unit = cross / length.clone().clamp_min(1e-12);
    let unit = unit * length.greater_elem(1e-12).float();
    let outward = (unit.clone() * at(CENTRE)).sum_dim(2); // [B, K, 1]
    // sign(n·c), +1 where it is 0.
    let sign = outward.greater_equal_elem(0.0).float().mul_scalar(2.0) - 1.0;
    unit * sign
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layers::{MASK_EMPTY, MASK_NO_TOUCH, MASK_VISION};
    use crate::sphere::ChartSphere;

    /// The locality of one instance with positions `x` and mask `classes`.
    fn of_one(graph: &MeshGraph, x: &[[f32; 3]], classes: Vec<i64>, sigma: f64) -> LocalTouch {
        of_one_with(graph, x, classes, sigma, LocalityWeights::Softmax)
    }

    fn of_one_with(
        graph: &MeshGraph,
        x: &[[f32; 3]],
        classes: Vec<i64>,
        sigma: f64,
        normalise: LocalityWeights,
    ) -> LocalTouch {
        let device = Device::flex();
        let n = graph.vertices();
        let flat: Vec<f32> = x.iter().flatten().copied().collect();
        local_touch(
            graph,
            Tensor::<3>::from_data(TensorData::new(flat, [1, n, 3]), &device),
            Tensor::<2, Int>::from_data(TensorData::new(classes, [1, n]), &device),
            sigma,
            normalise,
            false,
        )
    }

    /// Hand-computed weights: two touched slots, one no-touch, one empty.
    #[test]
    fn weights_follow_the_softmax_over_touched_slots() {
        let graph = MeshGraph::new(&ChartSphere::with(8, 0.25), 4);
        let vv = graph.vision_vertices;
        let mut x = graph.initial.clone();
        let centres = [
            [0.2f32, 0.0, 0.0],
            [0.0, 0.2, 0.0],
            [0.0, 0.0, 0.2],
            [0.0; 3],
        ];
        for (s, c) in centres.iter().enumerate() {
            x[graph.slot_centre(s)] = *c;
        }
        let mut classes = vec![MASK_VISION; vv];
        for class in [MASK_TOUCH, MASK_TOUCH, MASK_NO_TOUCH, MASK_EMPTY] {
            classes.extend(std::iter::repeat_n(class, 25));
        }
        let sigma = 0.1f64;
        let local = of_one(&graph, &x, classes, sigma);
        let w: Vec<f32> = local.weights.into_data().try_to_vec().unwrap();
        let off: Vec<f32> = local.offsets.into_data().try_to_vec().unwrap();
        for v in [0, vv / 2, vv - 1] {
            let p = x[v];
            let d2 = |c: [f32; 3]| (0..3).map(|i| ((p[i] - c[i]) as f64).powi(2)).sum::<f64>();
            let e0 = (-d2(centres[0]) / (sigma * sigma)).exp();
            let e1 = (-d2(centres[1]) / (sigma * sigma)).exp();
            let (w0, w1) = (e0 / (e0 + e1), e1 / (e0 + e1));
            let row = &w[v * 4..v * 4 + 4];
            assert!((row[0] as f64 - w0).abs() < 1e-4, "{row:?} vs {w0}");
            assert!((row[1] as f64 - w1).abs() < 1e-4);
            assert_eq!(row[2], 0.0, "a no-touch slot is not a touch");
            assert_eq!(row[3], 0.0, "an empty slot is not a touch");
            for i in 0..3 {
                let want = (w0 * (centres[0][i] - p[i]) as f64
                    + w1 * (centres[1][i] - p[i]) as f64)
                    / sigma;
                assert!((off[v * 3 + i] as f64 - want).abs() < 1e-3);
            }
        }
        // Slot vertices hear nothing through the locality.
        assert!(w[vv * 4..].iter().all(|&v| v == 0.0));
    }

    /// An instance with no touch gets no locality at all.
    #[test]
    fn no_touch_no_locality() {
        let graph = MeshGraph::new(&ChartSphere::with(8, 0.25), 2);
        let vv = graph.vision_vertices;
        let mut classes = vec![MASK_VISION; vv];
        classes.extend(std::iter::repeat_n(MASK_NO_TOUCH, 25));
        classes.extend(std::iter::repeat_n(MASK_EMPTY, 25));
        let local = of_one(&graph, &graph.initial, classes, 0.05);
        assert_eq!(local.weights.abs().sum().into_scalar::<f32>(), 0.0);
        assert_eq!(local.offsets.abs().sum().into_scalar::<f32>(), 0.0);
    }

    /// The gated weights, hand-computed: one touch near some vertices, far
    /// from others; the far ones hear (nearly) nothing.
    #[test]
    fn gated_weights_fall_off_with_distance() {
        let graph = MeshGraph::new(&ChartSphere::with(8, 0.25), 2);
        let vv = graph.vision_vertices;
        let mut x = graph.initial.clone();
        let touch = x[0];
        x[graph.slot_centre(0)] = touch;
        let mut classes = vec![MASK_VISION; vv];
        classes.extend(std::iter::repeat_n(MASK_TOUCH, 25));
        classes.extend(std::iter::repeat_n(MASK_EMPTY, 25));
        let sigma = 0.05f64;
        let local = of_one_with(&graph, &x, classes, sigma, LocalityWeights::Gated);
        let w: Vec<f32> = local.weights.into_data().try_to_vec().unwrap();
        let off: Vec<f32> = local.offsets.into_data().try_to_vec().unwrap();
        let mut far = 0;
        for v in 0..vv {
            let p = x[v];
            let d2: f64 = (0..3).map(|i| ((p[i] - touch[i]) as f64).powi(2)).sum();
            let e = (-d2 / (sigma * sigma)).exp();
            let want = e / (e + (-1.0f64).exp());
            let row = &w[v * 2..v * 2 + 2];
            assert!((row[0] as f64 - want).abs() < 1e-4, "{row:?} vs {want}");
            assert_eq!(row[1], 0.0, "an empty slot is not a touch");
            for i in 0..3 {
                let o = want * (touch[i] - p[i]) as f64 / sigma;
                assert!((off[v * 3 + i] as f64 - o).abs() < 1e-3);
            }
            if d2 > (3.0 * sigma).powi(2) {
                far += 1;
                assert!(row[0] < 1e-3, "a vertex 3σ away hears {}", row[0]);
            }
        }
        assert!(
            far > vv / 2,
            "most of the 0.25 m sphere is far from one touch"
        );
        assert!(w[0] > 0.7, "the touched vertex hears its touch: {}", w[0]);
    }

    /// The touch planes, hand-computed: a flat chart in the plane z = 0.1
    /// (normal +z, away from the origin); a vertex at height h hears the
    /// signed distance (h − 0.1)/σ and the normal (0, 0, 1).
    #[test]
    fn touch_planes_give_the_signed_distance_to_the_touched_plane() {
        let graph = MeshGraph::new(&ChartSphere::with(8, 0.25), 2);
        let vv = graph.vision_vertices;
        let mut x = graph.initial.clone();
        for i in 0..crate::graph::SLOT_VERTICES {
            let (r, c) = ((i / 5) as f32 - 2.0, (i % 5) as f32 - 2.0);
            x[vv + i] = [-0.004 * r, 0.004 * c, 0.1];
        }
        let mut classes = vec![MASK_VISION; vv];
        classes.extend(std::iter::repeat_n(MASK_TOUCH, 25));
        classes.extend(std::iter::repeat_n(MASK_EMPTY, 25));
        let sigma = 0.05;
        let device = Device::flex();
        let flat: Vec<f32> = x.iter().flatten().copied().collect();
        let n = graph.vertices();
        let local = local_touch(
            &graph,
            Tensor::<3>::from_data(TensorData::new(flat, [1, n, 3]), &device),
            Tensor::<2, Int>::from_data(TensorData::new(classes, [1, n]), &device),
            sigma,
            LocalityWeights::Softmax,
            true,
        );
        assert_eq!(local.offsets.dims(), [1, vv, 7]);
        let off: Vec<f32> = local.offsets.into_data().try_to_vec().unwrap();
        for v in [0, vv / 3, vv - 1] {
            let row = &off[v * 7..(v + 1) * 7];
            assert!(row[3].abs() < 1e-5 && row[4].abs() < 1e-5, "{row:?}");
            assert!((row[5] - 1.0).abs() < 1e-5, "{row:?}");
            let want = (x[v][2] - 0.1) / sigma as f32;
            assert!((row[6] - want).abs() < 1e-4, "{} vs {want}", row[6]);
        }
    }
}
