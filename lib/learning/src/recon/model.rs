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
use serde::{Deserialize, Serialize};

use super::graph::{BatchGraph, MeshGraph, SLOT_VERTICES};
use super::layers::{GcnShape, MASK_VISION, MaskEmbedding, PositionalEmbedding, ZnGcn};
use super::locality::{LocalTouch, ReconArchitecture, local_touch};
use super::sphere::ChartSphere;
use super::vision::{self, ImageCnn, VisionCameras};

/// The four learning settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Setting {
    /// Touch only, poking: the middle finger's touch per action.
    TP,
    /// Touch only, grasping: the 4 fingers' touches per action.
    TG,
    /// Vision and touch, poking.
    VtP,
    /// Vision and touch, grasping.
    VtG,
}

impl Setting {
    pub const ALL: [Setting; 4] = [Setting::TP, Setting::TG, Setting::VtP, Setting::VtG];

    pub fn parse(name: &str) -> Option<Setting> {
        match name {
            "t_p" => Some(Setting::TP),
            "t_g" => Some(Setting::TG),
            "vt_p" => Some(Setting::VtP),
            "vt_g" => Some(Setting::VtG),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Setting::TP => "t_p",
            Setting::TG => "t_g",
            Setting::VtP => "vt_p",
            Setting::VtG => "vt_g",
        }
    }

    pub fn uses_vision(self) -> bool {
        matches!(self, Setting::VtP | Setting::VtG)
    }

    /// Fingers read per action: the middle finger when poking, all when
    /// grasping (assets/paper.md §2).
    pub fn fingers(self) -> &'static [usize] {
        match self {
            Setting::TP | Setting::VtP => &[1],
            Setting::TG | Setting::VtG => &[0, 1, 2, 3],
        }
    }

    /// Touch-chart slots K: 5 actions × fingers per action.
    pub fn slots(self) -> usize {
        5 * self.fingers().len()
    }

    /// Feature width of the GCN input: 50 touch only, 118 with vision.
    pub fn features(self) -> usize {
        if self.uses_vision() {
            vision::FEATURES
        } else {
            50
        }
    }
}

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
    /// first use.
    second_host: std::sync::OnceLock<Vec<([usize; 4], Vec<f32>)>>,
}

