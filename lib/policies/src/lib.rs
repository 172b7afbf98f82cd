//! Active touch policies, all over shards and checkpoints (no simulator):
//! the common interface and every policy's identity (`policy`: `Policy`,
//! `PolicyKind`), the environment whose cost is the reconstructions
//! (`environment`), the baselines of assets/paper.md §8 (`baselines`:
//! Random, Even, Oracle, MFBA, LEBA, NN), DDQN over latents and meshes
//! (`ddqn`), the supervised policy (`supervised`), playing a split
//! (`evaluate`), and fitting any of them into a run folder, with grid search
//! (`fit`).

pub mod baselines;
pub mod ddqn;
pub mod environment;
pub mod evaluate;
pub mod fit;
pub mod policy;
pub mod supervised;
#[cfg(test)]
mod toys;
