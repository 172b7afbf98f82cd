//! The chart-based reconstruction model of appendix C.2 in its four
//! settings.
//!
//! - T (touch only): features = positional embedding (γ(p) → 3 FC → 50) +
//!   mask embedding (50); three GCN deformations of the sphere's charts,
//!   the second and third sharing parameters; the embeddings are shared by
//!   all three.
//! - V&T: deformation 1 moves the vision charts alone with image features
//!   (Table 6 CNN, perceptual pooling, 118) and the vertex position (3);
//!   then the touch charts are appended and deformations 2 and 3 (same
//!   parameters, a second CNN) use pooled image features + positional
//!   embedding + mask embedding (118 each, summed).
//!
//! Touch-chart vertices are never moved: offsets apply to vision-chart
//! vertices only.

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{Device, Int, Tensor, TensorData};

use super::graph::{BatchGraph, MeshGraph, SLOT_VERTICES};
use super::layers::{
    GcnShape, LayerGraphs, MASK_VISION, MaskEmbedding, PositionalEmbedding, ZnGcn,
};
use super::locality::{LocalTouch, LocalityWeights, ReconArchitecture, TouchEdges, local_touch};
use super::sphere::ChartSphere;
use super::touch_code::TouchCode;
use super::vision::{self, ImageCnn, VisionCameras};

pub use crate::setting::Setting;

/// One batch's inputs: touch charts in their slots and, with vision, the
/// images and cameras.
#[derive(Clone, Debug)]
pub struct ReconInput {
    /// [B, K·25, 3]: object-frame vertices of the slots (origin if empty).
    pub slot_vertices: Tensor<3>,
    /// [B, V]: mask class of every vertex.
    pub classes: Tensor<2, Int>,
    /// Per instance and slot: whether the slot holds a chart.
    pub filled: Vec<Vec<bool>>,
    /// [U, 3, H, W]: the images, one per instance or, with `image_index`,
    /// one per distinct object.
    pub images: Option<Tensor<4>>,
    /// [B]: instance → its image in `images` (or in the image maps given
    /// to [`ReconModel::forward_with_maps`]), when instances share them.
    pub image_index: Option<Vec<i64>>,
    pub cameras: Option<VisionCameras>,
}

/// The two image CNNs' feature maps of a set of images (a V&T model's
/// vision input), computed once and shared by every instance that shows
/// one of those images (see [`ReconInput::image_index`]).
#[derive(Clone, Debug)]
pub struct ImageMaps {
    first: Vec<Tensor<4>>,
    second: Vec<Tensor<4>>,
    /// [U, vision vertices, 3]: the vision charts after the first
    /// deformation, which reads only an image and its camera (`None`:
    /// computed per instance).
    deformed: Option<Tensor<3>>,
    /// The second CNN's maps on the host (`recon::host`), made at their
    /// first use: dims `[U, C, H, W]`, values channel-last (`[U, H, W, C]`,
    /// see [`vision::channels_last`]).
    second_host: std::sync::OnceLock<Vec<([usize; 4], Vec<f32>)>>,
}

impl ImageMaps {
    fn second_host(&self) -> &[([usize; 4], Vec<f32>)] {
        self.second_host.get_or_init(|| {
            self.second
                .iter()
                .map(|m| {
                    let dims = m.dims();
                    (
                        dims,
                        vision::channels_last(&super::host::values(m.clone()), dims),
                    )
                })
                .collect()
        })
    }
}

#[derive(Module, Debug)]
pub struct ReconModel {
    positional: PositionalEmbedding,
    mask: MaskEmbedding,
    first: ZnGcn,
    second: ZnGcn,
    first_cnn: Option<ImageCnn>,
    second_cnn: Option<ImageCnn>,
    /// The touch locality's σ (metres; 0: off) and paths
    /// (`recon::locality`).
    locality: f64,
    local_messages: bool,
    /// How the locality's weights are normalised.
    #[module(skip)]
    locality_weights: LocalityWeights,
    /// The locality's offset feature (3 → features), when on.
    offsets: Option<Linear>,
    /// The global code of all the touches, when on (`recon::touch_code`).
    touch_code: Option<TouchCode>,
    /// Which GCN layers hear the dense touch edges.
    #[module(skip)]
    touch_edges: TouchEdges,
    /// Whether the locality's offsets carry the touch planes.
    touch_planes: bool,
}

