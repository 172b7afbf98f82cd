//! The baselines of assets/paper.md §8: Random, Even, the greedy Oracle, MFBA, LEBA
//! and NN. The data-driven ones are fitted on training objects through a
//! [`ChamferSource`] (the environment, or a table in tests).

use std::collections::HashMap;

use activetouch_geometry::rng::{Rng, derive_seed_path, rng};
use anyhow::Result;
use rand::RngExt;

use crate::environment::ChamferSource;
use crate::policy::{ACTIONS, BUDGET, Policy, PolicyKind, State, first_unused};

/// Uniform among the unused actions; draws seeded by (seed, object).
pub struct RandomPolicy {
    seed: u64,
    rng: Rng,
}

impl RandomPolicy {
    pub fn new(seed: u64) -> Self {
        RandomPolicy {
            seed,
            rng: rng(seed),
        }
    }
}

impl Policy for RandomPolicy {
    fn kind(&self) -> PolicyKind {
        PolicyKind::Random
    }
    fn start(&mut self, object: u64) {
        self.rng = rng(derive_seed_path(self.seed, &[0x726e64, object]));
    }
    fn choose(&mut self, state: &State) -> usize {
        let unused = state.unused();
        unused[self.rng.random_range(0..unused.len())]
    }
}

/// Even: the actions (10k + r) mod 50 for k = 0..4, r uniform in [0, 50)
/// per episode.
pub struct EvenPolicy {
    seed: u64,
    offset: usize,
}

impl EvenPolicy {
    pub fn new(seed: u64) -> Self {
        EvenPolicy { seed, offset: 0 }
    }

    /// The episode's sequence for offset r.
    pub fn sequence(r: usize) -> Vec<usize> {
        (0..BUDGET).map(|k| (10 * k + r) % ACTIONS).collect()
    }
}

impl Policy for EvenPolicy {
    fn kind(&self) -> PolicyKind {
        PolicyKind::Even
    }
    fn start(&mut self, object: u64) {
        self.offset =
            rng(derive_seed_path(self.seed, &[0x6576656e, object])).random_range(0..ACTIONS);
    }
    fn choose(&mut self, state: &State) -> usize {
        first_unused(&Self::sequence(self.offset), state)
    }
}

/// The greedy oracle: at each step every unused action is tried and the
/// one with the lowest CD taken (ties: the lower action).
pub struct OraclePolicy<'a> {
    pub source: &'a mut dyn ChamferSource,
}

/// The unused action with the lowest CD after it.
pub fn greedy_step(
    source: &mut dyn ChamferSource,
    object: u64,
    taken: &[usize],
) -> Result<(usize, Vec<(usize, f64)>)> {
    let state = State {
        object,
        actions: taken.to_vec(),
        ..Default::default()
    };
    let unused = state.unused();
    let sets: Vec<Vec<usize>> = unused
        .iter()
        .map(|&a| taken.iter().copied().chain([a]).collect())
        .collect();
    let cds = source.chamfers(object, &sets)?;
    let scored: Vec<(usize, f64)> = unused.into_iter().zip(cds).collect();
    let best = scored
        .iter()
        .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))
        .expect("an unused action")
        .0;
    Ok((best, scored))
}

impl Policy for OraclePolicy<'_> {
    fn kind(&self) -> PolicyKind {
        PolicyKind::Oracle
    }
    fn choose(&mut self, state: &State) -> usize {
        greedy_step(self.source, state.object, &state.actions)
            .expect("the oracle's reconstructions")
            .0
    }
}

/// A fixed sequence for every object (MFBA, LEBA).
pub struct FixedSequence {
    /// MFBA or LEBA.
    pub kind: PolicyKind,
    pub sequence: Vec<usize>,
}

impl Policy for FixedSequence {
    fn kind(&self) -> PolicyKind {
        self.kind
    }
    fn choose(&mut self, state: &State) -> usize {
        first_unused(&self.sequence, state)
    }
}

