//! The CPU convolution layer by layer: the touch CNN's distinct layers of
//! Table 5 at batch 32, or (`ACTIVETOUCH_BENCH_NET=vision`) the vision
//! CNN's of Table 6 at batch 4, as the models' training steps run them:
//! the output, then the input, weight and bias gradients (and the weight
//! and bias gradients alone, the input gradient being the difference); milliseconds and
//! GFLOP/s of each (2 × the multiply-adds of the layer's taps; a stride-2
//! layer's phase planes compute 36 taps for its 25), and which computation
//! serves the layer (`activetouch_training::conv::computation`).
//! Run: `cargo bench -p activetouch-training --bench conv_layers`
//! (`ACTIVETOUCH_BENCH_STEPS` repetitions, default 5, their median;
//! `ACTIVETOUCH_BENCH_BATCH` overrides the batch).

#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::time::Instant;

use activetouch_training::conv::{ConvGeometry, backward_values, computation, forward_values};

/// (input channels, output channels, padding, stride, input side).
type Layer = (usize, usize, usize, usize, usize);

/// The touch CNN's distinct convolutions (Table 5: 5 × 5, padding 2).
const TOUCH: [Layer; 10] = [
    (3, 8, 2, 2, 121),
    (8, 8, 2, 1, 61),
    (8, 16, 2, 2, 61),
    (16, 16, 2, 1, 31),
    (16, 32, 2, 2, 31),
    (32, 32, 2, 1, 16),
    (32, 64, 2, 2, 16),
    (64, 64, 2, 1, 8),
    (64, 128, 2, 2, 8),
    (128, 128, 2, 1, 4),
];

/// The vision CNN's 14 convolutions (Table 6, as `lib/recon/src/vision.rs`
/// reads it), on 256 × 256 images.
const VISION: [Layer; 14] = [
    (3, 6, 2, 1, 256),
    (6, 6, 1, 1, 256),
    (6, 16, 1, 2, 254),
    (16, 16, 1, 1, 126),
    (16, 6, 1, 1, 124),
    (6, 16, 1, 1, 122),
    (16, 32, 1, 2, 120),
    (32, 32, 1, 1, 59),
    (32, 32, 1, 1, 57),
    (32, 32, 1, 1, 55),
    (32, 64, 1, 2, 53),
    (64, 64, 1, 1, 26),
    (64, 64, 1, 1, 24),
    (64, 64, 1, 1, 22),
];

fn median(mut times: Vec<f64>) -> f64 {
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}

fn main() {
    // As the tools: freed memory kept for the next step.
    activetouch_training::host::keep_freed_memory();
    let env = |name: &str| {
        std::env::var(name)
            .ok()
            .and_then(|v| v.parse::<usize>().ok())
    };
    let vision = std::env::var("ACTIVETOUCH_BENCH_NET").as_deref() == Ok("vision");
    let (name, layers, batch): (&str, &[Layer], usize) = if vision {
        ("vision CNN (Table 6)", &VISION, 4)
    } else {
        ("touch CNN (Table 5)", &TOUCH, 32)
    };
    let batch = env("ACTIVETOUCH_BENCH_BATCH").unwrap_or(batch);
    let steps = env("ACTIVETOUCH_BENCH_STEPS").unwrap_or(5).max(1);
    println!(
        "{name} convolutions, batch {batch}, {} threads, median of {steps}:",
        rayon::current_num_threads()
    );
    let (mut total, mut flops_total) = (0.0, 0.0);
    for &(ci, co, padding, stride, side) in layers {
        let g = ConvGeometry {
            in_channels: ci,
            out_channels: co,
            kernel: [5, 5],
            stride,
            padding,
            height: side,
            width: side,
        };
        let value = |i: usize, m: usize| (i % m) as f32 / m as f32 - 0.5;
        let x: Vec<f32> = (0..batch * ci * side * side).map(|i| value(i, 7)).collect();
        let w: Vec<f32> = (0..co * g.patch_len()).map(|i| value(i, 5) * 0.1).collect();
        let b = vec![0.0f32; co];
        let dy: Vec<f32> = (0..batch * co * g.positions())
            .map(|i| value(i, 3))
            .collect();
        let time = |f: &dyn Fn()| {
            f();
            median(
                (0..steps)
                    .map(|_| {
                        let t = Instant::now();
                        f();
                        t.elapsed().as_secs_f64()
                    })
                    .collect(),
            )
        };
        let forward = time(&|| {
            std::hint::black_box(forward_values(batch, &g, &x, &w, &b));
        });
        let backward = time(&|| {
            std::hint::black_box(backward_values(batch, &g, &x, &w, &dy, true));
        });
        let weights_only = time(&|| {
            std::hint::black_box(backward_values(batch, &g, &x, &w, &dy, false));
        });
        let flops = 2.0 * (batch * co * g.positions() * g.patch_len()) as f64;
        total += forward + backward;
        flops_total += 3.0 * flops;
        println!(
            "  {ci:>3} -> {co:<3} stride {stride}, {side:>3} px in, {:>9}: forward {:6.1} ms {:5.0} GFLOP/s, backward {:6.1} ms {:5.0} GFLOP/s (weights {:5.1} ms {:4.0}, input {:5.1} ms {:4.0})",
            format!("{:?}", computation(&g)).to_lowercase(),
            forward * 1e3,
            flops / forward / 1e9,
            backward * 1e3,
            2.0 * flops / backward / 1e9,
            weights_only * 1e3,
            flops / weights_only / 1e9,
            (backward - weights_only) * 1e3,
            flops / (backward - weights_only) / 1e9
        );
    }
    println!(
        "  each layer once: {:.1} ms, {:.0} GFLOP/s",
        total * 1e3,
        flops_total / total / 1e9
    );
}
