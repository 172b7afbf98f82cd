//! Forward and forward + backward time of the reconstruction model per
//! batch of 12 (appendix C.2's batch size) for T_G and V&T_G on burn's flex
//! CPU backend, with the appendix-scale GCN (10 layers × 350, our default)
//! and the quickstart one (4 × 64). Inputs are synthetic (20 filled touch
//! slots of random charts, random images); the loss is the mean squared
//! vertex position, so only the model is timed.
//! Run: `cargo bench -p activetouch-learning --bench recon`
//! (`ACTIVETOUCH_BENCH_STEPS` timed repetitions after one warm-up, default 3).

use std::time::Instant;

use activetouch_learning::recon::graph::SLOT_VERTICES;
use activetouch_learning::recon::layers::{GcnShape, MASK_TOUCH};
use activetouch_learning::recon::model::{
    ReconInput, ReconModel, Setting, mask_classes, setting_graph,
};
use activetouch_learning::recon::vision::VisionCameras;
use burn::module::Module;
use burn::tensor::{Device, Distribution, Tensor};

const BATCH: usize = 12;

fn input(
    setting: Setting,
    device: &Device,
) -> (activetouch_learning::recon::graph::MeshGraph, ReconInput) {
    let graph = setting_graph(setting);
    let k = graph.slots;
    let classes = vec![vec![MASK_TOUCH; k]; BATCH];
    let (images, cameras) = if setting.uses_vision() {
        let rotation = Tensor::<3>::from_floats(
            [[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]],
            device,
        )
        .repeat_dim(0, BATCH);
        (
            Some(Tensor::<4>::random(
                [BATCH, 3, 256, 256],
                Distribution::Uniform(0.0, 1.0),
                device,
            )),
            Some(VisionCameras {
                rotation,
                translation: Tensor::<2>::from_floats([[0.0, 0.0, -0.42]], device)
                    .repeat_dim(0, BATCH),
                tan_half_fov: 0.577,
            }),
        )
    } else {
        (None, None)
    };
    let input = ReconInput {
        slot_vertices: Tensor::<3>::random(
            [BATCH, k * SLOT_VERTICES, 3],
            Distribution::Uniform(-0.25, 0.25),
            device,
        ),
        classes: mask_classes(&graph, &classes, device),
        filled: vec![vec![true; k]; BATCH],
        images,
        image_index: None,
        cameras,
    };
    (graph, input)
}

fn main() {
    let steps = std::env::var("ACTIVETOUCH_BENCH_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3usize);
    println!(
        "reconstruction model, batch {BATCH}, burn flex on {} threads, {steps} repetitions after one warm-up:",
        rayon::current_num_threads()
    );
    for (label, gcn) in [
        (
            "GCN 10 × 350",
            GcnShape {
                layers: 10,
                hidden: 350,
                shared: 0.33,
            },
        ),
        (
            "GCN 4 × 64",
            GcnShape {
                layers: 4,
                hidden: 64,
                shared: 0.33,
            },
        ),
    ] {
        for setting in [Setting::TG, Setting::VtG] {
            let device = Device::flex().autodiff();
            device.seed(0);
            let model = ReconModel::new(setting, gcn, &device);
            let (graph, train_input) = input(setting, &device);
            let plain = Device::flex();
            let valid = model.valid();
            let (_, plain_input) = input(setting, &plain);
            let (mut forward, mut both) = (0.0, 0.0);
            for step in 0..steps + 1 {
                let start = Instant::now();
                let _ = valid.forward(&graph, &plain_input).into_data();
                let f = start.elapsed().as_secs_f64();
                let start = Instant::now();
                let grads = model
                    .forward(&graph, &train_input)
                    .powf_scalar(2.0)
                    .mean()
                    .backward();
                drop(grads);
                let b = start.elapsed().as_secs_f64();
                if step > 0 {
                    forward += f / steps as f64;
                    both += b / steps as f64;
                }
            }
            println!(
                "  {:5} {label}: forward {forward:.3} s, forward + backward {both:.3} s ({} vertices)",
                setting.name(),
                graph.vertices()
            );
        }
    }
}
