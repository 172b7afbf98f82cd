//! A global code of all the touches: an optional change to the paper's
//! model (issue 40), not part of the method of appendix C.2.
//!
//! In the paper's graph a vision vertex hears the touches only through
//! messages (the slot centres' mean, for border vertices) and, with the
//! touch locality (`recon::locality`), the nearest touches: what the
//! touches say about the object as a whole (how long it is, how thin)
//! reaches a vertex only after the GCN has carried it there. With a code
//! width w > 0, a PointNet-style encoder (Qi et al. 2017; PCN's first
//! stage) reads every vertex of every filled slot, object frame, through
//! a shared MLP 3 → w → w with ReLUs, max-pools over them and maps the
//! pooled vector to the GCN's feature width; that vector is added to every
//! vertex's input features in every deformation, so the touches' extent is
//! known everywhere at once. An instance with no touch pools zeros (so its
//! code is the last layer's bias). The slots never move, so the code is
//! computed once per forward pass.

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};

use super::graph::SLOT_VERTICES;

/// The encoder's input scale: object-frame metres × 5, so the default
/// objects' vertices (within ±0.17 m) enter at about ±1.
const INPUT_SCALE: f32 = 5.0;

/// The touch code's encoder (see the module's doc).
#[derive(Module, Debug)]
pub struct TouchCode {
    point: Vec<Linear>,
    out: Linear,
}

impl TouchCode {
    /// An encoder of code width `width` for GCN features of `features`.
    pub fn new(width: usize, features: usize, device: &Device) -> TouchCode {
        TouchCode {
            point: [3, width, width]
                .windows(2)
                .map(|w| LinearConfig::new(w[0], w[1]).init(device))
                .collect(),
            out: LinearConfig::new(width, features).init(device),
        }
    }

    /// The code `[B, 1, features]` of the slots `[B, K·25, 3]` (object
    /// frame, metres), of which `filled[b][k]` hold a chart.
    pub fn forward(&self, slot_vertices: Tensor<3>, filled: &[Vec<bool>]) -> Tensor<3> {
        let device = slot_vertices.device();
        let [b, rows, _] = slot_vertices.dims();
        let mask: Vec<f32> = filled
            .iter()
            .flat_map(|slots| {
                slots
                    .iter()
                    .flat_map(|&f| std::iter::repeat_n(f32::from(u8::from(f)), SLOT_VERTICES))
            })
            .collect();
        assert_eq!(mask.len(), b * rows, "one filled flag per slot");
        let mask = Tensor::<3>::from_data(TensorData::new(mask, [b, rows, 1]), &device);
        let mut h = slot_vertices * INPUT_SCALE;
        for layer in &self.point {
            h = relu(activetouch_training::linear::linear(layer, h));
        }
        // (After the ReLU every value is ≥ 0, so an empty slot's zeros
        // never win the max over a filled one's.)
        let pooled = (h * mask).max_dim(1);
        self.out.forward(pooled)
    }

    /// [`forward`](Self::forward) broadcast over `n` vertices:
    /// `[B, n, features]`.
    pub fn per_vertex(
        &self,
        slot_vertices: Tensor<3>,
        filled: &[Vec<bool>],
        n: usize,
    ) -> Tensor<3> {
        self.forward(slot_vertices, filled).repeat_dim(1, n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The code reads the filled slots only: moving an empty slot's
    /// vertices leaves it as it was, moving a filled one changes it, and
    /// an instance with no touch gets the last layer's bias.
    #[test]
    fn the_code_reads_filled_slots_only() {
        let device = Device::flex();
        let code =
            activetouch_training::device::seeded(&device, 3, || TouchCode::new(8, 5, &device));
        let slots = 3;
        let points = |shift: [f32; 3]| -> Tensor<3> {
            let mut v = Vec::new();
            for k in 0..slots {
                for i in 0..SLOT_VERTICES {
                    let d = if k == 2 { shift } else { [0.0; 3] };
                    v.extend([
                        0.01 * i as f32 + d[0],
                        0.1 * k as f32 - 0.05 + d[1],
                        -0.02 * k as f32 + d[2],
                    ]);
                }
            }
            Tensor::from_data(TensorData::new(v, [1, slots * SLOT_VERTICES, 3]), &device)
        };
        let values = |t: Tensor<3>| t.into_data().try_to_vec::<f32>().unwrap();
        let some = vec![vec![true, true, false]];
        let base = values(code.forward(points([0.0; 3]), &some));
        assert_eq!(base.len(), 5);
        assert_eq!(
            base,
            values(code.forward(points([0.3, -0.2, 0.1]), &some)),
            "an empty slot moved the code"
        );
        let all = vec![vec![true; 3]];
        assert_ne!(
            values(code.forward(points([0.0; 3]), &all)),
            values(code.forward(points([0.3, -0.2, 0.1]), &all)),
            "a filled slot did not move the code"
        );
        let none = vec![vec![false; 3]];
        let bias = values(code.out.bias.as_ref().unwrap().val().unsqueeze::<3>());
        assert_eq!(values(code.forward(points([0.0; 3]), &none)), bias);
    }
}
