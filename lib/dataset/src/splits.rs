//! The release's splits: object ids shuffled with the recipe's seed, cut in
//! the order reconstruction-train, autoencoder-train, policy-train,
//! validation, test.

use activetouch_geometry::rng::{derive_seed, rng, shuffle};

use crate::recipe::SplitSizes;

/// Split name of every object id `0..objects` (sizes must add up to it).
pub fn assign_splits(seed: u64, objects: u64, sizes: &SplitSizes) -> Vec<&'static str> {
    assert_eq!(
        sizes.total(),
        objects,
        "split sizes must add up to the objects"
    );
    let mut ids: Vec<u64> = (0..objects).collect();
    shuffle(
        &mut ids,
        &mut rng(derive_seed(seed, activetouch_geometry::rng::streams::SPLIT)),
    );
    let mut split = vec![""; objects as usize];
    let mut at = 0usize;
    for (name, size) in sizes.named() {
        for &id in &ids[at..at + size as usize] {
            split[id as usize] = name;
        }
        at += size as usize;
    }
    split
}

#[cfg(test)]
mod tests {
    use super::*;
    use activetouch_shards::shard_files::split_lists;

    #[test]
    fn splits_have_their_sizes_and_depend_on_the_seed() {
        let sizes = SplitSizes {
            reconstruction_train: 5,
            autoencoder_train: 3,
            policy_train: 3,
            validation: 2,
            test: 1,
        };
        let a = assign_splits(1, 14, &sizes);
        let lists = split_lists(&a, &[]);
        assert_eq!(lists["reconstruction_train"].len(), 5);
        assert_eq!(lists["test"].len(), 1);
        assert_eq!(lists.values().map(|v| v.len()).sum::<usize>(), 14);
        assert_eq!(a, assign_splits(1, 14, &sizes));
        assert_ne!(a, assign_splits(2, 14, &sizes));
        assert_eq!(
            split_lists(&a, &[0])
                .values()
                .map(|v| v.len())
                .sum::<usize>(),
            13
        );
    }
}
