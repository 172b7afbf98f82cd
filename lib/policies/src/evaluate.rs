//! Playing a policy over a split: the mean CD after 0..=5 actions and the
//! paper's percentage of the initial CD (the mean of per-object ratios).

use activetouch_geometry::chamfer::{mean_percent_of_initial, percent_of_mean_initial};
use anyhow::Result;
use serde::{Deserialize, Serialize};

use crate::environment::{ChamferSource, Episode, LatentFn, play_with_latents};
use crate::policy::{BUDGET, Policy, PolicyKind};

/// A policy's results on a set of objects.
#[derive(Clone, Debug, Serialize, Deserialize, schemars::JsonSchema)]
pub struct PolicyResult {
    /// The policy played.
    pub policy: PolicyKind,
    /// Objects played.
    pub objects: usize,
    /// Mean CD (m²) after 0..=5 actions.
    pub chamfer: Vec<f64>,
    /// The paper's measure: the mean over objects of each object's CD after
    /// 0..=5 actions as % of its own initial CD.
    pub percent_of_initial: Vec<f64>,
    /// The mean CDs' ratio, 100·`chamfer[k]`/`chamfer[0]` (not the paper's
    /// measure; kept beside it).
    #[serde(default)]
    pub percent_of_mean_initial: Vec<f64>,
    /// How often each action was taken (Figure 3's data).
    pub action_counts: Vec<u64>,
}

/// Plays `policy` on every object of `objects`.
pub fn evaluate_policy(
    policy: &mut dyn Policy,
    source: &mut dyn ChamferSource,
    objects: &[u64],
    mut latent: Option<&mut LatentFn>,
) -> Result<(PolicyResult, Vec<Episode>)> {
    let mut sums = [0.0f64; BUDGET + 1];
    let mut counts = vec![0u64; crate::policy::ACTIONS];
    let mut episodes = Vec::with_capacity(objects.len());
    for &o in objects {
        let e = play_with_latents(policy, source, o, latent.as_deref_mut())?;
        for (s, c) in sums.iter_mut().zip(&e.chamfer) {
            *s += c;
        }
        for &a in &e.actions {
            counts[a] += 1;
        }
        episodes.push(e);
    }
    let n = objects.len().max(1) as f64;
    let chamfer: Vec<f64> = sums.iter().map(|s| s / n).collect();
    let curves: Vec<Vec<f64>> = episodes.iter().map(|e| e.chamfer.clone()).collect();
    Ok((
        PolicyResult {
            policy: policy.kind(),
            objects: objects.len(),
            chamfer,
            percent_of_initial: mean_percent_of_initial(&curves),
            percent_of_mean_initial: percent_of_mean_initial(&curves),
            action_counts: counts,
        },
        episodes,
    ))
}