/// MFBA: for t = 1..5, replay the fixed prefix on the training objects, run
/// one greedy step on each, and append the most frequent best action (ties:
/// the lower action).
pub fn fit_mfba(source: &mut dyn ChamferSource, objects: &[u64]) -> Result<FixedSequence> {
    let mut sequence = Vec::with_capacity(BUDGET);
    for _ in 0..BUDGET {
        let mut counts = [0usize; ACTIONS];
        for &o in objects {
            counts[greedy_step(source, o, &sequence)?.0] += 1;
        }
        // The most frequent: the lowest cost is the highest count.
        sequence.push(crate::policy::least_cost_unused(&sequence, |a| {
            -(counts[a] as f64)
        }));
    }
    Ok(FixedSequence {
        kind: PolicyKind::Mfba,
        sequence,
    })
}
/// LEBA: the same loop, appending the action with the lowest mean
/// CD_t / CD_0 over the training objects (ties: the lower action).
pub fn fit_leba(source: &mut dyn ChamferSource, objects: &[u64]) -> Result<FixedSequence> {
    let mut sequence: Vec<usize> = Vec::with_capacity(BUDGET);
    let initial: Vec<f64> = objects
        .iter()
        .map(|&o| source.chamfer(o, &[]))
        .collect::<Result<_>>()?;
    for _ in 0..BUDGET {
        let mut sums = [0.0f64; ACTIONS];
        for (&o, &cd0) in objects.iter().zip(&initial) {
            let (_, scored) = greedy_step(source, o, &sequence)?;
            for (a, cd) in scored {
                sums[a] += cd / cd0;
            }
        }
        sequence.push(crate::policy::least_cost_unused(&sequence, |a| sums[a]));
    }
    Ok(FixedSequence {
        kind: PolicyKind::Leba,
        sequence,
    })
}

/// NN: per step t, stored (latent of the current prediction, greedy-best
/// action) pairs of training objects; at a test step, the stored latents
/// nearest to the state's latent in order, and the first of their actions
/// not yet performed.
pub struct NearestNeighbourPolicy {
    /// `memory[t]`: the pairs of step t.
    pub memory: Vec<Vec<(Vec<f32>, usize)>>,
}

impl NearestNeighbourPolicy {
    /// Fits from training objects: `greedy[o]` the object's greedy
    /// sequence (the oracle stage's), `latent(o, prefix)` the autoencoder
    /// latent of its prediction after `prefix`.
    pub fn fit(
        greedy: &HashMap<u64, Vec<usize>>,
        mut latent: impl FnMut(u64, &[usize]) -> Result<Vec<f32>>,
    ) -> Result<Self> {
        let mut memory = vec![Vec::new(); BUDGET];
        let mut objects: Vec<&u64> = greedy.keys().collect();
        objects.sort();
        for &o in objects {
            let seq = &greedy[&o];
            for (t, step) in memory.iter_mut().enumerate().take(seq.len().min(BUDGET)) {
                step.push((latent(o, &seq[..t])?, seq[t]));
            }
        }
        Ok(NearestNeighbourPolicy { memory })
    }
}

impl Policy for NearestNeighbourPolicy {
    fn kind(&self) -> PolicyKind {
        PolicyKind::Nn
    }
    fn choose(&mut self, state: &State) -> usize {
        let t = state.actions.len().min(BUDGET - 1);
        let Some(query) = &state.latent else {
            return state.unused()[0];
        };
        let mut order: Vec<(f32, usize)> = self.memory[t]
            .iter()
            .map(|(l, a)| {
                (
                    l.iter()
                        .zip(query)
                        .map(|(x, y)| (x - y) * (x - y))
                        .sum::<f32>(),
                    *a,
                )
            })
            .collect();
        order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let preferred: Vec<usize> = order.into_iter().map(|(_, a)| a).collect();
        first_unused(&preferred, state)
    }
}

/// The oracle stage's greedy sequences, replayed (the Oracle row of the
/// tables, without reconstructions).
pub struct StoredGreedy {
    pub sequences: HashMap<u64, Vec<usize>>,
}

