//! Every stream label of the project, in one place: a random draw is
//! seeded `derive_seed(seed, LABEL)` (or a path of labels), so each stage
//! and trainer draws from its own stream of the recipe's or config's seed,
//! and two draws never share one by accident (a test checks that no two
//! labels are equal; the reconstruction and the autoencoder share
//! `EVALUATION` on purpose, by naming the same label). Each label is its
//! name's ASCII bytes; changing one changes every draw of that
//! stream, and so the bytes of what it makes.

/// Declares each stream label and [`ALL`], the list the test reads, from
/// one list, so that no label can be left out of the check.
macro_rules! streams {
    ($($(#[$doc:meta])* $name:ident = $value:expr;)*) => {
        $($(#[$doc])* pub const $name: u64 = $value;)*

        /// Every label, with its name.
        pub const ALL: &[(&str, u64)] = &[$((stringify!($name), $name)),*];
    };
}

streams! {
    // The dataset (lib/dataset, lib/objects).

    /// The split shuffle ("split").
    SPLIT = 0x73706c6974;
    /// The procedural objects' shapes ("objects").
    OBJECTS = 0x6f626a6563747300;
    /// The ground-truth point sampling ("gt").
    GROUND_TRUTH = 0x6774;
    /// The preview's object colours ("color").
    COLOR = 0x636f6c6f72;
    /// The read bench's draws ("rdbn").
    READ_BENCH = 0x7264626e;

    // The touch CNN (lib/touch-cnn).

    /// Ground-truth point draws of a touch ("gtpt").
    TOUCH_POINTS = 0x67747074;
    /// Chart point draws ("chrt").
    CHART = 0x63687274;

    // The reconstruction model (lib/recon).

    /// The training instances' action draws ("actn").
    ACTIONS = 0x6163746e;
    /// The loss's points on the prediction ("mesh").
    MESH = 0x6d657368;
    /// The loss's points of the ground truth ("grnd").
    TRUTH = 0x67726e64;
    /// The memorisation test's fixed actions ("fixd").
    FIXED_ACTIONS = 0x66697864;
    /// The test evaluation's random actions ("eval"), the reconstruction's
    /// and the autoencoder's: the autoencoder is tested on the same grasps.
    EVALUATION = 0x6576616c;
    /// The CDs that compare predictions of one object ("cdob").
    OBJECT_CHAMFER = 0x63646f62;
    /// The chart sphere's direct fit ("dfit").
    DIRECT_FIT = 0x64666974;

    // The autoencoder (lib/autoencoder).

    /// The input meshes' samplings ("aein").
    AUTOENCODER_INPUT = 0x6165696e;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_stream_has_its_own_label() {
        let mut labels: Vec<u64> = ALL.iter().map(|(_, l)| *l).collect();
        labels.sort();
        labels.dedup();
        assert_eq!(labels.len(), ALL.len(), "two streams share a label");
    }
}
