//! The trainers' one Adam (`run::adam`) against Adam computed by hand:
//! m ← β₁m + (1−β₁)g, v ← β₂v + (1−β₂)g², w ← w − lr·m̂/(√v̂ + ε) with
//! m̂ = m/(1−β₁ᵗ), v̂ = v/(1−β₂ᵗ), β = (0.9, 0.999), on a loss whose
//! gradient is known (L = Σ gᵢ wᵢ: ∂L/∂wᵢ = gᵢ). The gradients are of the
//! size of our m² losses', where ε decides the step.

use activetouch_training::run::{ADAM_EPSILON, adam};
use burn::module::{Module, Param};
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor, TensorData};

#[derive(Module, Debug)]
struct Weights {
    w: Param<Tensor<1>>,
}

fn by_hand(w0: &[f64], g: &[f64], lr: f64, eps: f64, steps: i32) -> Vec<f64> {
    let (b1, b2) = (0.9f64, 0.999f64);
    let mut w = w0.to_vec();
    let (mut m, mut v) = (vec![0.0; w.len()], vec![0.0; w.len()]);
    for t in 1..=steps {
        for i in 0..w.len() {
            m[i] = b1 * m[i] + (1.0 - b1) * g[i];
            v[i] = b2 * v[i] + (1.0 - b2) * g[i] * g[i];
            let (mh, vh) = (m[i] / (1.0 - b1.powi(t)), v[i] / (1.0 - b2.powi(t)));
            w[i] -= lr * mh / (vh.sqrt() + eps);
        }
    }
    w
}

fn by_optimizer(w0: &[f64], g: &[f64], lr: f64, eps: f64, steps: i32) -> Vec<f64> {
    let device = Device::flex().autodiff();
    let f = |v: &[f64]| {
        Tensor::<1>::from_data(
            TensorData::new(v.iter().map(|&x| x as f32).collect::<Vec<_>>(), [v.len()]),
            &device,
        )
    };
    let mut model = Weights {
        w: Param::from_tensor(f(w0)),
    };
    let grad = f(g);
    let mut optimizer = adam(eps);
    for _ in 0..steps {
        let loss = (model.w.val() * grad.clone()).sum();
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optimizer.step(lr, model, grads);
    }
    model
        .w
        .val()
        .into_data()
        .try_to_vec::<f32>()
        .unwrap()
        .into_iter()
        .map(f64::from)
        .collect()
}

#[test]
fn one_and_three_adam_steps_equal_the_hand_computation() {
    // (f32 weights: steps are compared to within 1e-3 of theirs plus the
    // 1.2e-7 spacing of f32 near 1.)
    let w0 = [0.5, -0.25, 0.125, 1.0];
    let g = [1e-6, -3e-5, 2e-4, 4e-8];
    let lr = 1e-3;
    for eps in [ADAM_EPSILON, 1e-5] {
        for steps in [1, 3] {
            let expected = by_hand(&w0, &g, lr, eps, steps);
            let got = by_optimizer(&w0, &g, lr, eps, steps);
            for i in 0..w0.len() {
                let (step_e, step_g) = (w0[i] - expected[i], w0[i] - got[i]);
                assert!(
                    (step_e - step_g).abs() <= 1e-3 * step_e.abs() + 2.5e-7,
                    "ε {eps}, {steps} steps, weight {i}: step {step_g} vs {step_e} by hand"
                );
            }
        }
    }
    // At ε = 1e-8 a 1e-6 gradient moves its weight by almost lr per step;
    // at burn's default 1e-5 by a tenth of it.
    let small = |eps| w0[0] - by_hand(&w0, &g, lr, eps, 1)[0];
    assert!(small(ADAM_EPSILON) > 0.98 * lr && small(1e-5) < 0.1 * lr);
}