impl Policy for StoredGreedy {
    fn kind(&self) -> PolicyKind {
        PolicyKind::Oracle
    }
    fn choose(&mut self, state: &State) -> usize {
        let seq = self
            .sequences
            .get(&state.object)
            .map(Vec::as_slice)
            .unwrap_or(&[]);
        first_unused(seq, state)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::environment::{TableSource, play};

    /// CD(object, set) = 1 − Σ gains of the set's actions, gains per object:
    /// object 0 gains 0.3 from action 7, 0.2 from 3, 0.1 from 9;
    /// object 1: 0.25 from 3, 0.2 from 7, 0.05 from 11; others 0.01·[a < 20]
    /// (so deeper steps prefer low actions).
    struct Additive;

    fn gain(object: u64, a: usize) -> f64 {
        match (object, a) {
            (0, 7) => 0.3,
            (0, 3) => 0.2,
            (0, 9) => 0.1,
            (1, 3) => 0.25,
            (1, 7) => 0.2,
            (1, 11) => 0.05,
            (_, a) if a < 20 => 0.01,
            _ => 0.0,
        }
    }

    impl ChamferSource for Additive {
        fn chamfer(&mut self, object: u64, actions: &[usize]) -> Result<f64> {
            Ok(1.0 - actions.iter().map(|&a| gain(object, a)).sum::<f64>())
        }
    }

    #[test]
    fn no_policy_repeats_an_action_or_exceeds_five() {
        let mut source = Additive;
        let mut policies: Vec<Box<dyn Policy>> = vec![
            Box::new(RandomPolicy::new(1)),
            Box::new(EvenPolicy::new(2)),
            Box::new(FixedSequence {
                kind: PolicyKind::Mfba,
                sequence: vec![4, 4, 4],
            }),
            Box::new(StoredGreedy {
                sequences: HashMap::from([(0, vec![7, 7, 3])]),
            }),
            Box::new(NearestNeighbourPolicy {
                memory: vec![vec![(vec![0.0], 5)]; 5],
            }),
        ];
        for p in policies.iter_mut() {
            for object in 0..20 {
                let e = play(p.as_mut(), &mut source, object).unwrap();
                assert_eq!(e.actions.len(), 5);
                let mut s = e.actions.clone();
                s.sort();
                s.dedup();
                assert_eq!(s.len(), 5, "{}: {:?}", p.kind().label(), e.actions);
                assert_eq!(e.chamfer.len(), 6);
            }
        }
        let mut oracle = OraclePolicy {
            source: &mut Additive,
        };
        let mut source = Additive;
        let e = play(&mut oracle, &mut source, 0).unwrap();
        assert_eq!(e.actions, vec![7, 3, 9, 0, 1]);
    }

    #[test]
    fn even_follows_its_formula() {
        assert_eq!(EvenPolicy::sequence(0), vec![0, 10, 20, 30, 40]);
        assert_eq!(EvenPolicy::sequence(37), vec![37, 47, 7, 17, 27]);
        let mut p = EvenPolicy::new(5);
        let e = play(&mut p, &mut Additive, 3).unwrap();
        assert_eq!(e.actions, EvenPolicy::sequence(e.actions[0]));
    }

    /// By hand on objects {0, 1}: step 1 greedy bests are 7 (object 0) and
    /// 3 (object 1): a tie, MFBA takes 3; LEBA's mean ratios are
    /// 7: (0.7 + 0.8)/2 = 0.75, 3: (0.8 + 0.75)/2 = 0.775 → 7.
    /// MFBA step 2 after [3]: bests 7 and 7 → 7; step 3 after [3, 7]: 9 and
    /// 11 (tie) → 9; then the low actions 0, 1.
    /// LEBA after [7]: 3 (both objects gain most), then 9 (ratios 0.40 +
    /// 0.54 against 11's 0.49 + 0.50), then 11 (0.39 + 0.49 against 0's
    /// 0.39 + 0.53), then 0 (every low action ties).
    #[test]
    fn mfba_and_leba_reproduce_a_hand_fit() {
        let objects = [0u64, 1];
        assert_eq!(
            fit_mfba(&mut Additive, &objects).unwrap().sequence,
            vec![3, 7, 9, 0, 1]
        );
        assert_eq!(
            fit_leba(&mut Additive, &objects).unwrap().sequence,
            vec![7, 3, 9, 11, 0]
        );
    }

    #[test]
    fn nn_returns_the_stored_action_of_an_identical_latent() {
        let greedy = HashMap::from([(10u64, vec![4, 8, 15, 16, 23]), (11, vec![42, 8, 1, 2, 3])]);
        let latent = |o: u64, prefix: &[usize]| Ok(vec![o as f32, prefix.len() as f32]);
        let mut nn = NearestNeighbourPolicy::fit(&greedy, latent).unwrap();
        let state = State {
            object: 99,
            actions: vec![],
            latent: Some(vec![11.0, 0.0]),
            initial_latent: None,
        };
        assert_eq!(nn.choose(&state), 42);
        let state = State {
            object: 99,
            actions: vec![8],
            latent: Some(vec![10.0, 1.0]),
            initial_latent: None,
        };
        // Object 10's step-1 action is 8, already taken: the next nearest (11's: 8 too), then the lowest unused.
        assert_eq!(nn.choose(&state), 0);
        let mut table = TableSource {
            default: Some(1.0),
            ..Default::default()
        };
        let _ = play(&mut nn, &mut table, 5).unwrap();
    }
}
