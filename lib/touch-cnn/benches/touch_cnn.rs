//! Training throughput of Table 5's touch CNN on burn's flex CPU backend:
//! forward + backward + Adam on batches of 32 touch images (random pixels;
//! the loss is the mean squared chart offset, so only the network is timed),
//! once with our layers (the convolution of `activetouch_training::conv`,
//! the batch norm + ReLU of `activetouch_training::norm`, the fully
//! connected layers of `activetouch_training::linear` and the fused
//! update of the trainers' Adam, `activetouch_training::adam`) and once
//! with burn's own. Compare with `tests/python/touch_cnn_torch.py` (the same
//! network in PyTorch).
//! Run: `cargo bench -p activetouch-touch-cnn --bench touch_cnn`
//! (`ACTIVETOUCH_BENCH_STEPS` steps after one warm-up, default 7; the
//! step's time is their median, its parts means).

// The allocator of the tools (tools/common/mod.rs), so that the bench
// times what a training run does.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::time::Instant;

use activetouch_touch_cnn::model::TouchCnn;
use activetouch_training::conv;
use burn::module::Module;
use burn::optim::GradientsParams;
use burn::tensor::{Device, Distribution, Tensor};

const BATCH: usize = 32;

/// Seconds of a training step (median) and mean seconds of its forward,
/// its backward and its Adam update, and of a forward pass alone, without
/// gradients.
fn measure(steps: usize) -> ([f64; 4], f64) {
    let device = Device::flex().autodiff();
    device.seed(0);
    let mut model = TouchCnn::new(&device);
    // The trainers' Adam (ε = 1e-8, PyTorch's; its fused update on flex).
    let mut optimizer = activetouch_training::run::adam(activetouch_training::run::ADAM_EPSILON);
    let mut sums = [0.0f64; 4];
    let mut totals = Vec::new();
    for step in 0..steps + 1 {
        let images = Tensor::<4>::random(
            [BATCH, 3, 121, 121],
            Distribution::Uniform(0.0, 1.0),
            &device,
        );
        let start = Instant::now();
        let loss = model.forward(images).powf_scalar(2.0).mean();
        let _ = loss.clone().into_data();
        let forward = start.elapsed().as_secs_f64();
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        let backward = start.elapsed().as_secs_f64() - forward;
        model = optimizer.step(1e-3, model, grads);
        let total = start.elapsed().as_secs_f64();
        if step > 0 {
            totals.push(total);
            for (s, t) in
                sums.iter_mut()
                    .zip([total, forward, backward, total - forward - backward])
            {
                *s += t / steps as f64;
            }
        }
    }
    let plain = Device::flex();
    let valid = model.valid();
    let images = Tensor::<4>::random(
        [BATCH, 3, 121, 121],
        Distribution::Uniform(0.0, 1.0),
        &plain,
    );
    let start = Instant::now();
    let _ = valid.forward(images).into_data();
    totals.sort_by(f64::total_cmp);
    sums[0] = totals[totals.len() / 2];
    (sums, start.elapsed().as_secs_f64())
}

fn main() {
    // As the tools: freed memory kept for the next step.
    activetouch_training::host::keep_freed_memory();
    let steps = std::env::var("ACTIVETOUCH_BENCH_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(7usize);
    println!(
        "touch CNN (Table 5), batch {BATCH}, burn flex on {} threads, {steps} steps after one warm-up:",
        rayon::current_num_threads()
    );
    // ACTIVETOUCH_BENCH_ONLY=ours|burn times one of the two (for profiling).
    let only = std::env::var("ACTIVETOUCH_BENCH_ONLY").unwrap_or_default();
    for (name, fast) in [("our layers", true), ("burn's layers", false)] {
        if (only == "ours" && !fast) || (only == "burn" && fast) {
            continue;
        }
        conv::set_fast_path(fast);
        activetouch_training::norm::set_fused_norm(fast);
        activetouch_training::adam::set_fused_adam(fast);
        activetouch_training::linear::set_fast_path(fast);
        let ([total, forward, backward, adam], alone) = measure(steps);
        println!(
            "  {name:16} {total:.3} s per training step ({:.1} images/s): forward {forward:.2} s, \
             backward {backward:.2} s, Adam {adam:.2} s; forward alone (no gradients) {alone:.2} s",
            BATCH as f64 / total
        );
    }
}
