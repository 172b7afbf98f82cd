//! The hand: a URDF read with urdf-rs into links, joints and collision
//! shapes, with forward kinematics of every link and sensor frame.
//!
//! Frames: the hand frame is the URDF root link's frame; poses returned by
//! [`HandModel::link_poses`] map a link's frame into the hand frame (metres,
//! radians). The four touch sensors are URDF links found by name, in finger
//! order index, middle, ring, thumb; each sensor frame is a camera looking
//! along its −z with +y up in the image (see `assets/hand/allegro_right.urdf`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use activetouch_config::protocol::FINGER_COUNT;

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

pub use activetouch_config::protocol::{FINGERS, MIDDLE_FINGER};

/// A collision primitive of a link, in the link's frame.
#[derive(Debug, Clone, PartialEq)]
pub enum LinkGeometry {
    Box {
        half_extents: Vector3<f32>,
    },
    Sphere {
        radius: f32,
    },
    /// Axis along the shape frame's z.
    Cylinder {
        radius: f32,
        half_length: f32,
    },
    /// Axis along the shape frame's z; `half_length` excludes the caps.
    Capsule {
        radius: f32,
        half_length: f32,
    },
}

/// One collision shape of a link.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkShape {
    /// Shape frame → link frame.
    pub pose: Isometry3<f32>,
    pub geometry: LinkGeometry,
}

/// A link of the hand.
#[derive(Debug, Clone, PartialEq)]
pub struct HandLink {
    pub name: String,
    /// The joint whose child this link is (`None` for the root).
    pub parent_joint: Option<usize>,
    pub shapes: Vec<LinkShape>,
    /// Mass (kg) and centre of mass (link frame) from the URDF inertial.
    pub mass: f32,
    pub center_of_mass: Vector3<f32>,
    /// Principal moments of inertia (kg·m²) of the URDF's diagonal.
    pub inertia_diagonal: Vector3<f32>,
}

/// What a joint lets move.
#[derive(Debug, Clone, PartialEq)]
pub enum JointKind {
    Fixed,
    Revolute {
        /// Rotation axis in the joint frame (unit).
        axis: Unit<Vector3<f32>>,
        /// Limits (radians).
        lower: f32,
        upper: f32,
    },
}

/// A joint of the hand.
#[derive(Debug, Clone, PartialEq)]
pub struct HandJoint {
    pub name: String,
    pub parent: usize,
    pub child: usize,
    /// Joint frame → parent link frame, at zero angle (the URDF origin).
    pub origin: Isometry3<f32>,
    pub kind: JointKind,
}

impl HandJoint {
    /// Child link frame → parent link frame at `angle` (ignored when fixed).
    pub fn transform(&self, angle: f32) -> Isometry3<f32> {
        match &self.kind {
            JointKind::Fixed => self.origin,
            JointKind::Revolute { axis, .. } => {
                self.origin * UnitQuaternion::from_axis_angle(axis, angle)
            }
        }
    }
}

/// A hand that cannot be used, with the file named.
#[derive(Debug, thiserror::Error)]
pub enum HandError {
    #[error("hand {path}: cannot read the URDF: {message}")]
    Read { path: PathBuf, message: String },
    #[error("hand {path}: {message}")]
    Invalid { path: PathBuf, message: String },
}

/// The hand model: links, joints in parent-first order, the actuated joints
/// and the four sensor links.
#[derive(Debug, Clone)]
pub struct HandModel {
    pub name: String,
    pub source: PathBuf,
    pub links: Vec<HandLink>,
    /// Parent-first order: a joint's parent link is the root or the child of
    /// an earlier joint.
    pub joints: Vec<HandJoint>,
    /// Indices into `joints` of the revolute joints, in URDF order: the
    /// order of every joint-angle array.
    pub actuated: Vec<usize>,
    /// Link indices of the sensor frames, in [`FINGERS`] order.
    pub sensors: [usize; FINGER_COUNT],
    pub root: usize,
    /// The pose the hand opens to before each grasp (`None`: zeros clamped
    /// into the limits).
    pub open_pose: Option<Vec<f32>>,
    /// Open poses tried after `open_pose`, in order, when the open hand at
    /// a placement would start inside the object (before any back-off).
    pub fallback_poses: Vec<Vec<f32>>,
}

/// The shipped right Allegro hand's URDF (`assets/hand/allegro_right.urdf`),
/// embedded in the binary: a tool copied to cluster nodes needs no
/// repository beside it.
pub const DEFAULT_HAND_URDF: &str = include_str!("../../../assets/hand/allegro_right.urdf");

/// How errors and the dataset's provenance name the embedded hand.
pub const DEFAULT_HAND_SOURCE: &str = "(built in) assets/hand/allegro_right.urdf";

