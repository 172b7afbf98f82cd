//! Every stream label of the project, in one place: a random draw is
//! seeded `derive_seed(seed, LABEL)` (or a path of labels), so each stage
//! and trainer draws from its own stream of the recipe's or config's seed,
//! and two draws never share one by accident (a test checks that the labels
//! differ, but for the one stream two trainers share on purpose). Each label
//! is its name's ASCII bytes; changing one changes every draw of that
//! stream, and so the bytes of what it makes.

// The dataset (lib/dataset, lib/objects).

/// The split shuffle ("split").
pub const SPLIT: u64 = 0x73706c6974;
/// The procedural objects' shapes ("objects").
pub const OBJECTS: u64 = 0x6f626a6563747300;
/// The ground-truth point sampling ("gt").
pub const GROUND_TRUTH: u64 = 0x6774;
/// The preview's object colours ("color").
pub const COLOR: u64 = 0x636f6c6f72;
/// The read bench's draws ("rdbn").
pub const READ_BENCH: u64 = 0x7264626e;

// The touch CNN (lib/touch-cnn).

/// Ground-truth point draws of a touch ("gtpt").
pub const TOUCH_POINTS: u64 = 0x67747074;
/// Chart point draws ("chrt").
pub const CHART: u64 = 0x63687274;

// The reconstruction model (lib/recon).

/// The training instances' action draws ("actn").
pub const ACTIONS: u64 = 0x6163746e;
/// The loss's points on the prediction ("mesh").
pub const MESH: u64 = 0x6d657368;
/// The loss's points of the ground truth ("grnd").
pub const TRUTH: u64 = 0x67726e64;
/// The memorisation test's fixed actions ("fixd").
pub const FIXED_ACTIONS: u64 = 0x66697864;
/// The test evaluation's random actions ("eval"), the reconstruction's
/// and the autoencoder's: the autoencoder is tested on the same grasps.
pub const EVALUATION: u64 = 0x6576616c;
/// The CDs that compare predictions of one object ("cdob").
pub const OBJECT_CHAMFER: u64 = 0x63646f62;
/// The chart sphere's direct fit ("dfit").
pub const DIRECT_FIT: u64 = 0x64666974;

// The autoencoder (lib/autoencoder).

/// The input meshes' samplings ("aein").
pub const AUTOENCODER_INPUT: u64 = 0x6165696e;

/// Every label above, with its name.
pub const ALL: [(&str, u64); 15] = [
    ("SPLIT", SPLIT),
    ("OBJECTS", OBJECTS),
    ("GROUND_TRUTH", GROUND_TRUTH),
    ("COLOR", COLOR),
    ("READ_BENCH", READ_BENCH),
    ("TOUCH_POINTS", TOUCH_POINTS),
    ("CHART", CHART),
    ("ACTIONS", ACTIONS),
    ("MESH", MESH),
    ("TRUTH", TRUTH),
    ("FIXED_ACTIONS", FIXED_ACTIONS),
    ("EVALUATION", EVALUATION),
    ("OBJECT_CHAMFER", OBJECT_CHAMFER),
    ("DIRECT_FIT", DIRECT_FIT),
    ("AUTOENCODER_INPUT", AUTOENCODER_INPUT),
];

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