impl ReconModel {
    /// The paper's model.
    pub fn new(setting: Setting, gcn: GcnShape, device: &Device) -> ReconModel {
        Self::with(setting, gcn, ReconArchitecture::default(), device)
    }

    /// The model with the departures of `architecture` (the paper's model
    /// for its defaults, with the same parameters drawn in the same order).
    pub fn with(
        setting: Setting,
        gcn: GcnShape,
        architecture: ReconArchitecture,
        device: &Device,
    ) -> ReconModel {
        let f = setting.features();
        let vision = setting.uses_vision();
        let local = architecture.local();
        ReconModel {
            positional: PositionalEmbedding::new(f, device),
            mask: MaskEmbedding::with_std(f, architecture.mask_init_std, device),
            first: ZnGcn::with_blocks(
                if vision { f + 3 } else { f },
                3,
                gcn,
                architecture.blocks(),
                device,
            ),
            second: ZnGcn::with_blocks(f, 3, gcn, architecture.blocks(), device),
            first_cnn: vision.then(|| ImageCnn::new(device)),
            second_cnn: vision.then(|| ImageCnn::new(device)),
            locality: architecture.touch_locality_m,
            local_messages: local && architecture.locality_paths.messages(),
            locality_weights: architecture.locality_weights,
            offsets: (local && architecture.locality_paths.offsets()).then(|| {
                let width = if architecture.touch_planes { 7 } else { 3 };
                LinearConfig::new(width, f).init(device)
            }),
            // (Drawn last, so that without it every other parameter is drawn
            // as before.)
            touch_code: (architecture.touch_code_width > 0)
                .then(|| TouchCode::new(architecture.touch_code_width, f, device)),
            touch_edges: architecture.touch_edges,
            touch_planes: architecture.touch_planes,
        }
    }

    /// The model with its GCNs rescaled to `start` ([`ZnGcn::started`]),
    /// after every parameter is drawn (so every start uses the same
    /// random numbers).
    pub fn started(self, start: super::layers::GcnStart) -> ReconModel {
        ReconModel {
            first: self.first.started(start),
            second: self.second.started(start),
            ..self
        }
    }

    /// One deformation's touch locality (`None` when off): its extra
    /// neighbours (if the messages are on) and the offset features
    /// `[B, V, features]` to add to the vertex features (if on).
    fn locality_of(
        &self,
        graph: &MeshGraph,
        x: &Tensor<3>,
        classes: &Tensor<2, Int>,
    ) -> (Option<LocalTouch>, Option<Tensor<3>>) {
        if self.locality <= 0.0 {
            return (None, None);
        }
        let local = local_touch(
            graph,
            x.clone(),
            classes.clone(),
            self.locality,
            self.locality_weights,
            self.touch_planes,
        );
        let features = self.offsets.as_ref().map(|linear| {
            let [b, n, _] = x.dims();
            let vv = graph.vision_vertices;
            let on_vision = activetouch_training::linear::linear(linear, local.offsets.clone());
            let f = on_vision.dims()[2];
            Tensor::cat(
                vec![on_vision, Tensor::<3>::zeros([b, n - vv, f], &x.device())],
                1,
            )
        });
        (self.local_messages.then_some(local), features)
    }

    /// The touch code broadcast over `n` vertices, `[B, n, features]`
    /// (`None` when off).
    fn code_of(&self, input: &ReconInput, n: usize) -> Option<Tensor<3>> {
        self.touch_code
            .as_ref()
            .map(|code| code.per_vertex(input.slot_vertices.clone(), &input.filled, n))
    }