/// The shipped hand's open pose, the release's (assets/paper.md §2):
/// fingers straight (all zeros), the thumb opposed to them (its joints 0
/// and 2 at 1.2 and 0.7 rad), standing about 10 cm in front of the palm.
pub const ALLEGRO_OPEN_POSE: [f32; 16] = [
    0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.2, 0.0, 0.7, 0.0,
];

/// The thumb half opposed (joint 0 at 0.7 rad instead of 1.2, joints 1
/// and 3 at their lower limits, joint 2 at the release's 0.7): the first
/// fallback of the shipped hand when the opposed thumb would start inside
/// the object (a grid search over the thumb's 4 joints on the quickstart
/// objects, docs/src/guides/hand.md).
pub const ALLEGRO_HALF_OPPOSED_THUMB: [f32; 16] = [
    0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.7, -0.105, 0.7, -0.162,
];

/// The thumb spread beside the palm, its pad towards the object (joints
/// 0.263, 1.163, 0.218, 0.25 rad): the second fallback.
pub const ALLEGRO_SPREAD_THUMB: [f32; 16] = [
    0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.263, 1.163, 0.218, 0.25,
];

/// The thumb folded to its least protruding configuration within its
/// limits (a grid search over its 4 joints: 4 mm in front of the fingers'
/// pads; the first releases' open pose): the last fallback.
pub const ALLEGRO_FOLDED_THUMB: [f32; 16] = [
    0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.263, -0.105, 1.644, -0.162,
];

/// The shipped hand's fallback open poses, in the order they are tried.
pub const ALLEGRO_FALLBACK_POSES: [[f32; 16]; 3] = [
    ALLEGRO_HALF_OPPOSED_THUMB,
    ALLEGRO_SPREAD_THUMB,
    ALLEGRO_FOLDED_THUMB,
];

/// [`ALLEGRO_FALLBACK_POSES`] as the poses a hand model takes.
pub fn allegro_fallback_poses() -> Vec<Vec<f32>> {
    ALLEGRO_FALLBACK_POSES.iter().map(|p| p.to_vec()).collect()
}

/// The sensor frame names of the shipped hand.
pub const DEFAULT_SENSOR_FRAMES: [&str; FINGER_COUNT] = [
    "index_sensor",
    "middle_sensor",
    "ring_sensor",
    "thumb_sensor",
];

fn pose_of(p: &urdf_rs::Pose) -> Isometry3<f32> {
    let [x, y, z] = p.xyz.0;
    let [r, pi, ya] = p.rpy.0;
    Isometry3::from_parts(
        Translation3::new(x as f32, y as f32, z as f32),
        UnitQuaternion::from_euler_angles(r as f32, pi as f32, ya as f32),
    )
}

impl HandModel {
    /// The shipped right Allegro hand.
    pub fn allegro_right() -> Result<Self, HandError> {
        let mut hand = Self::load_text(
            DEFAULT_HAND_URDF,
            Path::new(DEFAULT_HAND_SOURCE),
            &DEFAULT_SENSOR_FRAMES.map(String::from),
        )?;
        hand.set_open_pose(&ALLEGRO_OPEN_POSE)?;
        hand.set_fallback_poses(&allegro_fallback_poses())?;
        Ok(hand)
    }

