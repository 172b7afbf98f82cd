//! The reconstruction model's graph (assets/paper.md §4): the 76 vision charts, then
//! K touch-chart slots of 25 vertices each.
//!
//! Adjacency = identity + every face edge (both directions) + edges
//! between coincident border vertices of neighbouring vision charts + an
//! edge, both ways, between the centre vertex of every *filled* touch slot
//! and every border vertex of every vision chart; row-normalised (D⁻¹A).
//! A slot that is not filled keeps only its own chart's edges. The
//! reconstruction model passes every slot as filled (the release's fixed
//! adjacency: an empty slot's mask embedding, not a missing edge, says it
//! is empty); the graphs of predicted meshes (autoencoder, DDQN_m) join
//! only the slots that hold a chart.
//!
//! The touch-to-border edges are dense (K × ~900 pairs), so they are never
//! listed: every border vertex gets the sum over filled centres, and every
//! filled centre the sum over border vertices: two reductions per layer.

use std::collections::{BTreeSet, HashMap};

use burn::tensor::{Device, IndexingUpdateOp, Int, Tensor, TensorData};

use super::locality::LocalTouch;
use super::sphere::{BorderKey, ChartSphere};
use activetouch_geometry::chart;
use activetouch_training::conv::{Operand::Rows, matmul};

pub mod fused;

/// The fixed part of the graph for K slots.
#[derive(Clone, Debug)]
pub struct MeshGraph {
    /// Initial positions (object frame, metres): vision vertices, then the
    /// slots' (at the origin).
    pub initial: Vec<[f32; 3]>,
    /// Triangles of the vision charts, then of the slots.
    pub faces: Vec<[u32; 3]>,
    pub vision_vertices: usize,
    pub vision_faces: usize,
    pub slots: usize,
    /// Directed edges (source, target), self-loops excluded: the vision
    /// graph's first (`vision_edges` of them), then the slots' charts.
    pub edges: Vec<(u32, u32)>,
    pub vision_edges: usize,
    /// Whether vertex v is a border vertex of a vision chart.
    pub vision_border: Vec<bool>,
}

/// Vertices of one touch slot.
pub const SLOT_VERTICES: usize = chart::VERTICES;

impl MeshGraph {
    pub fn new(sphere: &ChartSphere, slots: usize) -> MeshGraph {
        let mut initial = Vec::new();
        let mut faces = Vec::new();
        let mut edges = BTreeSet::new();
        let mut border_groups: HashMap<BorderKey, Vec<u32>> = HashMap::new();
        let mut vision_border = Vec::new();
        let face_edges =
            |faces: &mut Vec<[u32; 3]>, edges: &mut BTreeSet<(u32, u32)>, t: [u32; 3]| {
                faces.push(t);
                for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
                    edges.insert((a, b));
                    edges.insert((b, a));
                }
            };
        for c in &sphere.charts {
            let base = initial.len() as u32;
            initial.extend_from_slice(&c.vertices);
            let mut is_border = vec![false; c.vertices.len()];
            for &(v, key) in &c.border {
                is_border[v] = true;
                border_groups.entry(key).or_default().push(base + v as u32);
            }
            vision_border.extend(is_border);
            for t in &c.triangles {
                face_edges(&mut faces, &mut edges, t.map(|i| base + i as u32));
            }
        }
        for group in border_groups.values() {
            for &a in group {
                for &b in group {
                    if a != b {
                        edges.insert((a, b));
                    }
                }
            }
        }
        let vision_vertices = initial.len();
        let vision_faces = faces.len();
        let mut edge_list: Vec<(u32, u32)> = edges.into_iter().collect();
        let vision_edges = edge_list.len();
        let mut slot_edges = BTreeSet::new();
        for s in 0..slots {
            let base = (vision_vertices + s * SLOT_VERTICES) as u32;
            initial.extend(std::iter::repeat_n([0.0f32; 3], SLOT_VERTICES));
            vision_border.extend(std::iter::repeat_n(false, SLOT_VERTICES));
            for t in chart::triangles() {
                face_edges(&mut faces, &mut slot_edges, t.map(|i| base + i as u32));
            }
        }
        edge_list.extend(slot_edges);
        MeshGraph {
            initial,
            faces,
            vision_vertices,
            vision_faces,
            slots,
            edges: edge_list,
            vision_edges,
            vision_border,
        }
    }

    pub fn vertices(&self) -> usize {
        self.initial.len()
    }

    /// The vertex of slot `s`'s chart centre.
    pub fn slot_centre(&self, s: usize) -> usize {
        self.vision_vertices + s * SLOT_VERTICES + chart::CENTRE
    }

    /// Row sums of the adjacency of vertex v (self-loop included) with the
    /// slots `filled`, over the first `n` vertices.
    fn degrees(&self, n: usize, filled: &[bool]) -> Vec<f32> {
        let mut deg = vec![1.0f32; n];
        let edges = if n == self.vision_vertices {
            &self.edges[..self.vision_edges]
        } else {
            &self.edges[..]
        };
        for &(_, b) in edges {
            deg[b as usize] += 1.0;
        }
        if n > self.vision_vertices {
            let count = filled.iter().filter(|&&f| f).count() as f32;
            let borders = self.vision_border.iter().filter(|&&b| b).count() as f32;
            for (v, d) in deg.iter_mut().enumerate().take(self.vision_vertices) {
                if self.vision_border[v] {
                    *d += count;
                }
            }
            for (s, &f) in filled.iter().enumerate() {
                if f {
                    deg[self.slot_centre(s)] += borders;
                }
            }
        }
        deg
    }
}