    /// The image CNNs' maps of `images` [U, 3, H, W]; `None` for a
    /// touch-only model.
    pub fn image_maps(&self, images: Tensor<4>) -> Option<ImageMaps> {
        match (&self.first_cnn, &self.second_cnn) {
            (Some(first), Some(second)) => Some(ImageMaps {
                first: first.forward(images.clone()),
                second: second.forward(images),
                deformed: None,
                second_host: std::sync::OnceLock::new(),
            }),
            _ => None,
        }
    }

    /// The vision stage of images [U, 3, H, W] seen by `cameras` [U]: the
    /// CNNs' maps and the first deformation of the vision charts, shared
    /// by every instance showing one of the images; `None` for a
    /// touch-only model.
    pub fn vision_stage(
        &self,
        graph: &MeshGraph,
        images: Tensor<4>,
        cameras: &VisionCameras,
    ) -> Option<ImageMaps> {
        let [u, _, _, _] = images.dims();
        let mut maps = self.image_maps(images)?;
        maps.deformed = Some(self.first_deformation(graph, &maps, None, cameras, u));
        Some(maps)
    }

    /// The vision charts [B, vision vertices, 3] after the first
    /// deformation: the sphere moved by the first GCN from the first CNN's
    /// pooled features and the positions.
    fn first_deformation(
        &self,
        graph: &MeshGraph,
        maps: &ImageMaps,
        index: Option<&[i64]>,
        cameras: &VisionCameras,
        b: usize,
    ) -> Tensor<3> {
        let device = cameras.translation.device();
        let vision_vertices = initial_vision_vertices(graph, b, &device);
        // (The vision charts' graph does not depend on the slots.)
        let vision_graph =
            BatchGraph::new(graph, &vec![vec![false; graph.slots]; b], true, &device);
        let features = Tensor::cat(
            vec![
                vision::pool(&maps.first, index, vision_vertices.clone(), cameras),
                vision_vertices.clone(),
            ],
            2,
        );
        vision_vertices + self.first.forward(features, &vision_graph)
    }

    /// Predicted vertices [B, V, 3] (object frame, metres): the vision
    /// charts deformed, then the slots as given.
    pub fn forward(&self, graph: &MeshGraph, input: &ReconInput) -> Tensor<3> {
        let maps = input
            .images
            .as_ref()
            .and_then(|images| self.image_maps(images.clone()));
        self.forward_with_maps(graph, input, maps.as_ref())
    }

    /// [`forward`](Self::forward) with the image maps already computed
    /// (`input.images` is then not read; `input.image_index` maps
    /// instances to the maps' images).
    pub fn forward_with_maps(
        &self,
        graph: &MeshGraph,
        input: &ReconInput,
        maps: Option<&ImageMaps>,
    ) -> Tensor<3> {
        self.deformations(graph, input, maps, false)
            .pop()
            .expect("at least one deformation")
    }

    /// The predicted vertices [B, V, 3] after each deformation, in order
    /// (a V&T model's first deformation moves the vision charts alone, so
    /// its list starts with the second): for deep supervision. The last
    /// is [`forward`](Self::forward)'s.
    pub fn forward_stages(&self, graph: &MeshGraph, input: &ReconInput) -> Vec<Tensor<3>> {
        let maps = input
            .images
            .as_ref()
            .and_then(|images| self.image_maps(images.clone()));
        self.deformations(graph, input, maps.as_ref(), true)
    }

