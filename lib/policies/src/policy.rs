//! One interface for every policy: given the state of an episode, choose
//! the next action (never one already taken; 5 per episode).

pub use activetouch_config::protocol::{ACTIONS, BUDGET};
use serde::{Deserialize, Serialize};

/// What a policy sees at a step.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct State {
    /// The episode's object (its id in the dataset).
    pub object: u64,
    /// Actions taken so far, in order.
    pub actions: Vec<usize>,
    /// Autoencoder latents of the current and of the initial prediction,
    /// where the policy needs them.
    pub latent: Option<Vec<f32>>,
    pub initial_latent: Option<Vec<f32>>,
}

impl State {
    pub fn new(object: u64) -> Self {
        State {
            object,
            ..Default::default()
        }
    }

    /// The k-hot mask of taken actions.
    pub fn taken_mask(&self) -> [bool; ACTIONS] {
        let mut m = [false; ACTIONS];
        for &a in &self.actions {
            m[a] = true;
        }
        m
    }

    /// The actions not yet taken, ascending.
    pub fn unused(&self) -> Vec<usize> {
        let m = self.taken_mask();
        (0..ACTIONS).filter(|&a| !m[a]).collect()
    }

    /// The unused action of least `cost` (ties: the lower action).
    pub fn least_cost_unused(&self, cost: impl Fn(usize) -> f64) -> usize {
        least_cost_unused(&self.actions, cost)
    }
}

/// The action not in `used` of least `cost` (`f64::total_cmp`; ties: the
/// lower action): what every greedy choice here picks.
pub fn least_cost_unused(used: &[usize], cost: impl Fn(usize) -> f64) -> usize {
    (0..ACTIONS)
        .filter(|a| !used.contains(a))
        .min_by(|&a, &b| cost(a).total_cmp(&cost(b)).then(a.cmp(&b)))
        .expect("an unused action")
}

/// Every policy of the paper's Table 2 (`train-policy --policy`, by its
/// command-line name; in reports and tables by its label).
#[derive(Serialize, Deserialize, clap::ValueEnum, schemars::JsonSchema)]
#[value(rename_all = "snake_case")]
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum PolicyKind {
    #[serde(rename = "Random")]
    Random,
    #[serde(rename = "Even")]
    Even,
    #[serde(rename = "Oracle")]
    Oracle,
    #[serde(rename = "MFBA")]
    Mfba,
    #[serde(rename = "LEBA")]
    Leba,
    #[serde(rename = "NN")]
    Nn,
    #[serde(rename = "DDQN_l")]
    DdqnL,
    #[serde(rename = "DDQN_m")]
    DdqnM,
    #[serde(rename = "Supervised")]
    Supervised,
}

impl PolicyKind {
    /// The policies in the paper's column order (Table 2).
    pub const TABLE_ORDER: [PolicyKind; 9] = [
        PolicyKind::Oracle,
        PolicyKind::Random,
        PolicyKind::Even,
        PolicyKind::Mfba,
        PolicyKind::Leba,
        PolicyKind::Nn,
        PolicyKind::DdqnM,
        PolicyKind::DdqnL,
        PolicyKind::Supervised,
    ];

    /// The command-line name (`random`, …, `ddqn_l`: clap's, as a test
    /// checks), which run folders are named by.
    pub fn name(self) -> &'static str {
        match self {
            PolicyKind::Random => "random",
            PolicyKind::Even => "even",
            PolicyKind::Oracle => "oracle",
            PolicyKind::Mfba => "mfba",
            PolicyKind::Leba => "leba",
            PolicyKind::Nn => "nn",
            PolicyKind::DdqnL => "ddqn_l",
            PolicyKind::DdqnM => "ddqn_m",
            PolicyKind::Supervised => "supervised",
        }
    }

    /// The paper's label, in tables, figures and reports ("Random",
    /// "MFBA", "DDQN_l", …: what it serialises as, as a test checks).
    pub fn label(self) -> &'static str {
        match self {
            PolicyKind::Random => "Random",
            PolicyKind::Even => "Even",
            PolicyKind::Oracle => "Oracle",
            PolicyKind::Mfba => "MFBA",
            PolicyKind::Leba => "LEBA",
            PolicyKind::Nn => "NN",
            PolicyKind::DdqnL => "DDQN_l",
            PolicyKind::DdqnM => "DDQN_m",
            PolicyKind::Supervised => "Supervised",
        }
    }
}

pub trait Policy {
    /// Which policy it is (its label names it in tables: "Random", "MFBA", …).
    fn kind(&self) -> PolicyKind;
    /// The next action: one of `state.unused()`.
    fn choose(&mut self, state: &State) -> usize;
    /// Called when an episode starts (policies with per-episode draws).
    fn start(&mut self, _object: u64) {}
}

/// The first action of `preferred` not yet taken, else the lowest unused.
pub fn first_unused(preferred: &[usize], state: &State) -> usize {
    let taken = state.taken_mask();
    preferred
        .iter()
        .copied()
        .find(|&a| a < ACTIONS && !taken[a])
        .unwrap_or_else(|| state.unused()[0])
}