/// The graph of one batch, on a device: the operator `Â` for `[B, N, F]`
/// features over the first N vertices (N = the vision vertices alone, or
/// all).
#[derive(Clone, Debug)]
pub struct BatchGraph {
    pub batch: usize,
    pub vertices: usize,
    sources: Tensor<1, Int>,
    targets: Tensor<1, Int>,
    /// `sources` and `targets` on the host (the CPU inference path).
    host_edges: Vec<(usize, usize)>,
    /// `inverse_degree`, `centres` and `borders` on the host.
    host_inverse_degree: Vec<f32>,
    host_centres: Vec<f32>,
    host_borders: Vec<f32>,
    inverse_degree: Tensor<3>,
    /// [B, N, 1]: 1 at the centres of filled slots.
    centres: Option<Tensor<3>>,
    /// [1, N, 1]: 1 at vision border vertices.
    borders: Option<Tensor<3>>,
}

impl BatchGraph {
    /// `filled[b][s]`: whether instance b's slot s holds a chart. With
    /// `vision_only` the graph is the vision charts' alone.
    pub fn new(
        graph: &MeshGraph,
        filled: &[Vec<bool>],
        vision_only: bool,
        device: &Device,
    ) -> BatchGraph {
        let batch = filled.len();
        let n = if vision_only {
            graph.vision_vertices
        } else {
            graph.vertices()
        };
        let edges = if vision_only {
            &graph.edges[..graph.vision_edges]
        } else {
            &graph.edges[..]
        };
        let mut sources = Vec::with_capacity(batch * edges.len());
        let mut targets = Vec::with_capacity(batch * edges.len());
        let mut inverse = Vec::with_capacity(batch * n);
        let mut centres = vec![0.0f32; batch * n];
        for (b, f) in filled.iter().enumerate() {
            let offset = (b * n) as i64;
            for &(s, t) in edges {
                sources.push(offset + s as i64);
                targets.push(offset + t as i64);
            }
            inverse.extend(graph.degrees(n, f).iter().map(|d| 1.0 / d));
            if !vision_only {
                for (s, &on) in f.iter().enumerate() {
                    if on {
                        centres[b * n + graph.slot_centre(s)] = 1.0;
                    }
                }
            }
        }
        let int = |v: Vec<i64>| {
            let len = v.len();
            Tensor::<1, Int>::from_data(TensorData::new(v, [len]), device)
        };
        let host_centres = centres.clone();
        let host_borders: Vec<f32> = graph
            .vision_border
            .iter()
            .take(n)
            .map(|&b| b as u8 as f32)
            .collect();
        let (centres, borders) = if vision_only {
            (None, None)
        } else {
            (
                Some(Tensor::<3>::from_data(
                    TensorData::new(centres, [batch, n, 1]),
                    device,
                )),
                Some(Tensor::<3>::from_data(
                    TensorData::new(host_borders.clone(), [1, n, 1]),
                    device,
                )),
            )
        };
        let host_edges = sources
            .iter()
            .zip(&targets)
            .map(|(&s, &t)| (s as usize, t as usize))
            .collect();
        BatchGraph {
            batch,
            vertices: n,
            host_edges,
            host_inverse_degree: inverse.clone(),
            host_centres,
            host_borders,
            sources: int(sources),
            targets: int(targets),
            inverse_degree: Tensor::<3>::from_data(TensorData::new(inverse, [batch, n, 1]), device),
            centres,
            borders,
        }
    }

