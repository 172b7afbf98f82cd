//! The dataset layout on disk: one folder per stage, one MCAP file per shard
//! of consecutive objects, a JSON sidecar per shard, and `manifest.json`:
//!
//! ```text
//! DIR/manifest.json                 the whole dataset (written last)
//! DIR/recipe.toml                   the recipe (canonical form)
//! DIR/<stage>/shard-00000.mcap      objects [0, k), the stage's messages
//! DIR/<stage>/shard-00000.json      that shard's entry (counts, SHA-256)
//! ```
//!
//! Messages are keyed by time: object `id` at `id` seconds, its action `a`
//! at `id` s + (a + 1)·10 ms; each finger has its own topics.

/// Version of the on-disk format written: 2 stores each touch's depth code
/// (a 16-bit PNG) and derives the image and points on read; version 1
/// stored the image and points (`datasets/FORMAT.md`). Readers read both
/// and refuse others.
pub const FORMAT_VERSION: u32 = 2;

/// The oldest format version readers still read.
pub const OLDEST_READABLE_VERSION: u32 = 1;

/// The format's name in the manifest.
pub const FORMAT_NAME: &str = "activetouch-dataset";

/// The stages, in the order data flows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Stage {
    Objects,
    Vision,
    Grasps,
    /// The touch CNN's chart of every touch (made with a trained model).
    TouchCharts,
    /// Greedy-oracle tables of one setting's reconstruction model
    /// (`gen-dataset oracle`): t_p, t_g, vt_p, vt_g.
    OracleTP,
    OracleTG,
    OracleVtP,
    OracleVtG,
}

impl Stage {
    /// Every stage, in the order data flows.
    pub const ALL: [Stage; 8] = [
        Stage::Objects,
        Stage::Vision,
        Stage::Grasps,
        Stage::TouchCharts,
        Stage::OracleTP,
        Stage::OracleTG,
        Stage::OracleVtP,
        Stage::OracleVtG,
    ];
    /// The stages made from the recipe alone (`gen-dataset --stage all`).
    pub const RECIPE: [Stage; 3] = [Stage::Objects, Stage::Vision, Stage::Grasps];

    /// The stage's folder and its name in the manifest.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Objects => "objects",
            Stage::Vision => "vision",
            Stage::Grasps => "grasps",
            Stage::TouchCharts => "touch_charts",
            Stage::OracleTP => "oracle_t_p",
            Stage::OracleTG => "oracle_t_g",
            Stage::OracleVtP => "oracle_vt_p",
            Stage::OracleVtG => "oracle_vt_g",
        }
    }

    /// The oracle stage of a setting (`t_p`, `t_g`, `vt_p`, `vt_g`).
    pub fn oracle(setting: &str) -> Option<Stage> {
        Stage::from_name(&format!("oracle_{setting}"))
    }

    pub fn from_name(name: &str) -> Option<Stage> {
        Stage::ALL.into_iter().find(|s| s.name() == name)
    }
}

pub use activetouch_config::protocol::FINGERS;

/// Topics.
pub mod topic {
    pub const OBJECT_INFO: &str = "/object/info";
    pub const OBJECT_MESH: &str = "/object/mesh";
    pub const GROUND_TRUTH: &str = "/object/ground_truth";
    pub const VISION_IMAGE: &str = "/vision/image";
    pub const VISION_CAMERA: &str = "/vision/camera";
    pub const VISION_CALIBRATION: &str = "/vision/calibration";
    pub const GRASP_OUTCOME: &str = "/grasp/outcome";
    /// Per action: the predicted touch chart of each finger.
    pub const TOUCH_CHARTS: &str = "/touch_charts";
    /// Per object: the greedy oracle's table (an oracle stage).
    pub const ORACLE: &str = "/oracle";
    pub const TF: &str = "/tf";
    /// Once per grasps shard (at its first object's time): the touch image
    /// of every finger without a touch.
    pub const NO_CONTACT_IMAGE: &str = "/touch/no_contact/image";

    /// `/touch/<finger>/depth` (format version 2): the touch's depth code,
    /// a 16-bit PNG of micrometres.
    pub fn touch_depth(finger: usize) -> String {
        format!("/touch/{}/depth", super::FINGERS[finger])
    }

    /// `/touch/<finger>/image` (format version 1): the 121 × 121 touch image.
    pub fn touch_image(finger: usize) -> String {
        format!("/touch/{}/image", super::FINGERS[finger])
    }

    /// `/touch/<finger>/points` (format version 1): the touch's local points
    /// (object frame).
    pub fn touch_points(finger: usize) -> String {
        format!("/touch/{}/points", super::FINGERS[finger])
    }
}

/// Frame names.
pub mod frame {
    pub const OBJECT: &str = "object";
    pub const VISION_CAMERA: &str = "vision_camera";
    pub const HAND: &str = "hand";

    /// `<finger>_sensor`.
    pub fn sensor(finger: usize) -> String {
        format!("{}_sensor", super::FINGERS[finger])
    }
}

/// Log time of object `id`'s per-object messages (ns).
pub fn object_time_ns(object_id: u64) -> u64 {
    object_id * 1_000_000_000
}

/// Log time of action `action` of object `id` (ns).
pub fn action_time_ns(object_id: u64, action: usize) -> u64 {
    object_time_ns(object_id) + (action as u64 + 1) * 10_000_000
}

/// The (object, action) of an action's log time; `None` for an object time.
pub fn key_of_time(ns: u64) -> (u64, Option<usize>) {
    let object = ns / 1_000_000_000;
    let rest = ns % 1_000_000_000;
    if rest == 0 {
        (object, None)
    } else {
        (object, Some((rest / 10_000_000 - 1) as usize))
    }
}

/// The shard file of shard `index` (relative to the dataset folder).
pub fn shard_file(stage: Stage, index: u64) -> String {
    format!("{}/shard-{index:05}.mcap", stage.name())
}

/// The sidecar of shard `index` (relative to the dataset folder).
pub fn sidecar_file(stage: Stage, index: u64) -> String {
    format!("{}/shard-{index:05}.json", stage.name())
}

/// Objects `[start, end)` of shard `index`.
pub fn shard_objects(index: u64, objects_per_shard: u64, objects: u64) -> (u64, u64) {
    let start = index * objects_per_shard;
    (start.min(objects), (start + objects_per_shard).min(objects))
}

/// How many shards hold `objects` objects.
pub fn shard_count(objects: u64, objects_per_shard: u64) -> u64 {
    objects.div_ceil(objects_per_shard.max(1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn times_round_trip() {
        assert_eq!(key_of_time(object_time_ns(12)), (12, None));
        for a in [0, 1, 49] {
            assert_eq!(key_of_time(action_time_ns(12, a)), (12, Some(a)));
        }
        assert_eq!(shard_objects(2, 10, 25), (20, 25));
        assert_eq!(shard_count(25, 10), 3);
    }
}
