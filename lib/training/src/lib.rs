//! What every model's training shares, on burn: one tensor API whatever
//! the device (`device`), run folders with configs, metrics, checkpoints,
//! resumable state and a hyper-parameter grid (`run`), training curves
//! (`plot`), the fast convolution and matrix products of the CPU path
//! (`conv`), its batch norm + ReLU (`norm`), the MLP (`mlp`) and the
//! differentiable Chamfer loss
//! (`chamfer`). The models (`activetouch-touch-cnn`, `activetouch-recon`,
//! `activetouch-autoencoder`) stand on it.

pub mod adam;
pub mod chamfer;
pub mod conv;
pub mod device;
pub mod host;
pub mod linear;
pub mod mlp;
pub mod norm;
pub mod plot;
pub mod run;

/// Helpers of the model crates' unit tests.
pub mod testing {
    use burn::tensor::Tensor;

    /// `a` and `b` hold the same f32 values, every bit.
    pub fn assert_same_bits<const D: usize>(a: Tensor<D>, b: Tensor<D>) {
        let a: Vec<f32> = a.into_data().try_to_vec::<f32>().unwrap();
        let b: Vec<f32> = b.into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(a.len(), b.len());
        if let Some((i, (x, y))) = a
            .iter()
            .zip(&b)
            .enumerate()
            .find(|(_, (x, y))| x.to_bits() != y.to_bits())
        {
            let differ = a.iter().zip(&b).filter(|(x, y)| x.to_bits() != y.to_bits());
            panic!(
                "{} of {} values differ; the first, at {i}: {x:e} vs {y:e}",
                differ.count(),
                a.len()
            );
        }
    }
}

pub use burn;