    /// Every row of `flat [B·N, F]` plus its graph neighbours' rows (the
    /// self-loop and the charts' edges, in edge order). At inference on the
    /// CPU backend, one pass on the host: the same additions in the same
    /// order as the gather and scatter-add, so the same digits (a test
    /// checks it), without the [edges, F] copy of the gathered rows.
    fn neighbour_sums(&self, flat: Tensor<2>) -> Tensor<2> {
        if !activetouch_training::device::is_plain_cpu(&flat.device()) {
            return self.neighbour_sums_tensors(flat);
        }
        let [rows, f] = flat.dims();
        let device = flat.device();
        let values: Vec<f32> = flat.into_data().try_to_vec::<f32>().expect("f32 features");
        let out = self.neighbour_sums_host(&values, f);
        Tensor::from_data(TensorData::new(out, [rows, f]), &device)
    }

    /// [`neighbour_sums`](Self::neighbour_sums) of rows of width `f` on the
    /// host: a copy of `values`, then each edge's source row added to its
    /// target row, edge by edge (whole rows at a time, which the compiler
    /// vectorises; each element sees the same additions in the same order).
    fn neighbour_sums_host(&self, values: &[f32], f: usize) -> Vec<f32> {
        let mut out = values.to_vec();
        for &(s, t) in &self.host_edges {
            let source = &values[s * f..(s + 1) * f];
            for (o, v) in out[t * f..(t + 1) * f].iter_mut().zip(source) {
                *o += v;
            }
        }
        out
    }

    fn neighbour_sums_tensors(&self, flat: Tensor<2>) -> Tensor<2> {
        let gathered = flat.clone().select(0, self.sources.clone());
        flat.select_assign(0, self.targets.clone(), gathered, IndexingUpdateOp::Add)
    }

    /// `Â · y` for `y [B, N, F]`.
    pub fn aggregate(&self, y: Tensor<3>) -> Tensor<3> {
        self.aggregate_local(y, None)
    }

    /// `Â · y`, with `local` the touch locality's extra neighbour of every
    /// vision vertex (`recon::locality`): its weighted sum of the touched
    /// slot centres' features joins the vertex's sum, and the weights' row
    /// sum (1) its degree.
    pub fn aggregate_local(&self, y: Tensor<3>, local: Option<&LocalTouch>) -> Tensor<3> {
        if fused_aggregation(&y.device()) {
            return fused::aggregate(y, &self.host_operator(local));
        }
        self.aggregate_local_tensors(y, local)
    }