    /// The deformations of [`forward_with_maps`](Self::forward_with_maps):
    /// with `every`, the positions after each one (on the tensor path),
    /// else the last alone.
    fn deformations(
        &self,
        graph: &MeshGraph,
        input: &ReconInput,
        maps: Option<&ImageMaps>,
        every: bool,
    ) -> Vec<Tensor<3>> {
        let device = input.slot_vertices.device();
        let [b, _, _] = input.slot_vertices.dims();
        let vv = graph.vision_vertices;
        // Every slot's centre is joined to the vision charts' borders,
        // filled or not, as the release's fixed adjacency does
        // (assets/paper.md §4): a border vertex then always aggregates over
        // the same neighbours, and an empty slot's mask embedding, not a
        // missing edge, tells it the slot is empty. (Joining only filled
        // slots made "no touch yet" a separate regime the model fitted
        // badly: a border vertex's degree went from 6 to 6 + 20.)
        let all_slots = vec![vec![true; graph.slots]; b];
        let full = BatchGraph::new(graph, &all_slots, false, &device);
        // (Every vertex, but no touch edge: the vision charts' graph.)
        let without = (self.touch_edges != TouchEdges::AllLayers)
            .then(|| BatchGraph::new(graph, &vec![vec![false; graph.slots]; b], false, &device));
        let graphs = match (self.touch_edges, &without) {
            (TouchEdges::HiddenLayers, Some(without)) => LayerGraphs {
                hidden: &full,
                output: without,
            },
            (TouchEdges::None, Some(without)) => LayerGraphs::same(without),
            _ => LayerGraphs::same(&full),
        };
        let movable = {
            let mut m = vec![0.0f32; graph.vertices()];
            m[..vv].fill(1.0);
            Tensor::<3>::from_data(TensorData::new(m, [1, graph.vertices(), 1]), &device)
        };
        match (maps, &input.cameras, self.first_cnn.is_some()) {
            (Some(image_maps), Some(cameras), true) => {
                let index = input.image_index.as_deref();
                let vision_vertices = match (&image_maps.deformed, index) {
                    (Some(deformed), Some(index)) => deformed.clone().select(
                        0,
                        Tensor::<1, Int>::from_data(TensorData::new(index.to_vec(), [b]), &device),
                    ),
                    (Some(deformed), None) => deformed.clone(),
                    (None, _) => self.first_deformation(graph, image_maps, index, cameras, b),
                };
                if !every && activetouch_training::device::is_plain_cpu(&device) {
                    return vec![self.deform_host(
                        graph,
                        input,
                        graphs,
                        super::host::values(vision_vertices),
                        &[&self.second, &self.second],
                        Some((image_maps, index, cameras)),
                    )];
                }
                let mut x = Tensor::cat(vec![vision_vertices, input.slot_vertices.clone()], 1);
                let code = self.code_of(input, x.dims()[1]);
                let mut stages = Vec::new();
                for _ in 0..2 {
                    let (local, offsets) = self.locality_of(graph, &x, &input.classes);
                    let mut features = vision::pool(&image_maps.second, index, x.clone(), cameras)
                        + self.positional.forward(x.clone())
                        + self.mask.forward(input.classes.clone());
                    if let Some(offsets) = offsets {
                        features = features + offsets;
                    }
                    if let Some(code) = &code {
                        features = features + code.clone();
                    }
                    x = x + self.second.forward_graphs(features, graphs, local.as_ref())
                        * movable.clone();
                    if every {
                        stages.push(x.clone());
                    }
                }
                if !every {
                    stages.push(x);
                }
                stages
            }
            (_, _, false) if !every && activetouch_training::device::is_plain_cpu(&device) => {
                vec![self.forward_touch_host(graph, input, graphs)]
            }
            (_, _, false) => {
                let vision_vertices = initial_vision_vertices(graph, b, &device);
                let mut x = Tensor::cat(vec![vision_vertices, input.slot_vertices.clone()], 1);
                let code = self.code_of(input, x.dims()[1]);
                let mut stages = Vec::new();
                for step in 0..3 {
                    let (local, offsets) = self.locality_of(graph, &x, &input.classes);
                    let mut features = self.positional.forward(x.clone())
                        + self.mask.forward(input.classes.clone());
                    if let Some(offsets) = offsets {
                        features = features + offsets;
                    }
                    if let Some(code) = &code {
                        features = features + code.clone();
                    }
                    let gcn = if step == 0 { &self.first } else { &self.second };
                    x = x + gcn.forward_graphs(features, graphs, local.as_ref()) * movable.clone();
                    if every {
                        stages.push(x.clone());
                    }
                }
                if !every {
                    stages.push(x);
                }
                stages
            }
            _ => panic!("a vision-and-touch model needs images and cameras"),
        }
    }
}

