//! Active touch policies, all over shards and checkpoints (no simulator):
//! the common interface (`policy`), the environment whose cost is the
//! reconstructions (`environment`), and the baselines of assets/paper.md §8
//! (`baselines`).

pub mod baselines;
pub mod ddqn;
pub mod environment;
pub mod evaluate;
pub mod fit;
pub mod policy;
pub mod supervised;
#[cfg(test)]
mod toys;