    /// Reads a URDF hand whose four sensor frames are the links named
    /// `sensor_frames` (index, middle, ring, thumb order).
    pub fn load(path: &Path, sensor_frames: &[String; FINGER_COUNT]) -> Result<Self, HandError> {
        let text = std::fs::read_to_string(path).map_err(|e| HandError::Read {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        Self::load_text(&text, path, sensor_frames)
    }

    /// As [`Self::load`], from the URDF's text (`path` names it in errors
    /// and in the model's `source`).
    pub fn load_text(
        text: &str,
        path: &Path,
        sensor_frames: &[String; FINGER_COUNT],
    ) -> Result<Self, HandError> {
        let robot = urdf_rs::read_from_string(text).map_err(|e| HandError::Read {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        Self::from_robot(&robot, path, sensor_frames)
    }

    fn from_robot(
        robot: &urdf_rs::Robot,
        path: &Path,
        sensor_frames: &[String; FINGER_COUNT],
    ) -> Result<Self, HandError> {
        let invalid = |message: String| HandError::Invalid {
            path: path.to_path_buf(),
            message,
        };
        let index_of: HashMap<&str, usize> = robot
            .links
            .iter()
            .enumerate()
            .map(|(i, l)| (l.name.as_str(), i))
            .collect();
        let mut links = Vec::with_capacity(robot.links.len());
        for l in &robot.links {
            let mut shapes = Vec::new();
            for c in &l.collision {
                let geometry = match &c.geometry {
                    urdf_rs::Geometry::Box { size } => LinkGeometry::Box {
                        half_extents: Vector3::new(size.0[0], size.0[1], size.0[2]).cast::<f32>()
                            * 0.5,
                    },
                    urdf_rs::Geometry::Sphere { radius } => LinkGeometry::Sphere {
                        radius: *radius as f32,
                    },
                    urdf_rs::Geometry::Cylinder { radius, length } => LinkGeometry::Cylinder {
                        radius: *radius as f32,
                        half_length: *length as f32 / 2.0,
                    },
                    urdf_rs::Geometry::Capsule { radius, length } => LinkGeometry::Capsule {
                        radius: *radius as f32,
                        half_length: *length as f32 / 2.0,
                    },
                    urdf_rs::Geometry::Mesh { filename, .. } => {
                        return Err(invalid(format!(
                            "link {}: mesh collision shapes ({filename}) are not supported; use boxes, spheres, cylinders or capsules",
                            l.name
                        )));
                    }
                };
                shapes.push(LinkShape {
                    pose: pose_of(&c.origin),
                    geometry,
                });
            }
            let inertial = &l.inertial;
            links.push(HandLink {
                name: l.name.clone(),
                parent_joint: None,
                shapes,
                mass: inertial.mass.value as f32,
                center_of_mass: Vector3::from(inertial.origin.xyz.0).cast::<f32>(),
                inertia_diagonal: Vector3::new(
                    inertial.inertia.ixx,
                    inertial.inertia.iyy,
                    inertial.inertia.izz,
                )
                .cast::<f32>(),
            });
        }
        let mut joints = Vec::with_capacity(robot.joints.len());
        for j in &robot.joints {
            let link = |name: &str| {
                index_of.get(name).copied().ok_or_else(|| {
                    invalid(format!("joint {} refers to an unknown link {name}", j.name))
                })
            };
            let (parent, child) = (link(&j.parent.link)?, link(&j.child.link)?);
            let kind = match j.joint_type {
                urdf_rs::JointType::Fixed => JointKind::Fixed,
                urdf_rs::JointType::Revolute => {
                    let axis = Vector3::from(j.axis.xyz.0).cast::<f32>();
                    let axis = Unit::try_new(axis, 1e-9)
                        .ok_or_else(|| invalid(format!("joint {} has a zero axis", j.name)))?;
                    let (lower, upper) = (j.limit.lower as f32, j.limit.upper as f32);
                    if lower.is_nan() || upper.is_nan() || lower > upper {
                        return Err(invalid(format!(
                            "joint {}: lower limit {lower} above upper {upper}",
                            j.name
                        )));
                    }
                    JointKind::Revolute { axis, lower, upper }
                }
                ref other => {
                    return Err(invalid(format!(
                        "joint {} is {other:?}; only revolute and fixed joints are supported",
                        j.name
                    )));
                }
            };
            if links[child].parent_joint.is_some() {
                return Err(invalid(format!(
                    "link {} has two parent joints",
                    links[child].name
                )));
            }
            links[child].parent_joint = Some(joints.len());
            joints.push(HandJoint {
                name: j.name.clone(),
                parent,
                child,
                origin: pose_of(&j.origin),
                kind,
            });
        }
        let roots: Vec<usize> = (0..links.len())
            .filter(|&i| links[i].parent_joint.is_none())
            .collect();
        let [root] = roots[..] else {
            return Err(invalid(format!(
                "a hand needs exactly one root link, found {}",
                roots.len()
            )));
        };
        // Parent-first order by walking down from the root.
        let mut order = Vec::with_capacity(joints.len());
        let mut frontier = vec![root];
        while let Some(l) = frontier.pop() {
            for (ji, j) in joints.iter().enumerate() {
                if j.parent == l {
                    order.push(ji);
                    frontier.push(j.child);
                }
            }
        }
        if order.len() != joints.len() {
            return Err(invalid(
                "the joints do not form a tree below the root".into(),
            ));
        }
        let actuated_names: Vec<String> = joints
            .iter()
            .filter(|j| matches!(j.kind, JointKind::Revolute { .. }))
            .map(|j| j.name.clone())
            .collect();
        let old_to_new: HashMap<usize, usize> = order
            .iter()
            .enumerate()
            .map(|(new, &old)| (old, new))
            .collect();
        let joints: Vec<HandJoint> = order.iter().map(|&o| joints[o].clone()).collect();
        for l in &mut links {
            l.parent_joint = l.parent_joint.map(|j| old_to_new[&j]);
        }
        let actuated = actuated_names
            .iter()
            .map(|n| {
                joints
                    .iter()
                    .position(|j| &j.name == n)
                    .expect("joint exists")
            })
            .collect();
        let mut sensors = [0usize; FINGER_COUNT];
        for (f, name) in sensor_frames.iter().enumerate() {
            sensors[f] = *index_of.get(name.as_str()).ok_or_else(|| {
                invalid(format!(
                    "no link named {name:?} for the {} finger's sensor frame",
                    FINGERS[f]
                ))
            })?;
        }
        Ok(Self {
            name: robot.name.clone(),
            source: path.to_path_buf(),
            links,
            joints,
            actuated,
            sensors,
            root,
            open_pose: None,
            fallback_poses: Vec::new(),
        })
    }

    /// Number of actuated (revolute) joints: 16 for the Allegro hand.
    pub fn dof(&self) -> usize {
        self.actuated.len()
    }

    /// Names of the actuated joints, in joint-angle order.
    pub fn joint_names(&self) -> Vec<&str> {
        self.actuated
            .iter()
            .map(|&j| self.joints[j].name.as_str())
            .collect()
    }

    /// (lower, upper) limits of the actuated joints (radians).
    pub fn limits(&self) -> Vec<(f32, f32)> {
        self.actuated
            .iter()
            .map(|&j| match self.joints[j].kind {
                JointKind::Revolute { lower, upper, .. } => (lower, upper),
                JointKind::Fixed => unreachable!("actuated joints are revolute"),
            })
            .collect()
    }

    /// The open hand: `open_pose` when set, else every joint at 0 clamped
    /// into its limits.
    pub fn open_angles(&self) -> Vec<f32> {
        match &self.open_pose {
            Some(pose) => pose.clone(),
            None => self
                .limits()
                .iter()
                .map(|&(lo, hi)| 0f32.clamp(lo, hi))
                .collect(),
        }
    }

    /// Sets the open pose (one angle per actuated joint, clamped into the
    /// limits); fails on a wrong length.
    pub fn set_open_pose(&mut self, angles: &[f32]) -> Result<(), HandError> {
        self.open_pose = Some(self.clamped_pose("open pose", angles)?);
        Ok(())
    }

    /// Sets the fallback open poses (each as [`Self::set_open_pose`]).
    pub fn set_fallback_poses(&mut self, poses: &[Vec<f32>]) -> Result<(), HandError> {
        self.fallback_poses = poses
            .iter()
            .map(|p| self.clamped_pose("fallback pose", p))
            .collect::<Result<_, _>>()?;
        Ok(())
    }

    /// The open poses a grasp may start from, in the order they are tried:
    /// [`Self::open_angles`], then the fallbacks.
    pub fn open_pose_candidates(&self) -> Vec<Vec<f32>> {
        std::iter::once(self.open_angles())
            .chain(self.fallback_poses.iter().cloned())
            .collect()
    }

    /// `angles` clamped into the joint limits; an error on a wrong length.
    fn clamped_pose(&self, what: &str, angles: &[f32]) -> Result<Vec<f32>, HandError> {
        if angles.len() != self.dof() {
            return Err(HandError::Invalid {
                path: self.source.clone(),
                message: format!(
                    "{what} has {} angles, the hand has {} joints",
                    angles.len(),
                    self.dof()
                ),
            });
        }
        let limits = self.limits();
        Ok(angles
            .iter()
            .zip(&limits)
            .map(|(a, &(lo, hi))| a.clamp(lo, hi))
            .collect())
    }

    /// The closing targets: every joint at its upper limit.
    pub fn closed_angles(&self) -> Vec<f32> {
        self.limits().iter().map(|&(_, hi)| hi).collect()
    }

    /// Link index by name.
    pub fn link_index(&self, name: &str) -> Option<usize> {
        self.links.iter().position(|l| l.name == name)
    }

    /// Every link's frame → hand frame at the given actuated joint angles.
    pub fn link_poses(&self, angles: &[f32]) -> Vec<Isometry3<f32>> {
        assert_eq!(angles.len(), self.dof(), "one angle per actuated joint");
        let mut angle_of_joint = vec![0.0f32; self.joints.len()];
        for (k, &j) in self.actuated.iter().enumerate() {
            angle_of_joint[j] = angles[k];
        }
        let mut poses = vec![Isometry3::identity(); self.links.len()];
        for (ji, j) in self.joints.iter().enumerate() {
            poses[j.child] = poses[j.parent] * j.transform(angle_of_joint[ji]);
        }
        poses
    }

    /// The four sensor frames → hand frame at the given joint angles.
    pub fn sensor_poses(&self, angles: &[f32]) -> [Isometry3<f32>; FINGER_COUNT] {
        let poses = self.link_poses(angles);
        self.sensors.map(|s| poses[s])
    }

    /// The links of finger `f`'s chain from the root's child down to its
    /// sensor (root excluded), nearest the root first.
    pub fn finger_chain(&self, f: usize) -> Vec<usize> {
        let mut chain = Vec::new();
        let mut l = self.sensors[f];
        while let Some(j) = self.links[l].parent_joint {
            chain.push(l);
            l = self.joints[j].parent;
        }
        chain.reverse();
        chain
    }
}

mod config;
pub use config::*;
