use super::*;
use crate::graph::{MeshGraph, SLOT_VERTICES};
use crate::layers::GcnShape;
use crate::layers::{MASK_EMPTY, MASK_NO_TOUCH, MASK_TOUCH};
use crate::locality::ReconArchitecture;
use crate::vision::VisionCameras;
use burn::module::Module;
use burn::module::{ModuleVisitor, Param};
use burn::tensor::{Device, Tensor, TensorData};
use burn::tensor::{Distribution, Gradients};

/// The tests' GCN.
const SMALL_GCN: GcnShape = GcnShape {
    layers: 3,
    hidden: 16,
    shared: 0.33,
};

/// The locality at 5 cm on the given paths.
fn locality(paths: crate::locality::LocalityPaths) -> ReconArchitecture {
    ReconArchitecture {
        touch_locality_m: 0.05,
        locality_paths: paths,
        ..ReconArchitecture::default()
    }
}

/// A model with the touch locality on both paths, its parameters drawn from
/// `seed`.
fn seeded_local_model(setting: Setting, gcn: GcnShape, seed: u64, device: &Device) -> ReconModel {
    activetouch_training::device::seeded(device, seed, || {
        ReconModel::with(
            setting,
            gcn,
            locality(crate::locality::LocalityPaths::Both),
            device,
        )
    })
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
    slots =
        slots * Tensor::<3>::from_data(TensorData::new(keep, [2, k * SLOT_VERTICES, 1]), device);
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
                translation: Tensor::<2>::from_floats([[0.0, 0.0, -0.6], [0.0, 0.0, -0.6]], device),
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
    let messages_only = locality(crate::locality::LocalityPaths::Messages);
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
/// settings, with and without the locality and the touch code, with and
/// without shared image maps.
#[test]
fn host_forward_equals_the_tensor_forward() {
    let plain = Device::flex();
    let tensors = Device::flex().autodiff();
    let architectures = [
        ReconArchitecture::default(),
        locality(crate::locality::LocalityPaths::Both),
        ReconArchitecture {
            locality_weights: crate::locality::LocalityWeights::Gated,
            ..locality(crate::locality::LocalityPaths::Both)
        },
        ReconArchitecture {
            touch_code_width: 16,
            ..locality(crate::locality::LocalityPaths::Both)
        },
        ReconArchitecture {
            touch_planes: true,
            touch_edges: crate::locality::TouchEdges::HiddenLayers,
            ..locality(crate::locality::LocalityPaths::Both)
        },
        ReconArchitecture {
            touch_edges: crate::locality::TouchEdges::None,
            ..locality(crate::locality::LocalityPaths::Both)
        },
    ];
    for setting in Setting::ALL {
        let graph = setting_graph(setting);
        for (a, architecture) in architectures.into_iter().enumerate() {
            let model = activetouch_training::device::seeded(&plain, 5 + a as u64, || {
                ReconModel::with(setting, SMALL_GCN, architecture, &plain)
            });
            let on_tensors = model.clone().to_device(&tensors);
            let input_plain = input(setting, &graph, &plain);
            let input_tensors = moved(&input_plain, &tensors);
            activetouch_training::testing::assert_same_bits(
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
                activetouch_training::testing::assert_same_bits(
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
/// size), which [`activetouch_training::conv::conv2d`] now avoids on non-flex devices
/// by convolving in bands (the image CNN alone, two 256² images: the
/// first layers' weight gradients from 110% and 87% off to 5–6%);
/// (2) a remaining 2–18% difference in every layer of that CNN, not
/// found (a single conv + batch norm at 64² agrees within 1e-6). Open.
#[cfg(feature = "wgpu")]
#[test]
fn the_gpu_backend_computes_what_the_cpu_backend_does() {
    let cpu = Device::flex().autodiff();
    let gpu = Device::wgpu(Default::default()).autodiff();
    let architecture = locality(crate::locality::LocalityPaths::Both);
    for setting in [Setting::TG, Setting::VtG] {
        let graph = setting_graph(setting);
        let model = activetouch_training::device::seeded(&cpu, 11, || {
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
    let local = locality(crate::locality::LocalityPaths::Both);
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

/// A setting is spelt the same in configs (serde), on the command line
/// (clap) and in run folders and reports (`name`).
#[test]
fn setting_names_agree_everywhere() {
    use clap::ValueEnum;
    for setting in Setting::ALL {
        let serde = serde_json::to_value(setting).unwrap();
        let clap = setting.to_possible_value().unwrap();
        assert_eq!(serde.as_str(), Some(setting.name()));
        assert_eq!(clap.get_name(), setting.name());
    }
    assert_eq!(Setting::value_variants(), Setting::ALL);
}

/// A model started at the sphere (`gcn_init = "sphere"`) moves the
/// sphere's vertices at the start by under a tenth of what burn's start
/// does, and the release's start (weights 1.8× burn's in every layer)
/// by far more than burn's; all three draw the same random
/// numbers (their weights are burn's draw rescaled).
#[test]
fn the_sphere_start_begins_near_the_sphere() {
    use crate::layers::{GcnInit, GcnStart};
    let device = Device::flex();
    let setting = Setting::TG;
    let graph = setting_graph(setting);
    let gcn = GcnShape {
        layers: 4,
        hidden: 64,
        shared: 0.33,
    };
    let vv = graph.vision_vertices;
    let input = input(setting, &graph, &device);
    let rms_move = |init: GcnInit| {
        let model = seeded_local_model(setting, gcn, 3, &device).started(GcnStart {
            init,
            output_scale: 0.01,
        });
        let out: Vec<f32> = model
            .forward(&graph, &input)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let mut squares = 0.0f64;
        for b in 0..2 {
            for v in 0..vv {
                for c in 0..3 {
                    let moved = out[(b * graph.vertices() + v) * 3 + c] - graph.initial[v][c];
                    squares += (moved as f64).powi(2);
                }
            }
        }
        (squares / (2 * vv) as f64).sqrt()
    };
    let (sphere, release, burn) = (
        rms_move(GcnInit::Sphere),
        rms_move(GcnInit::Release),
        rms_move(GcnInit::Burn),
    );
    println!("RMS move at the start (m): sphere {sphere:.4}, release {release:.4}, burn {burn:.4}");
    assert!(sphere < burn / 10.0, "{sphere} {burn}");
    assert!(release > burn, "{release} {burn}");
}

/// Deep supervision's stages: three in a touch-only setting, two with
/// vision (the first deformation moves the vision charts alone), the last
/// of them the forward pass itself, every bit.
#[test]
fn the_last_stage_is_the_forward_pass() {
    let device = Device::flex().autodiff();
    for setting in [Setting::TG, Setting::VtP] {
        let graph = setting_graph(setting);
        let model = seeded_local_model(setting, SMALL_GCN, 4, &device);
        let input = input(setting, &graph, &device);
        let mut stages = model.forward_stages(&graph, &input);
        assert_eq!(stages.len(), if setting.uses_vision() { 2 } else { 3 });
        activetouch_training::testing::assert_same_bits(
            stages.pop().unwrap(),
            model.forward(&graph, &input),
        );
    }
}
