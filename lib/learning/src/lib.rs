//! Learning on burn: one tensor API whatever the device (`device`), batches
//! read from shards on worker threads (`data`), the differentiable Chamfer
//! loss (`chamfer`), run folders with metrics, checkpoints and curves
//! (`run`, `plot`), and the models: the touch chart (`chart`) and the touch
//! CNN with its trainer (`touch_cnn`, `touch_train`).

pub mod autoencoder;
pub mod chamfer;
pub mod chart;
pub mod conv;
pub mod data;
pub mod device;
pub mod mlp;
pub mod plot;
pub mod recon;
pub mod run;

/// Helpers of the unit tests.
#[cfg(test)]
pub(crate) mod testing {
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
pub mod touch_cnn;
pub mod touch_train;

pub use burn;
