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

#[derive(Module, Debug)]
struct TwoWeights {
    a: Param<Tensor<1>>,
    b: Param<Tensor<2>>,
}

/// The parameters and both moments after `steps` steps of `optimizer` on
/// gradients that change from step to step (the moments through a saved
/// and reloaded optimizer record halfway).
fn run(mut optimizer: burn::optim::ModuleOptimizer, steps: usize) -> Vec<Vec<f32>> {
    let device = Device::flex().autodiff();
    let values = |n: usize, seed: u32| -> Vec<f32> {
        (0..n)
            .map(|i| {
                (((i as u32).wrapping_mul(2654435761) ^ seed).wrapping_mul(40503) % 2001) as f32
                    / 1000.0
                    - 1.0
            })
            .collect()
    };
    let mut model = TwoWeights {
        a: Param::from_tensor(Tensor::<1>::from_data(
            TensorData::new(values(70_000, 1), [70_000]),
            &device,
        )),
        b: Param::from_tensor(Tensor::<2>::from_data(
            TensorData::new(values(300, 2), [20, 15]),
            &device,
        )),
    };
    for step in 0..steps {
        let ga = Tensor::<1>::from_data(
            TensorData::new(values(70_000, 10 + step as u32), [70_000]),
            &device,
        );
        let gb = Tensor::<2>::from_data(
            TensorData::new(values(300, 20 + step as u32), [20, 15]),
            &device,
        );
        let loss = (model.a.val() * ga.mul_scalar(1e-4)).sum()
            + (model.b.val().powf_scalar(2.0) * gb).sum();
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optimizer.step(1e-3, model, grads);
        if step == steps / 2 {
            let bytes = optimizer.into_bytes().unwrap();
            optimizer = optimizer.from_bytes(bytes).unwrap();
        }
    }
    let f = |t: Tensor<1>| t.into_data().try_to_vec::<f32>().unwrap();
    vec![f(model.a.val()), f(model.b.val().reshape([300]))]
}

/// The fused Adam of CPU training takes burn's Adam's steps digit for
/// digit, and its state saves and loads as burn's.
#[test]
fn fused_adam_takes_burns_steps_digit_for_digit() {
    let burn = burn::optim::AdamConfig::new().with_epsilon(1e-8).init();
    let ours = adam(ADAM_EPSILON);
    let before = activetouch_training::adam::fused_steps();
    let in_place = activetouch_training::adam::in_place_updates();
    let (a, b) = (run(burn, 6), run(ours, 6));
    // Steps 2 to 6 of both parameters (a first step is burn's), most of
    // their moments and parameters overwritten in place.
    assert!(activetouch_training::adam::fused_steps() - before >= 10);
    assert!(activetouch_training::adam::in_place_updates() - in_place >= 10);
    for (x, y) in a.iter().zip(&b) {
        assert!(x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits()));
    }
    // The weights moved.
    assert!(
        a[0].iter()
            .zip(run(adam(ADAM_EPSILON), 0)[0].iter())
            .any(|(p, q)| p != q)
    );
}