impl ReconModel {
    /// The touch-only branch of [`forward_with_maps`](Self::forward_with_maps)
    /// on the host (`recon::host`): the same three deformations, the same
    /// digits.
    fn forward_touch_host(
        &self,
        graph: &MeshGraph,
        input: &ReconInput,
        graphs: LayerGraphs,
    ) -> Tensor<3> {
        let [b, _, _] = input.slot_vertices.dims();
        let vv = graph.vision_vertices;
        let sphere: Vec<f32> = graph.initial[..vv].iter().flatten().copied().collect();
        let vision: Vec<f32> = sphere.repeat(b);
        self.deform_host(
            graph,
            input,
            graphs,
            vision,
            &[&self.first, &self.second, &self.second],
            None,
        )
    }

    /// Deformations on the host (`recon::host`) from the vision charts'
    /// vertices `vision [B, vision vertices, 3]` and the input's slots: one
    /// per GCN of `gcns`, each with the second image CNN's pooled features
    /// when `pooled` is given. The same operations, in the same order, as
    /// the tensor path of [`forward_with_maps`](Self::forward_with_maps).
    fn deform_host(
        &self,
        graph: &MeshGraph,
        input: &ReconInput,
        graphs: LayerGraphs,
        vision: Vec<f32>,
        gcns: &[&ZnGcn],
        pooled: Option<(&ImageMaps, Option<&[i64]>, &VisionCameras)>,
    ) -> Tensor<3> {
        let device = input.slot_vertices.device();
        let [b, slot_rows, _] = input.slot_vertices.dims();
        let vv = graph.vision_vertices;
        let n = vv + slot_rows;
        let slots = super::host::values(input.slot_vertices.clone());
        let mut x = Vec::with_capacity(b * n * 3);
        for i in 0..b {
            x.extend_from_slice(&vision[i * vv * 3..(i + 1) * vv * 3]);
            x.extend_from_slice(&slots[i * slot_rows * 3..(i + 1) * slot_rows * 3]);
        }
        let classes: Vec<i64> = input
            .classes
            .clone()
            .into_data()
            .convert::<i64>()
            .try_to_vec::<i64>()
            .expect("int classes");
        let mask = self.mask.forward_values(&classes);
        let positions =
            |x: &[f32]| Tensor::<3>::from_data(TensorData::new(x.to_vec(), [b, n, 3]), &device);
        // The positional embedding row by row (each row is its own
        // product over the same few inputs, so computing a row once for
        // every place it occurs gives the same digits): the slots never
        // move, so theirs is computed once for every deformation (each
        // distinct slot vertex once: the instances share charts), and a
        // vision chart shared by every instance (the sphere, or one
        // object's first deformation) once for all of them.
        let mut slot_positions: Vec<f32> = Vec::with_capacity(b * slot_rows * 3);
        for i in 0..b {
            slot_positions.extend_from_slice(&x[(i * n + vv) * 3..(i + 1) * n * 3]);
        }
        let slot_positional = self.positional.forward_values_distinct(&slot_positions);
        let positional_of = |x: &[f32]| -> Vec<f32> {
            let vision_of = |i: usize| &x[i * n * 3..(i * n + vv) * 3];
            let shared = (1..b).all(|i| {
                vision_of(i)
                    .iter()
                    .zip(vision_of(0))
                    .all(|(p, q)| p.to_bits() == q.to_bits())
            });
            let vision_positional = if shared {
                self.positional.forward_values(vision_of(0))
            } else {
                let mut rows: Vec<f32> = Vec::with_capacity(b * vv * 3);
                for i in 0..b {
                    rows.extend_from_slice(vision_of(i));
                }
                self.positional.forward_values(&rows)
            };
            let width = self.positional.width();
            let mut out = Vec::with_capacity(b * n * width);
            for i in 0..b {
                let v = if shared { 0 } else { i };
                out.extend_from_slice(&vision_positional[v * vv * width..(v + 1) * vv * width]);
                out.extend_from_slice(
                    &slot_positional[i * slot_rows * width..(i + 1) * slot_rows * width],
                );
            }
            out
        };
        let offsets_linear = self.offsets.as_ref().map(super::host::HostLinear::new);
        let code = self.code_of(input, n).map(super::host::values);
        for gcn in gcns {
            // (The positions as a tensor, for burn's projection and
            // locality weights.)
            let at = positions(&x);
            let positional = positional_of(&x);
            let mut features = match pooled {
                Some((maps, index, cameras)) => {
                    let mut f = vision::pool_values(maps.second_host(), index, at.clone(), cameras);
                    super::host::add_in_place(&mut f, &positional);
                    f
                }
                None => positional,
            };
            super::host::add_in_place(&mut features, &mask);
            let width = features.len() / (b * n);
            let mut local = None;
            if self.locality > 0.0 {
                let touch = local_touch(
                    graph,
                    at,
                    input.classes.clone(),
                    self.locality,
                    self.locality_weights,
                    self.touch_planes,
                );
                if let Some(linear) = &offsets_linear {
                    let offsets =
                        linear.forward(&super::host::values(touch.offsets.clone()), b * vv);
                    // (burn adds the offsets concatenated with zeros for the
                    // slot vertices.)
                    for i in 0..b {
                        let rows = &mut features[i * n * width..(i + 1) * n * width];
                        let (on_vision, on_slots) = rows.split_at_mut(vv * width);
                        super::host::add_in_place(
                            on_vision,
                            &offsets[i * vv * width..(i + 1) * vv * width],
                        );
                        for v in on_slots {
                            *v += 0.0;
                        }
                    }
                }
                if self.local_messages {
                    local = Some(super::graph::HostLocal::new(&touch));
                }
            }
            if let Some(code) = &code {
                super::host::add_in_place(&mut features, code);
            }
            let (moved, _) = gcn.forward_values(features, b, n, graphs, local.as_ref());
            // x + offset · movable (1 on the vision charts, 0 on the slots).
            for (r, (p, d)) in x.chunks_exact_mut(3).zip(moved.chunks_exact(3)).enumerate() {
                let movable = if r % n < vv { 1.0f32 } else { 0.0 };
                for (p, d) in p.iter_mut().zip(d) {
                    *p += d * movable;
                }
            }
        }
        Tensor::from_data(TensorData::new(x, [b, n, 3]), &device)
    }
}

