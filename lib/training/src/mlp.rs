//! Stacks of fully connected layers with ReLU between them (none after the
//! last), as most of the appendix's networks use.

use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};

/// Linear layers of the given widths, input first.
pub fn mlp(widths: &[usize], device: &Device) -> Vec<Linear> {
    widths
        .windows(2)
        .map(|w| LinearConfig::new(w[0], w[1]).init(device))
        .collect()
}

/// `x` through `layers`, ReLU between them.
pub fn forward_mlp<const D: usize>(layers: &[Linear], x: Tensor<D>) -> Tensor<D> {
    let mut h = x;
    for (i, layer) in layers.iter().enumerate() {
        h = crate::linear::linear(layer, h);
        if i + 1 < layers.len() {
            h = relu(h);
        }
    }
    h
}
