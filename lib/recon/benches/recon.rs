//! Forward and forward + backward time of the reconstruction model per
//! batch of 12 (appendix C.2's batch size) for T_G and V&T_G on burn's flex
//! CPU backend, with the appendix-scale GCN (10 layers × 350, our default)
//! and the quickstart one (4 × 64). Inputs are synthetic (20 filled touch
//! slots of random charts, random images); the loss is the mean squared
//! vertex position, so only the model is timed.
//! Run: `cargo bench -p activetouch-recon --bench recon`
//! (`ACTIVETOUCH_BENCH_STEPS` timed repetitions after one warm-up, default 3).
//!
//! `ACTIVETOUCH_BENCH_TWIN=DIR` times instead what `tools/bench-vs-pytorch.sh`
//! compares with PyTorch: one training step (forward, backward, Adam) of the
//! mid presets' models (`assets/configs/recon_mid_{t_g,vt_g}.toml`: their
//! GCN, batch size, sphere and touch locality) in T_G and V&T_G, printing
//! `burn S s per step` lines, and writes each setting's graph and model
//! shape to DIR/graph_SETTING.json for the PyTorch twin
//! (`tests/python/recon_torch.py`); with `ACTIVETOUCH_BENCH_UNFUSED=1`
//! every other step runs without the fused host operations (graph
//! aggregation, positional code, batch norm + ReLU: the tensor operations
//! they replace), printing `unfused S s per step` lines too (medians);
//! `ACTIVETOUCH_BENCH_SETTINGS=t_g` (or `vt_g`) times one setting alone.

// The allocator of the tools (tools/common/mod.rs), so that the bench
// times what a training run does.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::time::Instant;

use activetouch_recon::layers::GcnShape;
use activetouch_recon::model::{ReconInput, ReconModel, Setting, setting_graph};
use activetouch_recon::testing::{set_fused_operations, synthetic_input};
use burn::module::Module;
use burn::tensor::Device;

const BATCH: usize = 12;

fn input(setting: Setting, device: &Device) -> (activetouch_recon::graph::MeshGraph, ReconInput) {
    input_of(setting_graph(setting), setting, BATCH, device)
}

/// The synthetic input of `batch` instances on `graph`, every slot filled.
fn input_of(
    graph: activetouch_recon::graph::MeshGraph,
    setting: Setting,
    batch: usize,
    device: &Device,
) -> (activetouch_recon::graph::MeshGraph, ReconInput) {
    let filled = vec![vec![true; graph.slots]; batch];
    let input = synthetic_input(&graph, setting, filled, device);
    (graph, input)
}

/// The graph as the PyTorch twin reads it.
fn graph_json(graph: &activetouch_recon::graph::MeshGraph) -> serde_json::Value {
    serde_json::json!({
        "vertices": graph.vertices(),
        "vision_vertices": graph.vision_vertices,
        "slots": graph.slots,
        "edges": graph.edges,
        "vision_edges": graph.vision_edges,
        "vision_border": graph.vision_border,
        "slot_centres": (0..graph.slots).map(|s| graph.slot_centre(s)).collect::<Vec<_>>(),
        "initial": graph.initial,
        "faces": graph.faces,
        "vision_faces": graph.vision_faces,
    })
}

/// One training step (forward, backward, Adam; lr 1e-3) of each mid
/// preset's model (`assets/configs/recon_mid_SETTING.toml`: its GCN, its
/// architecture, its batch size, its sphere), mean seconds over `steps`
/// after one warm-up.
fn twin(dir: &std::path::Path, steps: usize) {
    use activetouch_recon::train::ReconConfig;
    use activetouch_training::run::TrainerConfig;
    use burn::optim::GradientsParams;
    std::fs::create_dir_all(dir).expect("the twin's folder");
    println!(
        "reconstruction model (the mid presets, assets/configs/recon_mid_SETTING.toml), burn flex on {} threads, {steps} steps after one warm-up:",
        rayon::current_num_threads()
    );
    // (`ACTIVETOUCH_BENCH_SETTINGS=t_g` times one setting, to profile it.)
    let only = std::env::var("ACTIVETOUCH_BENCH_SETTINGS").ok();
    let unfused_too = std::env::var_os("ACTIVETOUCH_BENCH_UNFUSED").is_some_and(|v| v != "0");
    for setting in [Setting::TG, Setting::VtG] {
        if only
            .as_deref()
            .is_some_and(|o| !o.split(',').any(|n| n == setting.name()))
        {
            continue;
        }
        let preset = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(format!(
            "../../assets/configs/recon_mid_{}.toml",
            setting.name()
        ));
        let config = ReconConfig::load(&preset).expect("the mid preset");
        let (gcn, architecture) = (config.gcn, config.architecture);
        let batch = config.fit.batch_size;
        let device = Device::flex().autodiff();
        device.seed(0);
        let mut model = ReconModel::with(setting, gcn, architecture, &device);
        let (graph, input) = input_of(config.graph(), setting, batch, &device);
        let mut twin = graph_json(&graph);
        twin["model"] = serde_json::json!({
            "layers": gcn.layers,
            "hidden": gcn.hidden,
            "shared": gcn.shared,
            "batch": batch,
            "sigma": architecture.touch_locality_m,
            "touch_planes": architecture.touch_planes,
            "touch_edges": serde_json::to_value(architecture.touch_edges).unwrap(),
            "locality_paths": serde_json::to_value(architecture.locality_paths).unwrap(),
            "locality_weights": serde_json::to_value(architecture.locality_weights).unwrap(),
        });
        std::fs::write(
            dir.join(format!("graph_{}.json", setting.name())),
            twin.to_string(),
        )
        .expect("the graph file");
        // The trainers' Adam (ε = 1e-8, PyTorch's; its fused update on flex).
        let mut optimizer =
            activetouch_training::run::adam(activetouch_training::run::ADAM_EPSILON);
        // Steps alternate between the sides timed, so that both see the
        // same machine (this kind of VM drifts by a quarter in minutes).
        let sides: &[bool] = if unfused_too { &[true, false] } else { &[true] };
        let mut times = vec![Vec::new(); sides.len()];
        for step in 0..(steps + 1) * sides.len() {
            let side = step % sides.len();
            set_fused_operations(sides[side]);
            let start = Instant::now();
            let loss = model.forward(&graph, &input).powf_scalar(2.0).mean();
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            model = optimizer.step(1e-3, model, grads);
            if step >= sides.len() {
                times[side].push(start.elapsed().as_secs_f64());
            }
        }
        set_fused_operations(true);
        for (side, times) in times.iter_mut().enumerate() {
            times.sort_by(f64::total_cmp);
            let median = times[times.len() / 2];
            println!(
                "  {:5} {} {median:.3} s per step ({} vertices, GCN {} × {}, batch {batch}; median of {steps})",
                setting.name(),
                if side == 0 { "burn" } else { "unfused" },
                graph.vertices(),
                gcn.layers,
                gcn.hidden
            );
        }
    }
}

fn main() {
    // As the tools: freed memory kept for the next step.
    activetouch_training::host::keep_freed_memory();
    let steps = std::env::var("ACTIVETOUCH_BENCH_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3usize);
    if let Ok(dir) = std::env::var("ACTIVETOUCH_BENCH_TWIN") {
        twin(std::path::Path::new(&dir), steps);
        return;
    }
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