impl ImageMaps {
    fn second_host(&self) -> &[([usize; 4], Vec<f32>)] {
        self.second_host.get_or_init(|| {
            self.second
                .iter()
                .map(|m| (m.dims(), super::host::values(m.clone())))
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
    /// The locality's offset feature (3 → features), when on.
    offsets: Option<Linear>,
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
            first: ZnGcn::new(if vision { f + 3 } else { f }, 3, gcn, device),
            second: ZnGcn::new(f, 3, gcn, device),
            first_cnn: vision.then(|| ImageCnn::new(device)),
            second_cnn: vision.then(|| ImageCnn::new(device)),
            locality: architecture.touch_locality_m,
            local_messages: local && architecture.locality_paths.messages(),
            offsets: (local && architecture.locality_paths.offsets())
                .then(|| LinearConfig::new(3, f).init(device)),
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
        let local = local_touch(graph, x.clone(), classes.clone(), self.locality);
        let features = self.offsets.as_ref().map(|linear| {
            let [b, n, _] = x.dims();
            let vv = graph.vision_vertices;
            let on_vision = linear.forward(local.offsets.clone());
            let f = on_vision.dims()[2];
            Tensor::cat(
                vec![on_vision, Tensor::<3>::zeros([b, n - vv, f], &x.device())],
                1,
            )
        });
        (self.local_messages.then_some(local), features)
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
                if crate::device::is_plain_cpu(&device) {
                    return self.deform_host(
                        graph,
                        input,
                        &full,
                        super::host::values(vision_vertices),
                        &[&self.second, &self.second],
                        Some((image_maps, index, cameras)),
                    );
                }
                let mut x = Tensor::cat(vec![vision_vertices, input.slot_vertices.clone()], 1);
                for _ in 0..2 {
                    let (local, offsets) = self.locality_of(graph, &x, &input.classes);
                    let mut features = vision::pool(&image_maps.second, index, x.clone(), cameras)
                        + self.positional.forward(x.clone())
                        + self.mask.forward(input.classes.clone());
                    if let Some(offsets) = offsets {
                        features = features + offsets;
                    }
                    x = x + self.second.forward_local(features, &full, local.as_ref())
                        * movable.clone();
                }
                x
            }
            (_, _, false) if crate::device::is_plain_cpu(&device) => {
                self.forward_touch_host(graph, input, &full)
            }
            (_, _, false) => {
                let vision_vertices = initial_vision_vertices(graph, b, &device);
                let mut x = Tensor::cat(vec![vision_vertices, input.slot_vertices.clone()], 1);
                for step in 0..3 {
                    let (local, offsets) = self.locality_of(graph, &x, &input.classes);
                    let mut features = self.positional.forward(x.clone())
                        + self.mask.forward(input.classes.clone());
                    if let Some(offsets) = offsets {
                        features = features + offsets;
                    }
                    let gcn = if step == 0 { &self.first } else { &self.second };
                    x = x + gcn.forward_local(features, &full, local.as_ref()) * movable.clone();
                }
                x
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
        full: &BatchGraph,
    ) -> Tensor<3> {
        let [b, _, _] = input.slot_vertices.dims();
        let vv = graph.vision_vertices;
        let sphere: Vec<f32> = graph.initial[..vv].iter().flatten().copied().collect();
        let vision: Vec<f32> = (0..b).flat_map(|_| sphere.iter().copied()).collect();
        self.deform_host(
            graph,
            input,
            full,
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
        full: &BatchGraph,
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
        // move, so theirs is computed once for every deformation, and a
        // vision chart shared by every instance (the sphere, or one
        // object's first deformation) once for all of them.
        let slot_positions: Vec<f32> = (0..b)
            .flat_map(|i| x[(i * n + vv) * 3..(i + 1) * n * 3].iter().copied())
            .collect();
        let slot_positional = self.positional.forward_values(&slot_positions);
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
                let rows: Vec<f32> = (0..b).flat_map(|i| vision_of(i).iter().copied()).collect();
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
                let touch = local_touch(graph, at, input.classes.clone(), self.locality);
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
            let (moved, _) = gcn.forward_values(features, b, n, full, local.as_ref());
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recon::layers::{MASK_EMPTY, MASK_NO_TOUCH, MASK_TOUCH};
    use burn::module::{ModuleVisitor, Param};
    use burn::tensor::Distribution;
    use burn::tensor::Gradients;

    /// The tests' GCN.
    const SMALL_GCN: GcnShape = GcnShape {
        layers: 3,
        hidden: 16,
        shared: 0.33,
    };

    /// The locality at 5 cm on the given paths.
    fn locality(paths: crate::recon::locality::LocalityPaths) -> ReconArchitecture {
        ReconArchitecture {
            touch_locality_m: 0.05,
            locality_paths: paths,
            ..ReconArchitecture::default()
        }
    }

    fn input(setting: Setting, graph: &MeshGraph, device: &Device) -> ReconInput {
        let k = graph.slots;
        // Instance 0: slots 0 and 1 hold charts (a touch, a no-touch),
        // instance 1: all empty.
        let mut classes = vec![vec![MASK_EMPTY; k]; 2];
        classes[0][0] = MASK_TOUCH;
        classes[0][1] = MASK_NO_TOUCH;
        let mut slots = Tensor::<3>::random(
            [2, k * SLOT_VERTICES, 3],
            Distribution::Uniform(-0.2, 0.2),
            device,
        );
        // Empty slots at the origin.
        let mut keep = vec![0.0f32; 2 * k * SLOT_VERTICES];
        keep[..SLOT_VERTICES].fill(1.0);
        slots = slots
            * Tensor::<3>::from_data(TensorData::new(keep, [2, k * SLOT_VERTICES, 1]), device);
        let (images, cameras) = if setting.uses_vision() {
            let rotation = Tensor::<3>::from_floats(
                [[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]],
                device,
            )
            .repeat_dim(0, 2);
            (
                Some(Tensor::<4>::random(
                    [2, 3, 256, 256],
                    Distribution::Uniform(0.0, 1.0),
                    device,
                )),
                Some(VisionCameras {
                    rotation,
                    translation: Tensor::<2>::from_floats(
                        [[0.0, 0.0, -0.6], [0.0, 0.0, -0.6]],
                        device,
                    ),
                    tan_half_fov: 0.577,
                }),
            )
        } else {
            (None, None)
        };
        ReconInput {
            slot_vertices: slots,
            classes: mask_classes(graph, &classes, device),
            filled: classes
                .iter()
                .map(|s| s.iter().map(|&c| c != MASK_EMPTY).collect())
                .collect(),
            images,
            image_index: None,
            cameras,
        }
    }

    /// The architecture's defaults are the paper's model (the same
    /// parameters: the paper's weights load into it and give the same
    /// output); the locality's messages add no parameter and change nothing
    /// for an instance without a touch.
    #[test]
    fn default_architecture_is_the_papers_model() {
        let device = Device::flex();
        let gcn = SMALL_GCN;
        let messages_only = locality(crate::recon::locality::LocalityPaths::Messages);
        for setting in [Setting::TG, Setting::VtP] {
            let graph = setting_graph(setting);
            let input = input(setting, &graph, &device);
            let paper = ReconModel::new(setting, gcn, &device);
            let with = ReconModel::with(setting, gcn, ReconArchitecture::default(), &device);
            let local = ReconModel::with(setting, gcn, messages_only, &device);
            assert_eq!(paper.num_params(), with.num_params());
            assert_eq!(paper.num_params(), local.num_params());
            let with = with.load_record(paper.clone().into_record());
            let local = local.load_record(paper.clone().into_record());
            let paper = paper.forward(&graph, &input);
            let d = (paper.clone() - with.forward(&graph, &input))
                .abs()
                .max()
                .into_scalar::<f32>();
            assert_eq!(d, 0.0, "{setting:?}");
            let local = local.forward(&graph, &input);
            // Instance 1 has no touch: the messages-only model is the paper's.
            let [_, v, _] = paper.dims();
            let none = (paper.clone().slice([1..2, 0..v, 0..3])
                - local.clone().slice([1..2, 0..v, 0..3]))
            .abs()
            .max()
            .into_scalar::<f32>();
            assert!(none < 1e-6, "{setting:?}: {none}");
            let touched = (paper.slice([0..1, 0..v, 0..3]) - local.slice([0..1, 0..v, 0..3]))
                .abs()
                .max()
                .into_scalar::<f32>();
            assert!(touched > 1e-6, "{setting:?}: the locality changed nothing");
        }
    }

    /// On the plain CPU backend the forward pass runs on the host
    /// (`recon::host`); it gives the tensor path's numbers (the autodiff
    /// backend's forward, which takes no host path), every bit: in all four
    /// settings, with and without the locality, with and without shared
    /// image maps.
    #[test]
    fn host_forward_equals_the_tensor_forward() {
        let plain = Device::flex();
        let tensors = Device::flex().autodiff();
        let architectures = [
            ReconArchitecture::default(),
            locality(crate::recon::locality::LocalityPaths::Both),
        ];
        for setting in Setting::ALL {
            let graph = setting_graph(setting);
            for (a, architecture) in architectures.into_iter().enumerate() {
                let model = crate::device::seeded(&plain, 5 + a as u64, || {
                    ReconModel::with(setting, SMALL_GCN, architecture, &plain)
                });
                let on_tensors = model.clone().to_device(&tensors);
                let input_plain = input(setting, &graph, &plain);
                let input_tensors = moved(&input_plain, &tensors);
                crate::testing::assert_same_bits(
                    model.forward(&graph, &input_plain),
                    on_tensors.forward(&graph, &input_tensors),
                );
                if let Some(images) = &input_plain.images {
                    // Shared maps with the first deformation precomputed,
                    // as the oracle uses them.
                    let cameras = input_plain.cameras.as_ref().unwrap();
                    let maps = model.vision_stage(&graph, images.clone(), cameras);
                    let maps_tensors = on_tensors.vision_stage(
                        &graph,
                        input_tensors.images.clone().unwrap(),
                        input_tensors.cameras.as_ref().unwrap(),
                    );
                    let index = ReconInput {
                        image_index: Some(vec![1, 0]),
                        ..input_plain.clone()
                    };
                    let index_tensors = ReconInput {
                        image_index: Some(vec![1, 0]),
                        ..input_tensors.clone()
                    };
                    crate::testing::assert_same_bits(
                        model.forward_with_maps(&graph, &index, maps.as_ref()),
                        on_tensors.forward_with_maps(&graph, &index_tensors, maps_tensors.as_ref()),
                    );
                }
            }
        }
    }

    /// `input` with every tensor moved to `device`.
    fn moved(input: &ReconInput, device: &Device) -> ReconInput {
        ReconInput {
            slot_vertices: input.slot_vertices.clone().to_device(device),
            classes: input.classes.clone().to_device(device),
            filled: input.filled.clone(),
            images: input.images.clone().map(|t| t.to_device(device)),
            image_index: input.image_index.clone(),
            cameras: input.cameras.clone().map(|c| VisionCameras {
                rotation: c.rotation.to_device(device),
                translation: c.translation.to_device(device),
                tan_half_fov: c.tan_half_fov,
            }),
        }
    }

    /// Every parameter's gradient, in visiting order.
    #[cfg(feature = "wgpu")]
    struct CollectGradients<'a> {
        grads: &'a Gradients,
        values: Vec<Vec<f32>>,
    }

    #[cfg(feature = "wgpu")]
    impl ModuleVisitor for CollectGradients<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            if let Some(g) = param.val().grad(self.grads) {
                self.values
                    .push(g.into_data().convert::<f32>().try_to_vec::<f32>().unwrap());
            }
        }
    }

    /// The largest difference of two arrays relative to the larger of
    /// their largest magnitudes.
    #[cfg(feature = "wgpu")]
    fn relative_difference(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        let scale = a
            .iter()
            .chain(b)
            .fold(0.0f32, |m, v| m.max(v.abs()))
            .max(1e-12);
        a.iter()
            .zip(b)
            .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()))
            / scale
    }

    /// The GPU backend (burn's wgpu: lavapipe on a machine without a GPU,
    /// as in CI) computes what the CPU backend does: the same weights and
    /// inputs give the same forward pass and the same gradient of every
    /// parameter, within 1e-4 of each array's largest magnitude (f32 sums
    /// in another order), in a touch-only and a vision-and-touch setting,
    /// with the touch locality on.
    ///
    /// On lavapipe (llvmpipe, LLVM 15; burn 0.22.1's wgpu backend) T_G passes
    /// (forward within 2e-7, gradients within 5e-6) but V&T_G fails (the
    /// image CNNs' gradients), while on the CPU our fast convolution and
    /// burn's own flex conv2d agree within 2e-4. Found in scratch tests:
    /// (1) burn's wgpu `conv2d` weight gradient is wrong for large outputs
    /// (one 3 → 6, 5 × 5 convolution, batch 2, stride 1: right at 128²
    /// outputs, 65–93% off at 160²–256²; the input gradient right at every
    /// size), which [`crate::conv::conv2d`] now avoids on non-flex devices
    /// by convolving in bands (the image CNN alone, two 256² images: the
    /// first layers' weight gradients from 110% and 87% off to 5–6%);
    /// (2) a remaining 2–18% difference in every layer of that CNN, not
    /// found (a single conv + batch norm at 64² agrees within 1e-6). Open.
    #[cfg(feature = "wgpu")]
    #[test]
    fn the_gpu_backend_computes_what_the_cpu_backend_does() {
        let cpu = Device::flex().autodiff();
        let gpu = Device::wgpu(Default::default()).autodiff();
        let architecture = locality(crate::recon::locality::LocalityPaths::Both);
        for setting in [Setting::TG, Setting::VtG] {
            let graph = setting_graph(setting);
            let model = crate::device::seeded(&cpu, 11, || {
                ReconModel::with(setting, SMALL_GCN, architecture, &cpu)
            });
            // fork, not to_device: the copy's parameters are leaves of their
            // own graph (to_device makes them outputs of a move).
            let on_gpu = model.clone().fork(&gpu);
            let input_cpu = input(setting, &graph, &cpu);
            let input_gpu = moved(&input_cpu, &gpu);
            let run = |model: &ReconModel, input: &ReconInput| {
                let out = model.forward(&graph, input);
                let values: Vec<f32> = out
                    .clone()
                    .into_data()
                    .convert::<f32>()
                    .try_to_vec::<f32>()
                    .unwrap();
                let grads = out.powf_scalar(2.0).mean().backward();
                let mut collect = CollectGradients {
                    grads: &grads,
                    values: Vec::new(),
                };
                model.visit(&mut collect);
                (values, collect.values)
            };
            let (out_cpu, grads_cpu) = run(&model, &input_cpu);
            let (out_gpu, grads_gpu) = run(&on_gpu, &input_gpu);
            let forward = relative_difference(&out_cpu, &out_gpu);
            assert!(forward < 1e-4, "{setting:?}: forward differs by {forward}");
            assert_eq!(grads_cpu.len(), grads_gpu.len(), "{setting:?}");
            assert!(!grads_cpu.is_empty());
            let backward = grads_cpu
                .iter()
                .zip(&grads_gpu)
                .map(|(a, b)| relative_difference(a, b))
                .fold(0.0f32, f32::max);
            assert!(
                backward < 1e-4,
                "{setting:?}: gradients differ by {backward}"
            );
            println!(
                "{setting:?}: forward within {forward:.2e}, gradients within {backward:.2e} (relative)"
            );
        }
    }

    struct AllHaveGradients<'a> {
        grads: &'a Gradients,
        missing: usize,
        total: usize,
    }

    impl ModuleVisitor for AllHaveGradients<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            // Batch norms' running statistics are state, not parameters.
            if param.is_require_grad() {
                self.total += 1;
                let ok = param
                    .val()
                    .grad(self.grads)
                    .is_some_and(|g| g.abs().sum().into_scalar::<f32>() > 0.0);
                if !ok {
                    self.missing += 1;
                }
            }
        }
    }

    /// Every setting: output shape, touch slots unmoved, gradients reaching
    /// every parameter.
    #[test]
    fn forward_shapes_unmoved_slots_and_gradients_everywhere() {
        let device = Device::flex().autodiff();
        device.seed(5);
        let gcn = SMALL_GCN;
        let local = locality(crate::recon::locality::LocalityPaths::Both);
        for (setting, architecture) in Setting::ALL
            .into_iter()
            .map(|s| (s, ReconArchitecture::default()))
            .chain(Setting::ALL.into_iter().map(|s| (s, local)))
        {
            let graph = setting_graph(setting);
            let model = ReconModel::with(setting, gcn, architecture, &device);
            let input = input(setting, &graph, &device);
            let out = model.forward(&graph, &input);
            let v = graph.vertices();
            assert_eq!(out.dims(), [2, v, 3], "{setting:?} {architecture:?}");
            let vv = graph.vision_vertices;
            let slots_out = out.clone().slice([0..2, vv..v, 0..3]);
            let moved = (slots_out - input.slot_vertices.clone())
                .abs()
                .max()
                .into_scalar::<f32>();
            assert_eq!(moved, 0.0, "{setting:?}: touch slots moved");
            let vision_moved = (out.clone().slice([0..2, 0..vv, 0..3])
                - Tensor::<3>::from_data(
                    TensorData::new(
                        graph.initial[..vv]
                            .iter()
                            .flatten()
                            .copied()
                            .collect::<Vec<f32>>(),
                        [1, vv, 3],
                    ),
                    &device,
                ))
            .abs()
            .max()
            .into_scalar::<f32>();
            assert!(
                vision_moved > 0.0,
                "{setting:?}: vision charts did not move"
            );
            let grads = out.powf_scalar(2.0).mean().backward();
            let mut check = AllHaveGradients {
                grads: &grads,
                missing: 0,
                total: 0,
            };
            model.visit(&mut check);
            assert!(check.total > 0);
            assert_eq!(
                check.missing, 0,
                "{setting:?}: {} of {} parameters without gradient",
                check.missing, check.total
            );
        }
    }
}
