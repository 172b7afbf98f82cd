//! Training throughput of Table 5's touch CNN on burn's flex CPU backend:
//! forward + backward + Adam on batches of 32 touch images (random pixels;
//! the loss is the mean squared chart offset, so only the network is timed).
//! Compare with `tests/python/touch_cnn_torch.py` (the same network in
//! PyTorch). Run: `cargo bench -p activetouch-learning --bench touch_cnn`.

use std::time::Instant;

use activetouch_learning::touch_cnn::TouchCnn;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Distribution, Tensor};

fn main() {
    let device = Device::flex().autodiff();
    device.seed(0);
    let mut model = TouchCnn::new(&device);
    let mut optimizer = AdamConfig::new().init();
    let batch = 32;
    let steps = std::env::var("ACTIVETOUCH_BENCH_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5usize);
    let mut times = Vec::new();
    for step in 0..steps + 1 {
        let images = Tensor::<4>::random(
            [batch, 3, 121, 121],
            Distribution::Uniform(0.0, 1.0),
            &device,
        );
        let start = Instant::now();
        let loss = model.forward(images).powf_scalar(2.0).mean();
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optimizer.step(1e-3, model, grads);
        let seconds = start.elapsed().as_secs_f64();
        if step > 0 {
            times.push(seconds);
        }
    }
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    // Forward alone, without gradients.
    let plain = Device::flex();
    let valid = {
        use burn::module::Module;
        model.valid()
    };
    let images = Tensor::<4>::random(
        [batch, 3, 121, 121],
        Distribution::Uniform(0.0, 1.0),
        &plain,
    );
    let start = Instant::now();
    let _ = valid.forward(images).into_data();
    let forward = start.elapsed().as_secs_f64();
    println!(
        "touch CNN (Table 5), batch {batch}, burn flex on {} threads: {mean:.2} s per training step \
         ({:.1} images/s; {steps} steps after one warm-up), forward alone {forward:.2} s",
        rayon::current_num_threads(),
        batch as f64 / mean
    );
}
