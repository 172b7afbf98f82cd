//! The learned policies' grid search: one run per combination of a [grid]
//! table's values, the best by its validation score.

use crate::ddqn::DdqnConfig;
use crate::environment::RewardNormalisation;
use crate::fit::{PolicyJob, PolicyKind, PolicyReport, train_policy};
use crate::supervised::SupervisedConfig;
use activetouch_config::limits::{MAX_LAYERS, MAX_MEMORY, MAX_WIDTH};
use activetouch_training::run::run_grid;
use anyhow::{Context, Result, bail};
use itertools::iproduct;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::PathBuf;

/// The DDQN grid of the appendix (C.4): ε decay × discount × hidden ×
/// memory × reward normalisation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct DdqnGrid {
    /// ε decays tried (appendix: {0.999993, 0.999996}).
    pub epsilon_decay: Vec<f64>,
    /// Discounts tried (appendix: {0.9, 0.99}).
    pub discount: Vec<f64>,
    /// Hidden widths H tried (appendix: {35, 75, 100, 200}; DDQN_m {100, 200}).
    pub hidden: Vec<usize>,
    /// DDQN_l's hidden layers L (appendix C.4: {2, 3}); DDQN_m's network
    /// does not read it (a DDQN_m config that sets it is refused).
    pub layers: Vec<usize>,
    /// Replay memory sizes tried (appendix: {100k, 300k} transitions).
    pub memory: Vec<usize>,
    /// Reward normalisations tried.
    pub reward: Vec<RewardNormalisation>,
}

impl Default for DdqnGrid {
    fn default() -> Self {
        DdqnGrid {
            epsilon_decay: vec![0.999993, 0.999996],
            discount: vec![0.9, 0.99],
            hidden: vec![35, 75, 100, 200],
            layers: vec![2, 3],
            memory: vec![100_000, 300_000],
            reward: vec![RewardNormalisation::Initial, RewardNormalisation::Current],
        }
    }
}

impl activetouch_config::Validate for DdqnGrid {
    fn validate(&self, c: &mut activetouch_config::Checks) {
        c.each_positive_fraction("epsilon_decay", &self.epsilon_decay);
        c.each_within("discount", &self.discount, 0.0, 1.0);
        c.each_between("hidden", &self.hidden, 1, MAX_WIDTH);
        c.each_between("layers", &self.layers, 1, MAX_LAYERS);
        c.each_between("memory", &self.memory, 1, MAX_MEMORY);
        c.non_empty("reward", &self.reward);
    }
}

impl DdqnGrid {
    /// Every combination of the values (the last table's varying
    /// fastest), each in a copy of `base`.
    pub fn combinations(&self, base: &DdqnConfig) -> Vec<DdqnConfig> {
        let g = self;
        iproduct!(
            &g.epsilon_decay,
            &g.discount,
            &g.hidden,
            &g.layers,
            &g.memory,
            &g.reward
        )
        .map(
            |(&epsilon_decay, &discount, &hidden, &layers, &memory, &reward)| DdqnConfig {
                epsilon_decay,
                discount,
                hidden,
                layers,
                memory,
                reward,
                ..base.clone()
            },
        )
        .collect()
    }
}

/// The supervised grid of the appendix (C.5): layers × hidden × learning
/// rate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisedGrid {
    /// Hidden layers L tried (appendix: {2, 3, 4}).
    pub layers: Vec<usize>,
    /// Hidden widths H tried (appendix: {50, 100, 200}).
    pub hidden: Vec<usize>,
    /// Learning rates tried (appendix: {1e-3, 3e-4}).
    pub learning_rate: Vec<f64>,
}

impl Default for SupervisedGrid {
    fn default() -> Self {
        SupervisedGrid {
            layers: vec![2, 3, 4],
            hidden: vec![50, 100, 200],
            learning_rate: vec![1e-3, 3e-4],
        }
    }
}

impl activetouch_config::Validate for SupervisedGrid {
    fn validate(&self, c: &mut activetouch_config::Checks) {
        c.each_between("layers", &self.layers, 1, MAX_LAYERS);
        c.each_between("hidden", &self.hidden, 1, MAX_WIDTH);
        c.each_positive_fraction("learning_rate", &self.learning_rate);
    }
}

impl SupervisedGrid {
    /// Every combination of the values (the last table's varying
    /// fastest), each in a copy of `base`.
    pub fn combinations(&self, base: &SupervisedConfig) -> Vec<SupervisedConfig> {
        iproduct!(&self.layers, &self.hidden, &self.learning_rate)
            .map(|(&layers, &hidden, &learning_rate)| SupervisedConfig {
                layers,
                hidden,
                learning_rate,
                ..base.clone()
            })
            .collect()
    }
}

/// A learned policy's grid search: one run per combination under
/// `job.out` (each played on the validation split), the best by the
/// validation CD after 5 actions as % of the initial; `grid.tsv` and the
/// `best` link as the other trainers. Returns the best run's report (its
/// test row was measured like every run's; the choice saw only the
/// validation split).
pub fn train_policy_grid(
    job: &PolicyJob,
    ddqn_grid: &DdqnGrid,
    supervised_grid: &SupervisedGrid,
    progress: &dyn Fn(&str),
) -> Result<(PathBuf, PolicyReport)> {
    let ddqn_jobs = |grid: &DdqnGrid| -> Vec<PolicyJob> {
        grid.combinations(&job.ddqn)
            .into_iter()
            .map(|ddqn| PolicyJob {
                ddqn,
                ..job.clone()
            })
            .collect()
    };
    let jobs: Vec<PolicyJob> = match job.policy {
        // DDQN_m does not read `layers`: one value, not duplicate runs.
        PolicyKind::DdqnM => ddqn_jobs(&DdqnGrid {
            layers: vec![job.ddqn.layers],
            ..ddqn_grid.clone()
        }),
        PolicyKind::DdqnL => ddqn_jobs(ddqn_grid),
        PolicyKind::Supervised => supervised_grid
            .combinations(&job.supervised)
            .into_iter()
            .map(|supervised| PolicyJob {
                supervised,
                ..job.clone()
            })
            .collect(),
        other => bail!(
            "--grid is for the learned policies ({}), not {}",
            PolicyKind::learned_names(),
            other.name()
        ),
    };
    let name = |j: &PolicyJob| match j.policy {
        PolicyKind::Supervised => format!(
            "l{}_h{}_lr{:e}",
            j.supervised.layers, j.supervised.hidden, j.supervised.learning_rate
        ),
        _ => format!(
            "eps{}_g{}_h{}_l{}_m{}_{:?}",
            j.ddqn.epsilon_decay,
            j.ddqn.discount,
            j.ddqn.hidden,
            j.ddqn.layers,
            j.ddqn.memory,
            j.ddqn.reward
        )
        .to_lowercase(),
    };
    // Every combination is checked before the first run starts.
    for j in &jobs {
        j.check().with_context(|| format!("grid run {}", name(j)))?;
    }
    let mut reports = HashMap::new();
    let (best, _) = run_grid(
        &job.out,
        &jobs,
        name,
        |j, dir| {
            let run = PolicyJob {
                out: dir.to_path_buf(),
                validate: true,
                ..j.clone()
            };
            let report = train_policy(&run, progress)?;
            let criterion = report
                .validation
                .as_ref()
                .map(|v| v.percent_of_initial[crate::policy::BUDGET])
                .unwrap_or(f64::NAN);
            reports.insert(dir.to_path_buf(), report);
            Ok(criterion)
        },
        progress,
    )?;
    let report = reports.remove(&best).expect("the best run was trained");
    Ok((best, report))
}
