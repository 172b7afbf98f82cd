//! What one grasp produced: each finger's outcome, the hand's poses and the
//! sensors' frames.

use crate::placement::Placement;
use activetouch_config::protocol::FINGER_COUNT;
use nalgebra::Isometry3;
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

/// What one finger's sensor reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum FingerOutcome {
    Touch,
    NoTouch,
    /// The placement failed: the approach line missed the object's hull.
    NoIntersection,
}

/// The outcome of one action.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspRecord {
    pub action: usize,
    /// `None` when the approach line missed the hull.
    pub placement: Option<Placement>,
    /// Hand frame → object frame (identity when the placement failed),
    /// after any backoff.
    pub base_pose: Isometry3<f32>,
    /// How far the hand was backed off along the hit normal so the open hand
    /// starts clear of the object (metres).
    pub backoff: f32,
    /// Which of the hand's open poses the grasp started from (0: its open
    /// pose; k: its k-th fallback, [`HandModel::open_pose_candidates`]).
    ///
    /// [`HandModel::open_pose_candidates`]: crate::hand::HandModel::open_pose_candidates
    pub open_pose: usize,
    /// The 16 joint angles after closing (radians, URDF joint order).
    pub joint_angles: Vec<f32>,
    /// Sensor camera frames → object frame, index, middle, ring, thumb.
    pub sensor_poses: [Isometry3<f32>; FINGER_COUNT],
    /// Every URDF link's frame → object frame after closing.
    pub link_poses: Vec<Isometry3<f32>>,
    /// Per finger: contact of its distal link's colliders with the object
    /// in the physics after closing (a diagnostic; not the touch outcome).
    pub physics_contact: [bool; FINGER_COUNT],
    /// Per finger outcome. Straight from the simulator this is the physics
    /// contact; [`GraspRecord::set_sensor_touches`] replaces it with the
    /// sensor's verdict (a depth pixel within the sensing range), which is
    /// what datasets store.
    pub fingers: [FingerOutcome; FINGER_COUNT],
}

impl GraspRecord {
    /// Sets every finger's outcome from its sensor: touch when its depth
    /// image holds a pixel in contact. Failed placements stay "no
    /// intersection".
    pub fn set_sensor_touches(&mut self, touches: [bool; FINGER_COUNT]) {
        if self.placement.is_none() {
            return;
        }
        self.fingers = touches.map(|t| {
            if t {
                FingerOutcome::Touch
            } else {
                FingerOutcome::NoTouch
            }
        });
    }
}
