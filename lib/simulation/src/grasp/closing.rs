//! The kinematic closing of a grasp ([`Closing::Kinematic`](super::Closing)):
//! where the open hand may start without touching the object, and each
//! joint's increments towards its upper limit, tested with parry's
//! intersection queries, until its links meet the object.

use activetouch_config::protocol::FINGER_COUNT;
use activetouch_geometry::math::isometry_to_parry;
use nalgebra::Isometry3;
use rapier3d::prelude::*;

use super::GraspWorld;
use crate::placement::Placement;

impl GraspWorld<'_> {
    /// Whether the hand open at `open` and at `base_pose` intersects the
    /// object.
    pub(super) fn open_hand_intersects(&self, base_pose: &Isometry3<f32>, open: &[f32]) -> bool {
        let poses = self.hand.link_poses(open);
        let all: Vec<usize> = (0..self.groups.len()).collect();
        self.groups_intersect(base_pose, &poses, &all)
    }

    /// The collision shapes of rigid group `g` with its root link at
    /// `root_pose` (object frame): each shape's pose and the shape.
    pub(super) fn group_shapes(
        &self,
        g: usize,
        root_pose: &Isometry3<f32>,
    ) -> impl Iterator<Item = (parry3d::math::Pose, &dyn parry3d::shape::Shape)> + '_ {
        let body_pose = isometry_to_parry(root_pose);
        self.groups[g].colliders.iter().map(move |&c| {
            let col = &self.world.colliders[c];
            let local = col.position_wrt_parent().copied().unwrap_or_default();
            (body_pose * local, col.shape())
        })
    }

    /// Whether any of `groups`, with the hand's links at `poses` (hand
    /// frame) and the hand at `base_pose`, intersects the object.
    pub(super) fn groups_intersect(
        &self,
        base_pose: &Isometry3<f32>,
        poses: &[Isometry3<f32>],
        groups: &[usize],
    ) -> bool {
        let object = self.world.colliders[self.object_collider].shape();
        groups.iter().any(|&g| {
            let root_pose = base_pose * poses[self.groups[g].root_link];
            self.group_shapes(g, &root_pose).any(|(pose, shape)| {
                parry3d::query::intersection_test(
                    &pose,
                    shape,
                    &parry3d::math::Pose::IDENTITY,
                    object,
                )
                .is_ok_and(|i| i.intersecting)
            })
        })
    }

    /// Kinematic closing (see [`Closing::Kinematic`]) of the hand at
    /// `base_pose` from the open angles `open`: the final joint angles
    /// (joint-angle order).
    pub(super) fn close_kinematic(&self, base_pose: &Isometry3<f32>, open: &[f32]) -> Vec<f32> {
        let open = open.to_vec();
        let closed = self.hand.closed_angles();
        let n = self.settings.increments.max(1);
        // Whether the links beyond joint k meet the object at `angles`.
        let hits = |k: usize, angles: &[f32]| {
            self.groups_intersect(base_pose, &self.hand.link_poses(angles), &self.beyond[k])
        };
        let mut angles = open.clone();
        // A joint whose open angle is already its upper limit never moves.
        let mut blocked: Vec<bool> = open.iter().zip(&closed).map(|(o, c)| c <= o).collect();
        for step in 1..=n {
            if blocked.iter().all(|&b| b) {
                break;
            }
            // Joints in joint-angle order: within a finger, proximal first.
            for k in 0..angles.len() {
                if blocked[k] {
                    continue;
                }
                let target = open[k] + (closed[k] - open[k]) * step as f32 / n as f32;
                let mut trial = angles.clone();
                trial[k] = target.min(closed[k]);
                if !hits(k, &trial) {
                    angles[k] = trial[k];
                    blocked[k] = angles[k] >= closed[k];
                    continue;
                }
                // Contact within this increment: bisect it, then stop.
                let (mut free, mut hit) = (angles[k], trial[k]);
                for _ in 0..self.settings.bisections {
                    let mid = 0.5 * (free + hit);
                    trial[k] = mid;
                    if hits(k, &trial) {
                        hit = mid;
                    } else {
                        free = mid;
                    }
                }
                angles[k] = free;
                blocked[k] = true;
            }
        }
        angles
    }

    /// Per finger: whether its distal link's colliders are within
    /// `gap` (metres) of the object with the links at `poses` (object frame).
    pub(super) fn distal_near(&self, poses: &[Isometry3<f32>], gap: f32) -> [bool; FINGER_COUNT] {
        let object = self.world.colliders[self.object_collider].shape();
        [0, 1, 2, 3].map(|f| {
            let g = self.link_group[self.hand.sensors[f]].0;
            self.group_shapes(g, &poses[self.groups[g].root_link])
                .any(|(pose, shape)| {
                    parry3d::query::distance(&pose, shape, &parry3d::math::Pose::IDENTITY, object)
                        .is_ok_and(|d| d.distance <= gap)
                })
        })
    }

    /// Where and how the hand starts: the placement's pose and the first of
    /// the hand's open poses ([`HandModel::open_pose_candidates`]) that is
    /// clear of the object there; if none is, the pose backed off along the
    /// hit normal, step by step, until one is (or `max_backoff` is reached,
    /// with the last candidate, the most compact). Returns the pose, the
    /// back-off (metres), the open angles and the candidate's index.
    pub(super) fn clear_start(
        &self,
        placement: &Placement,
    ) -> (Isometry3<f32>, f32, Vec<f32>, usize) {
        let n = placement.hit_normal.into_inner();
        let candidates = self.hand.open_pose_candidates();
        let mut backoff = 0.0;
        loop {
            let pose = nalgebra::Translation3::from(n * backoff) * placement.base_pose;
            if let Some(k) = candidates
                .iter()
                .position(|open| !self.open_hand_intersects(&pose, open))
            {
                return (pose, backoff, candidates[k].clone(), k);
            }
            if backoff >= self.settings.max_backoff {
                let k = candidates.len() - 1;
                return (pose, backoff, candidates[k].clone(), k);
            }
            backoff += self.settings.backoff_step;
        }
    }
}