    /// `y [B, N, F]` with [`aggregate_local`](Self::aggregate_local) on its
    /// first `shared` columns and the others as they are (a GCN layer's
    /// aggregated and own features): one fused operation in training on
    /// the CPU, a slice, an aggregation and a concatenation elsewhere.
    pub fn aggregate_local_shared(
        &self,
        y: Tensor<3>,
        shared: usize,
        local: Option<&LocalTouch>,
    ) -> Tensor<3> {
        if fused_aggregation(&y.device()) {
            return fused::aggregate_shared(y, &self.host_operator(local), shared);
        }
        let [b, n, f] = y.dims();
        let own = y.clone().slice([0..b, 0..n, shared..f]);
        let aggregated = self.aggregate_local(y.slice([0..b, 0..n, 0..shared]), local);
        Tensor::cat(vec![aggregated, own], 2)
    }

    /// The operator on the host, for [`fused`].
    pub fn host_operator(&self, local: Option<&LocalTouch>) -> fused::Aggregation {
        let (b, n) = (self.batch, self.vertices);
        let per_instance = self.host_edges.len() / b.max(1);
        let edges = self.host_edges[..per_instance]
            .iter()
            .map(|&(s, t)| (s as u32, t as u32))
            .collect();
        let (scale, local) = match local {
            Some(l) => {
                let l = HostLocal::new(l);
                let scale = self
                    .host_inverse_degree
                    .iter()
                    .zip(&l.row_sums)
                    .map(|(&inv, &r)| 1.0 / (1.0 / inv + r))
                    .collect();
                (scale, Some((l.weights, l.centres)))
            }
            None => (self.host_inverse_degree.clone(), None),
        };
        let joins = (self.centres.is_some() && self.borders.is_some())
            .then(|| (self.host_centres.clone(), self.host_borders.clone()));
        debug_assert_eq!(scale.len(), b * n);
        fused::Aggregation(std::sync::Arc::new(fused::HostOperator {
            batch: b,
            vertices: n,
            edges,
            scale,
            joins,
            local,
        }))
    }

    /// [`aggregate_local`](Self::aggregate_local) as tensor operations
    /// (any device; burn's autodiff takes their gradients).
    pub fn aggregate_local_tensors(&self, y: Tensor<3>, local: Option<&LocalTouch>) -> Tensor<3> {
        let [b, n, f] = y.dims();
        // [B, N, F]: what the vision vertices hear of the touched centres.
        let heard = local.map(|l| {
            let at_centres = y.clone().select(1, l.centres.clone()); // [B, K, F]
            (l, l.weights.clone().matmul(at_centres))
        });
        let summed = self.neighbour_sums(y.clone().reshape([b * n, f]));
        let mut total: Tensor<3> = summed.reshape([b, n, f]);
        if let (Some(centres), Some(borders)) = (&self.centres, &self.borders) {
            let over_centres = (y.clone() * centres.clone()).sum_dim(1); // [B, 1, F]
            let over_borders = (y * borders.clone()).sum_dim(1); // [B, 1, F]
            total = total + borders.clone() * over_centres + centres.clone() * over_borders;
        }
        match heard {
            Some((local, heard)) => {
                let degree = self.inverse_degree.clone().recip() + local.row_sums.clone();
                (total + heard) / degree
            }
            None => total * self.inverse_degree.clone(),
        }
    }
}

static FUSED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(true);

/// Turns the fused aggregation of training on burn's CPU backend on or off
/// (on by default; off, every aggregation is tensor operations, for
/// comparisons). `ACTIVETOUCH_UNFUSED=1` in the environment turns it off
/// for a whole process (`activetouch_training::device::fused_host_operations`).
pub fn set_fused_aggregation(on: bool) {
    FUSED.store(on, std::sync::atomic::Ordering::Relaxed);
}

/// Whether aggregations on `device` take the fused operation: training
/// (autodiff) on burn's CPU backend, unless turned off.
fn fused_aggregation(device: &Device) -> bool {
    activetouch_training::device::fused_host_operations()
        && FUSED.load(std::sync::atomic::Ordering::Relaxed)
        && device.is_autodiff()
        && activetouch_training::conv::is_flex(device)
}

