//! One interface for every policy: given the state of an episode, choose
//! the next action (never one already taken; 5 per episode).

pub use activetouch_config::protocol::{ACTIONS, BUDGET};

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

pub trait Policy {
    /// The policy's name in tables ("Random", "MFBA", …).
    fn name(&self) -> &str;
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
