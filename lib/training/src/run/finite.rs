//! Training that diverges stops: the first non-finite loss or weight is an
//! error naming where it happened and what to change, before anything of
//! it is written (metrics, weights, checkpoints), so the run folder keeps
//! its last good checkpoint and best weights.

use anyhow::Result;
use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::Tensor;

/// Where in a training a value was seen, for the error.
#[derive(Debug, Clone, Copy)]
pub struct TrainingPoint<'a> {
    /// What trains ("touch CNN", "DDQN_l").
    pub what: &'a str,
    /// The epoch (or episode, or network) and the step within it, 0-based.
    pub epoch: u64,
    pub step: u64,
    /// The word for an epoch in this trainer ("epoch", "episode").
    pub unit: &'a str,
    pub learning_rate: f64,
}

impl TrainingPoint<'_> {
    fn diverged(&self, value: &str) -> anyhow::Error {
        anyhow::anyhow!(
            "the {} diverged at {} {}, step {}: {value} (learning rate {:e}): lower the \
             learning rate; nothing of this {} was written (the run keeps its last good \
             checkpoint and best weights)",
            self.what,
            self.unit,
            self.epoch,
            self.step,
            self.learning_rate,
            self.unit
        )
    }

    /// An error if the training loss `value` is not finite.
    pub fn check_loss(&self, value: f64) -> Result<()> {
        if value.is_finite() {
            return Ok(());
        }
        Err(self.diverged(&format!("the training loss is {value}")))
    }

    /// An error if the validation loss `value` is not finite.
    pub fn check_validation(&self, value: f64) -> Result<()> {
        if value.is_finite() {
            return Ok(());
        }
        Err(self.diverged(&format!("the validation loss is {value}")))
    }

    /// An error if any weight of `module` is not finite.
    pub fn check_weights<M: Module>(&self, module: &M) -> Result<()> {
        let (bad, total) = non_finite_weights(module);
        if bad == 0 {
            return Ok(());
        }
        Err(self.diverged(&format!("{bad} of its {total} weights are not finite")))
    }
}

/// The weights of `module` that are NaN or infinite, and all its weights.
pub fn non_finite_weights<M: Module>(module: &M) -> (usize, usize) {
    struct Count {
        bad: usize,
        total: usize,
    }
    impl ModuleVisitor for Count {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let values: Vec<f32> = param
                .val()
                .into_data()
                .convert::<f32>()
                .try_to_vec::<f32>()
                .expect("f32 after convert");
            self.total += values.len();
            self.bad += values.iter().filter(|v| !v.is_finite()).count();
        }
    }
    let mut count = Count { bad: 0, total: 0 };
    module.visit(&mut count);
    (count.bad, count.total)
}