/// The undeformed vision charts (the sphere) for a batch of `b`:
/// [B, vision vertices, 3].
fn initial_vision_vertices(graph: &MeshGraph, b: usize, device: &Device) -> Tensor<3> {
    let vv = graph.vision_vertices;
    let sphere: Vec<f32> = graph.initial[..vv].iter().flatten().copied().collect();
    Tensor::<3>::from_data(TensorData::new(sphere, [1, vv, 3]), device).repeat_dim(0, b)
}

/// The mask classes of a batch: vision vertices, then every slot's class
/// repeated over its 25 vertices.
pub fn mask_classes(
    graph: &MeshGraph,
    slot_classes: &[Vec<i64>],
    device: &Device,
) -> Tensor<2, Int> {
    let b = slot_classes.len();
    let mut classes = Vec::with_capacity(b * graph.vertices());
    for slots in slot_classes {
        classes.extend(std::iter::repeat_n(MASK_VISION, graph.vision_vertices));
        for &c in slots {
            classes.extend(std::iter::repeat_n(c, SLOT_VERTICES));
        }
    }
    Tensor::<2, Int>::from_data(TensorData::new(classes, [b, graph.vertices()]), device)
}

/// The chart sphere and graph of a setting.
pub fn setting_graph(setting: Setting) -> MeshGraph {
    MeshGraph::new(&ChartSphere::new(), setting.slots())
}

/// [`setting_graph`] with the vision charts on a sphere of `radius_m`
/// metres instead of the release's [`RADIUS`](crate::sphere::RADIUS).
pub fn setting_graph_with(setting: Setting, radius_m: f32) -> MeshGraph {
    MeshGraph::new(
        &ChartSphere::with(crate::sphere::CHARTS, radius_m),
        setting.slots(),
    )
}

#[cfg(test)]
mod tests;
