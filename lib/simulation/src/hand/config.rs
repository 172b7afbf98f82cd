//! The `[hand]` table of a recipe: which URDF hand, its sensor frames and
//! poses, checked at load, and the hand it names.

use std::path::{Path, PathBuf};

use activetouch_config::protocol::FINGER_COUNT;

use super::{
    ALLEGRO_OPEN_POSE, DEFAULT_HAND_SOURCE, DEFAULT_HAND_URDF, DEFAULT_SENSOR_FRAMES, HandError,
    HandModel, allegro_fallback_poses,
};

/// The `[hand]` table of a recipe: which URDF hand, its four sensor frames
/// and its open pose. Any URDF with revolute and fixed joints and primitive
/// collision shapes works, as long as it names its four sensor frames.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct HandConfig {
    /// The URDF (relative paths are relative to the recipe); `None`: the
    /// shipped right Allegro hand.
    pub urdf: Option<PathBuf>,
    /// Sensor frame link names: index, middle, ring, thumb.
    pub sensor_frames: [String; FINGER_COUNT],
    /// Open pose (radians, one per revolute joint in URDF order); `None`:
    /// [`ALLEGRO_OPEN_POSE`] for the shipped hand, zeros clamped into the
    /// limits for any other.
    pub open_pose: Option<Vec<f32>>,
    /// Open poses tried in order when the open pose would start inside the
    /// object at a placement, before the hand is backed off (each as
    /// `open_pose`); `None`: [`ALLEGRO_FALLBACK_POSES`] for the shipped
    /// hand, none for any other.
    pub fallback_poses: Option<Vec<Vec<f32>>>,
}

impl Default for HandConfig {
    fn default() -> Self {
        Self {
            urdf: None,
            sensor_frames: DEFAULT_SENSOR_FRAMES.map(String::from),
            open_pose: None,
            fallback_poses: None,
        }
    }
}

impl activetouch_config::Validate for HandConfig {
    fn validate(&self, c: &mut activetouch_config::Checks) {
        c.rule("sensor_frames", "must name 4 different links of the URDF");
        for (f, name) in self.sensor_frames.iter().enumerate() {
            if name.trim().is_empty() {
                c.fail(
                    &format!("sensor_frames[{f}]"),
                    "\"\"",
                    "must name a link of the URDF",
                );
            } else if self.sensor_frames[..f].contains(name) {
                c.fail(
                    &format!("sensor_frames[{f}]"),
                    format!("{name:?}"),
                    "names the same link as an earlier finger: each finger needs its own sensor link",
                );
            }
        }
        let angles = |c: &mut activetouch_config::Checks, field: &str, pose: &[f32]| {
            for (j, &a) in pose.iter().enumerate() {
                c.within(
                    &format!("{field}[{j}]"),
                    a,
                    -std::f64::consts::TAU,
                    std::f64::consts::TAU,
                );
            }
        };
        if let Some(pose) = &self.open_pose {
            angles(c, "open_pose", pose);
        }
        for (k, pose) in self.fallback_poses.iter().flatten().enumerate() {
            angles(c, &format!("fallback_poses[{k}]"), pose);
        }
    }
}

impl HandConfig {
    /// Loads the configured hand; `base_dir` resolves a relative URDF path.
    pub fn load(&self, base_dir: &Path) -> Result<HandModel, HandError> {
        let mut hand = match &self.urdf {
            None => {
                let mut h = HandModel::load_text(
                    DEFAULT_HAND_URDF,
                    Path::new(DEFAULT_HAND_SOURCE),
                    &self.sensor_frames,
                )?;
                h.set_open_pose(&ALLEGRO_OPEN_POSE)?;
                h.set_fallback_poses(&allegro_fallback_poses())?;
                h
            }
            Some(p) => HandModel::load(&base_dir.join(p), &self.sensor_frames)?,
        };
        if let Some(pose) = &self.open_pose {
            hand.set_open_pose(pose)?;
        }
        if let Some(poses) = &self.fallback_poses {
            hand.set_fallback_poses(poses)?;
        }
        Ok(hand)
    }

    /// The shipped hand's defaults written out (its open pose and
    /// fallbacks where the table leaves them out), so that a recipe's
    /// canonical form, and its hash, name the poses its grasps start from.
    pub fn with_defaults_spelled_out(mut self) -> Self {
        if self.urdf.is_none() {
            self.open_pose
                .get_or_insert_with(|| ALLEGRO_OPEN_POSE.to_vec());
            self.fallback_poses
                .get_or_insert_with(allegro_fallback_poses);
        }
        self
    }
}
