//! The paper's fixed protocol, which no config changes (assets/paper.md §1,
//! §2): the action space, the episode budget and the hand's four touch
//! sensors. Every crate that counts actions or names fingers takes them
//! from here.

/// Actions per object: the points of Deserno's placement on the sphere
/// around it (`activetouch_geometry::actions`), each a grasp.
pub const ACTIONS: usize = 50;

/// Actions per episode (the paper's five grasps or pokes); also the most
/// actions a reconstruction instance takes.
pub const BUDGET: usize = 5;

/// How many fingers the hand has, each with a touch sensor at its tip.
pub const FINGER_COUNT: usize = 4;

/// The fingers, in sensor order.
pub const FINGERS: [&str; FINGER_COUNT] = ["index", "middle", "ring", "thumb"];

/// The finger whose fingertip is placed at the action's hit point and whose
/// sensor alone is used in the poking settings.
pub const MIDDLE_FINGER: usize = 1;

/// The fingers read per action when poking: the middle finger.
pub const POKING_FINGERS: [usize; 1] = [MIDDLE_FINGER];

/// The fingers read per action when grasping: all four.
pub const GRASPING_FINGERS: [usize; FINGER_COUNT] = [0, 1, 2, 3];

/// The release's five splits of a dataset's objects, in the order the
/// shuffled object ids are cut (appendix A.2). Their names are the
/// manifest's and the shards' (`"reconstruction_train"`, …).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, strum::IntoStaticStr, strum::Display,
)]
#[strum(serialize_all = "snake_case")]
pub enum Split {
    ReconstructionTrain,
    AutoencoderTrain,
    PolicyTrain,
    Validation,
    Test,
}

impl Split {
    /// Every split, in cutting order.
    pub const ALL: [Split; 5] = [
        Split::ReconstructionTrain,
        Split::AutoencoderTrain,
        Split::PolicyTrain,
        Split::Validation,
        Split::Test,
    ];

    /// The split's name in the manifest and on the command line (also its
    /// `Display`).
    pub fn name(self) -> &'static str {
        self.into()
    }
}

impl std::str::FromStr for Split {
    type Err = String;

    fn from_str(s: &str) -> Result<Split, String> {
        Split::ALL
            .into_iter()
            .find(|split| split.name() == s)
            .ok_or_else(|| {
                let names: Vec<&str> = Split::ALL.iter().map(|s| s.name()).collect();
                format!("no split {s:?}: the splits are {}", names.join(", "))
            })
    }
}

#[cfg(test)]
mod tests {
    use super::Split;

    /// The splits' names are the manifest's; `Display` and `FromStr` use
    /// them.
    #[test]
    fn split_names_are_the_manifests() {
        let names: Vec<&str> = Split::ALL.iter().map(|s| s.name()).collect();
        assert_eq!(
            names,
            [
                "reconstruction_train",
                "autoencoder_train",
                "policy_train",
                "validation",
                "test"
            ]
        );
        for s in Split::ALL {
            assert_eq!(s.to_string(), s.name());
            assert_eq!(s.name().parse::<Split>(), Ok(s));
        }
        assert!(
            "train"
                .parse::<Split>()
                .unwrap_err()
                .contains("the splits are")
        );
    }
}