/// A [`LocalTouch`] on the host (the CPU inference path).
pub(crate) struct HostLocal {
    /// [B, N, K].
    weights: Vec<f32>,
    slots: usize,
    /// [K]: the slot centres' vertex indices.
    centres: Vec<usize>,
    /// [B, N].
    row_sums: Vec<f32>,
}

impl HostLocal {
    pub(crate) fn new(local: &LocalTouch) -> HostLocal {
        let slots = local.weights.dims()[2];
        HostLocal {
            weights: local
                .weights
                .clone()
                .into_data()
                .try_to_vec::<f32>()
                .expect("f32 weights"),
            slots,
            centres: local
                .centres
                .clone()
                .into_data()
                .convert::<i64>()
                .try_to_vec::<i64>()
                .expect("int centres")
                .into_iter()
                .map(|c| c as usize)
                .collect(),
            row_sums: local
                .row_sums
                .clone()
                .into_data()
                .try_to_vec::<f32>()
                .expect("f32 row sums"),
        }
    }
}

impl BatchGraph {
    /// [`aggregate_local`](Self::aggregate_local) of `y [B, N, F]` on the
    /// host: each step the tensor path's operation, in its order (the
    /// locality's weighted sum a `gemm` per instance of burn's sizes and
    /// strides; the reductions over vertices in vertex order from zero, as
    /// burn's flex sums a middle dimension).
    pub(crate) fn aggregate_local_host(
        &self,
        y: Vec<f32>,
        b: usize,
        n: usize,
        f: usize,
        local: Option<&HostLocal>,
    ) -> Vec<f32> {
        assert_eq!((b, n), (self.batch, self.vertices), "batch graph shape");
        assert_eq!(y.len(), b * n * f);
        // [B, N, F]: what the vision vertices hear of the touched centres.
        let heard = local.map(|l| {
            let k = l.slots;
            let mut heard = vec![0.0f32; b * n * f];
            let mut at_centres = vec![0.0f32; k * f];
            for bi in 0..b {
                for (j, &c) in l.centres.iter().enumerate() {
                    at_centres[j * f..(j + 1) * f]
                        .copy_from_slice(&y[(bi * n + c) * f..(bi * n + c + 1) * f]);
                }
                let weights = Rows(&l.weights[bi * n * k..(bi + 1) * n * k]);
                let dst = &mut heard[bi * n * f..(bi + 1) * n * f];
                matmul(dst, [n, f, k], false, weights, Rows(&at_centres));
            }
            heard
        });
        let mut total = self.neighbour_sums_host(&y, f);
        if self.centres.is_some() && self.borders.is_some() {
            let mut over_centres = vec![0.0f32; f];
            let mut over_borders = vec![0.0f32; f];
            for bi in 0..b {
                let centres = &self.host_centres[bi * n..(bi + 1) * n];
                let instance = &y[bi * n * f..(bi + 1) * n * f];
                over_centres.fill(0.0);
                over_borders.fill(0.0);
                for ((row, &c), &border) in instance
                    .chunks_exact(f)
                    .zip(centres)
                    .zip(&self.host_borders)
                {
                    for ((oc, ob), &x) in over_centres.iter_mut().zip(&mut over_borders).zip(row) {
                        *oc += x * c;
                        *ob += x * border;
                    }
                }
                let instance = &mut total[bi * n * f..(bi + 1) * n * f];
                for ((row, &c), &border) in instance
                    .chunks_exact_mut(f)
                    .zip(centres)
                    .zip(&self.host_borders)
                {
                    for ((t, &oc), &ob) in row.iter_mut().zip(&over_centres).zip(&over_borders) {
                        *t = *t + border * oc + c * ob;
                    }
                }
            }
        }
        match (heard, local) {
            (Some(heard), Some(local)) => {
                for (r, (row, heard)) in total
                    .chunks_exact_mut(f)
                    .zip(heard.chunks_exact(f))
                    .enumerate()
                {
                    let degree = self.host_inverse_degree[r].recip() + local.row_sums[r];
                    for (t, h) in row.iter_mut().zip(heard) {
                        *t = (*t + h) / degree;
                    }
                }
            }
            _ => {
                for (r, row) in total.chunks_exact_mut(f).enumerate() {
                    let inverse = self.host_inverse_degree[r];
                    for t in row {
                        *t *= inverse;
                    }
                }
            }
        }
        total
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    /// The host path of the neighbour sums gives the tensors' numbers,
    /// every bit.
    #[test]
    fn neighbour_sums_host_path_equals_the_tensor_path() {
        let graph = MeshGraph::new(&ChartSphere::with(8, 0.25), 3);
        let device = Device::flex();
        let filled = vec![vec![true, false, true], vec![true, true, true]];
        let batch = BatchGraph::new(&graph, &filled, false, &device);
        let n = graph.vertices();
        let y = Tensor::<2>::random([2 * n, 7], Distribution::Uniform(-1.0, 1.0), &device);
        activetouch_training::testing::assert_same_bits(
            batch.neighbour_sums(y.clone()),
            batch.neighbour_sums_tensors(y),
        );
    }

    /// The operator equals a dense row-normalised adjacency built by hand.
    #[test]
    fn aggregation_equals_the_dense_row_normalised_adjacency() {
        let sphere = ChartSphere::with(8, 0.25);
        let graph = MeshGraph::new(&sphere, 3);
        let device = Device::flex();
        let filled = vec![vec![true, false, true], vec![false, false, false]];
        let n = graph.vertices();
        let batch = BatchGraph::new(&graph, &filled, false, &device);
        let y = Tensor::<3>::random([2, n, 4], Distribution::Uniform(-1.0, 1.0), &device);
        let got: Vec<f32> = batch
            .aggregate(y.clone())
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let yv: Vec<f32> = y.into_data().try_to_vec::<f32>().unwrap();
        for (b, f) in filled.iter().enumerate() {
            let mut a = vec![vec![0.0f64; n]; n];
            for (i, row) in a.iter_mut().enumerate() {
                row[i] = 1.0;
            }
            for &(s, t) in &graph.edges {
                a[t as usize][s as usize] = 1.0;
            }
            for (s, &on) in f.iter().enumerate() {
                if on {
                    let c = graph.slot_centre(s);
                    for (v, &border) in graph
                        .vision_border
                        .iter()
                        .enumerate()
                        .take(graph.vision_vertices)
                    {
                        if border {
                            a[v][c] = 1.0;
                            a[c][v] = 1.0;
                        }
                    }
                }
            }
            for (i, row) in a.iter().enumerate() {
                let deg: f64 = row.iter().sum();
                for k in 0..4 {
                    let want: f64 = (0..n)
                        .map(|j| row[j] * yv[(b * n + j) * 4 + k] as f64)
                        .sum::<f64>()
                        / deg;
                    let have = got[(b * n + i) * 4 + k] as f64;
                    assert!((want - have).abs() < 1e-5, "b{b} v{i}: {want} vs {have}");
                }
            }
        }
        // Rows sum to one: a constant signal is unchanged.
        let ones = Tensor::<3>::ones([2, n, 1], &device);
        let out: Vec<f32> = batch
            .aggregate(ones)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert!(out.iter().all(|v| (v - 1.0).abs() < 1e-6));
    }

    #[test]
    fn the_graph_has_the_charts_and_slots() {
        let sphere = ChartSphere::new();
        let graph = MeshGraph::new(&sphere, 20);
        let vision: usize = sphere.charts.iter().map(|c| c.vertices.len()).sum();
        assert_eq!(graph.vision_vertices, vision);
        assert_eq!(graph.vertices(), vision + 20 * 25);
        assert_eq!(graph.faces.len(), graph.vision_faces + 20 * 32);
        assert!(
            graph.edges[..graph.vision_edges]
                .iter()
                .all(|&(a, b)| (a as usize) < vision && (b as usize) < vision)
        );
    }
}
