//! Grasps (appendix A.1): the object's collider is its own triangle mesh,
//! the hand's links are the URDF's collision primitives, the palm is fixed
//! at the placement pose, and every joint closes towards its upper limit
//! until its links meet the object or the limit. By default the closing is
//! kinematic ([`Closing::Kinematic`]: increments with parry's intersection
//! tests); [`Closing::Dynamic`] drives velocity motors on revolute impulse
//! joints in rapier instead.
//!
//! A [`GraspWorld`] is built once per object and reset for each action.

use activetouch_config::protocol::FINGER_COUNT;
use activetouch_geometry::hull::ConvexHull;
use activetouch_geometry::math::{isometry_to_parry, parry_to_isometry, to_parry};
use activetouch_geometry::{MeshError, MeshProblem, MeshSource, TriMesh};
use nalgebra::{Isometry3, UnitQuaternion};
use rapier3d::prelude::*;

use crate::hand::{HandModel, JointKind};
use crate::placement::place_hand;
use activetouch_geometry::actions::Action;

mod settings;
pub use settings::*;

mod record;
pub use record::*;

mod closing;

mod shapes;
#[allow(unused_imports)]
pub use shapes::*;

/// A rigid group of links: one body (links joined by fixed joints share it).
struct Group {
    body: RigidBodyHandle,
    /// The link whose frame is the body's frame.
    root_link: usize,
    colliders: Vec<ColliderHandle>,
}

/// The physics world of one object, reused for its 50 actions.
pub struct GraspWorld<'h> {
    hand: &'h HandModel,
    settings: GraspSettings,
    hull: ConvexHull,
    world: PhysicsWorld,
    object_collider: ColliderHandle,
    groups: Vec<Group>,
    /// Per link: its group and its frame → the group body's frame.
    link_group: Vec<(usize, Isometry3<f32>)>,
    /// Per actuated joint (joint-angle order): the impulse joint.
    joints: Vec<ImpulseJointHandle>,
    /// Per actuated joint (joint-angle order): the rigid groups beyond it
    /// (its child's group and every group further towards the fingertip).
    beyond: Vec<Vec<usize>>,
}

const HAND_GROUP: Group32 = Group32::GROUP_1;
const OBJECT_GROUP: Group32 = Group32::GROUP_2;
type Group32 = rapier3d::geometry::Group;

impl<'h> GraspWorld<'h> {
    /// Builds the world for one object (a closed mesh in the object frame).
    pub fn new(
        hand: &'h HandModel,
        object: &TriMesh,
        source: &MeshSource,
        settings: &GraspSettings,
    ) -> Result<Self, MeshError> {
        let hull = ConvexHull::of_mesh(object, source)?;
        let mut world = PhysicsWorld::new();
        world.gravity = rapier3d::math::Vector::ZERO;
        world.integration_parameters.dt = settings.dt / settings.substeps.max(1) as f32;
        world.integration_parameters.num_solver_iterations = settings.solver_iterations;
        world.integration_parameters.normalized_prediction_distance = settings.prediction_distance;

        let object_body = world.bodies.insert(RigidBodyBuilder::fixed());
        let vertices = object.positions.iter().map(|&p| to_parry(p)).collect();
        let object_collider = ColliderBuilder::trimesh_with_flags(
            vertices,
            object.triangles.clone(),
            TriMeshFlags::FIX_INTERNAL_EDGES | TriMeshFlags::ORIENTED,
        )
        .map_err(|e| {
            MeshError::new(
                source.clone(),
                MeshProblem::Parse(format!("trimesh collider: {e:?}")),
            )
        })?
        .friction(settings.friction)
        .collision_groups(InteractionGroups::new(
            OBJECT_GROUP,
            HAND_GROUP,
            InteractionTestMode::And,
        ))
        .build();
        let object_collider =
            world
                .colliders
                .insert_with_parent(object_collider, object_body, &mut world.bodies);

        // Rigid groups: the root, and each child of a revolute joint, starts one.
        let mut link_group: Vec<Option<(usize, Isometry3<f32>)>> = vec![None; hand.links.len()];
        let mut group_roots = vec![hand.root];
        link_group[hand.root] = Some((0, Isometry3::identity()));
        for j in &hand.joints {
            let (pg, poff) = link_group[j.parent].expect("parent-first order");
            link_group[j.child] = Some(match j.kind {
                JointKind::Fixed => (pg, poff * j.origin),
                JointKind::Revolute { .. } => {
                    group_roots.push(j.child);
                    (group_roots.len() - 1, Isometry3::identity())
                }
            });
        }
        let link_group: Vec<(usize, Isometry3<f32>)> = link_group
            .into_iter()
            .map(|g| g.expect("every link reached"))
            .collect();

        let mut groups = Vec::with_capacity(group_roots.len());
        for (g, &root_link) in group_roots.iter().enumerate() {
            let builder = if g == 0 {
                RigidBodyBuilder::fixed()
            } else {
                RigidBodyBuilder::dynamic().can_sleep(false)
            };
            let body = world.bodies.insert(builder);
            let mut colliders = Vec::new();
            for (l, link) in hand.links.iter().enumerate() {
                if link_group[l].0 != g {
                    continue;
                }
                let volume: f32 = link.shapes.iter().map(|s| shape_volume(&s.geometry)).sum();
                let mass = link.mass.max(settings.min_link_mass);
                let density = if volume > 0.0 { mass / volume } else { 0.0 };
                for shape in &link.shapes {
                    let (rapier_shape, correction) = link_shape(&shape.geometry);
                    let pose = link_group[l].1 * shape.pose * correction;
                    let c = ColliderBuilder::new(rapier_shape)
                        .position(isometry_to_parry(&pose))
                        .density(density)
                        .friction(settings.friction)
                        .collision_groups(InteractionGroups::new(
                            HAND_GROUP,
                            OBJECT_GROUP,
                            InteractionTestMode::And,
                        ))
                        .build();
                    colliders.push(
                        world
                            .colliders
                            .insert_with_parent(c, body, &mut world.bodies),
                    );
                }
            }
            groups.push(Group {
                body,
                root_link,
                colliders,
            });
        }

        let mut joints = Vec::with_capacity(hand.dof());
        for &ji in &hand.actuated {
            let j = &hand.joints[ji];
            let JointKind::Revolute { axis, lower, upper } = j.kind else {
                unreachable!("actuated joints are revolute")
            };
            let (pg, poff) = link_group[j.parent];
            let (cg, _) = link_group[j.child];
            let basis = isometry_to_parry(&Isometry3::from_parts(
                nalgebra::Translation3::identity(),
                {
                    let r = GenericJoint::complete_ang_frame(to_parry([axis.x, axis.y, axis.z]));
                    UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(r.w, r.x, r.y, r.z))
                },
            ));
            let frame1 = isometry_to_parry(&(poff * j.origin)) * basis;
            let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
                .local_frame1(frame1)
                .local_frame2(basis)
                .limits(JointAxis::AngX, [lower, upper])
                .motor_model(JointAxis::AngX, MotorModel::ForceBased)
                .motor_max_force(JointAxis::AngX, settings.motor_max_torque)
                .motor_velocity(JointAxis::AngX, 0.0, settings.motor_gain)
                .contacts_enabled(false)
                .build();
            joints.push(
                world
                    .impulse_joints
                    .insert(groups[pg].body, groups[cg].body, joint, true),
            );
        }

        // The groups beyond each actuated joint: those whose root link lies
        // in the subtree of the joint's child.
        let mut parent_of = vec![usize::MAX; hand.links.len()];
        for j in &hand.joints {
            parent_of[j.child] = j.parent;
        }
        let beyond = hand
            .actuated
            .iter()
            .map(|&ji| {
                let start = hand.joints[ji].child;
                (0..groups.len())
                    .filter(|&g| {
                        let mut l = groups[g].root_link;
                        loop {
                            if l == start {
                                return true;
                            }
                            if l == hand.root || parent_of[l] == usize::MAX {
                                return false;
                            }
                            l = parent_of[l];
                        }
                    })
                    .collect()
            })
            .collect();

        Ok(Self {
            hand,
            settings: settings.clone(),
            hull,
            world,
            object_collider,
            groups,
            link_group,
            joints,
            beyond,
        })
    }

    /// The object's convex hull (object frame).
    pub fn hull(&self) -> &ConvexHull {
        &self.hull
    }

    /// Puts the hand, open at `open` (joint angles), at `base_pose` (hand
    /// frame → object frame).
    fn reset(&mut self, base_pose: &Isometry3<f32>, open: &[f32]) {
        let poses = self.hand.link_poses(open);
        for g in &self.groups {
            let pose = base_pose * poses[g.root_link];
            let body = &mut self.world.bodies[g.body];
            body.set_position(isometry_to_parry(&pose), true);
            body.set_linvel(rapier3d::math::Vector::ZERO, true);
            body.set_angvel(rapier3d::math::Vector::ZERO, true);
        }
    }

    /// Every link's frame → object frame, read from the bodies.
    fn current_link_poses(&self) -> Vec<Isometry3<f32>> {
        self.link_group
            .iter()
            .map(|&(g, offset)| {
                parry_to_isometry(self.world.bodies[self.groups[g].body].position()) * offset
            })
            .collect()
    }

    /// The actuated joint angles (radians) implied by link poses.
    fn joint_angles(&self, poses: &[Isometry3<f32>]) -> Vec<f32> {
        self.hand
            .actuated
            .iter()
            .map(|&ji| {
                let j = &self.hand.joints[ji];
                let JointKind::Revolute { axis, .. } = j.kind else {
                    unreachable!("actuated joints are revolute")
                };
                let relative = (poses[j.parent] * j.origin).inverse() * poses[j.child];
                let q = relative.rotation.quaternion();
                2.0 * q.imag().dot(&axis.into_inner()).atan2(q.w)
            })
            .collect()
    }

    fn close(&mut self, open: &[f32]) {
        // "5 maximal joint updates": every joint is driven at the speed that
        // covers its whole range (open → upper limit) in `steps` steps;
        // contacts and the limits stop it.
        let closed = self.hand.closed_angles();
        let steps = self.settings.steps.max(1);
        let duration = steps as f32 * self.settings.dt;
        let velocities: Vec<f32> = open
            .iter()
            .zip(&closed)
            .map(|(o, c)| (c - o) / duration)
            .collect();
        self.drive(&velocities, steps);
        if self.settings.settle_steps > 0 {
            self.drive(&vec![0.0; velocities.len()], self.settings.settle_steps);
        }
    }

    /// Runs `steps` joint updates with every joint's velocity motor set to
    /// `velocities` (rad/s, joint-angle order).
    fn drive(&mut self, velocities: &[f32], steps: u32) {
        let (gain, max_torque) = (self.settings.motor_gain, self.settings.motor_max_torque);
        for (&h, &v) in self.joints.iter().zip(velocities) {
            let data = &mut self
                .world
                .impulse_joints
                .get_mut(h, true)
                .expect("hand joint")
                .data;
            data.set_motor_velocity(JointAxis::AngX, v, gain);
            data.set_motor_max_force(JointAxis::AngX, max_torque);
        }
        for _ in 0..steps * self.settings.substeps.max(1) {
            self.world.step();
        }
    }

    /// Performs `action`: placement, reset, closing, read-out.
    /// The 4 sensor poses (sensor → object frame) of each of the paper's
    /// 50 grasps, in action order: 200 views of the object.
    pub fn sensor_poses_of_every_action(&mut self) -> Vec<Isometry3<f32>> {
        activetouch_geometry::actions::paper_actions()
            .iter()
            .flat_map(|a| self.grasp(a).sensor_poses)
            .collect()
    }

    /// [`sensor_poses_of_every_action`](Self::sensor_poses_of_every_action)
    /// of `object` (named `name`) grasped with the default settings: the
    /// 200 sensor views the renderers' benches and tests look through.
    pub fn default_sensor_views(
        hand: &HandModel,
        object: &TriMesh,
        name: &str,
    ) -> Result<Vec<Isometry3<f32>>, MeshError> {
        let mut world = GraspWorld::new(
            hand,
            object,
            &MeshSource::generated(name),
            &GraspSettings::default(),
        )?;
        Ok(world.sensor_poses_of_every_action())
    }

    pub fn grasp(&mut self, action: &Action) -> GraspRecord {
        let hand = self.hand;
        let Some(placement) = place_hand(
            hand,
            &self.hull,
            action,
            self.settings.standoff,
            self.settings.aim,
        ) else {
            let open = hand.open_angles();
            let poses = hand.link_poses(&open);
            return GraspRecord {
                action: action.index,
                placement: None,
                base_pose: Isometry3::identity(),
                backoff: 0.0,
                open_pose: 0,
                joint_angles: open,
                sensor_poses: hand.sensors.map(|s| poses[s]),
                link_poses: poses,
                physics_contact: [false; FINGER_COUNT],
                fingers: [FingerOutcome::NoIntersection; FINGER_COUNT],
            };
        };
        let (base_pose, backoff, open, open_pose) = self.clear_start(&placement);
        let (link_poses, joint_angles, physics_contact) = match self.settings.closing {
            Closing::Kinematic => {
                let angles = self.close_kinematic(&base_pose, &open);
                let poses: Vec<Isometry3<f32>> = self
                    .hand
                    .link_poses(&angles)
                    .iter()
                    .map(|p| base_pose * p)
                    .collect();
                // In contact: within a millimetre (the bisection leaves the
                // links a fraction of an increment short of the surface).
                let contact = self.distal_near(&poses, 1e-3);
                // The bodies follow, so `hand_colliders` shows this grasp.
                for g in &self.groups {
                    let body = &mut self.world.bodies[g.body];
                    body.set_position(isometry_to_parry(&poses[g.root_link]), true);
                }
                (poses, angles, contact)
            }
            Closing::Dynamic => {
                self.reset(&base_pose, &open);
                self.close(&open);
                let link_poses = self.current_link_poses();
                let joint_angles = self.joint_angles(&link_poses);
                let physics_contact = [0, 1, 2, 3].map(|f| {
                    let distal = self.link_group[hand.sensors[f]].0;
                    self.groups[distal].colliders.iter().any(|&c| {
                        self.world
                            .narrow_phase
                            .contact_pair(self.object_collider, c)
                            .is_some_and(|p| p.has_any_active_contact())
                    })
                });
                (link_poses, joint_angles, physics_contact)
            }
        };
        let fingers = physics_contact.map(|t| {
            if t {
                FingerOutcome::Touch
            } else {
                FingerOutcome::NoTouch
            }
        });
        GraspRecord {
            action: action.index,
            placement: Some(placement),
            base_pose,
            backoff,
            open_pose,
            joint_angles,
            sensor_poses: hand.sensors.map(|s| link_poses[s]),
            link_poses,
            physics_contact,
            fingers,
        }
    }

    /// The hand's collision shapes with their poses after the last grasp
    /// (object frame), for penetration checks and visualisation. Each pose
    /// is its body's times the collider's offset: rapier moves a collider
    /// to its body only at the next physics step, and the kinematic closing
    /// sets the bodies without stepping.
    pub fn hand_colliders(&self) -> Vec<(usize, &dyn parry3d::shape::Shape, Isometry3<f32>)> {
        let mut out = Vec::new();
        for (g, group) in self.groups.iter().enumerate() {
            for &c in &group.colliders {
                let col = &self.world.colliders[c];
                let pose = match (col.parent(), col.position_wrt_parent()) {
                    (Some(body), Some(offset)) => *self.world.bodies[body].position() * *offset,
                    _ => *col.position(),
                };
                out.push((g, col.shape(), parry_to_isometry(&pose)));
            }
        }
        out
    }

    /// How deep each of the hand's colliders is inside `object` (metres;
    /// the object as an unoriented parry mesh of its triangles) after the
    /// last grasp, group by group ([`Self::hand_colliders`] order): the
    /// contact depth of a collider that intersects the surface, the
    /// distance to the surface of one wholly inside it (its centre inside
    /// the closed mesh), else 0. (parry's `contact` of a shape that only
    /// touches a triangle reports spurious depths of millimetres, so it is
    /// read only for shapes that intersect.)
    pub fn link_penetrations(&self, object: &parry3d::shape::TriMesh) -> Vec<(usize, f32)> {
        use parry3d::math::Pose;
        use parry3d::query::PointQuery;
        self.hand_colliders()
            .into_iter()
            .map(|(g, shape, pose)| {
                let p = isometry_to_parry(&pose);
                let intersecting =
                    parry3d::query::intersection_test(&p, shape, &Pose::IDENTITY, object)
                        .is_ok_and(|i| i.intersecting);
                let depth = if intersecting {
                    parry3d::query::contact(&p, shape, &Pose::IDENTITY, object, 0.0)
                        .ok()
                        .flatten()
                        .map_or(0.0, |c| (-c.dist).max(0.0))
                } else {
                    let centre = p.translation;
                    if object.contains_local_point(centre) {
                        (object.project_local_point(centre, false).point - centre).length()
                    } else {
                        0.0
                    }
                };
                (g, depth)
            })
            .collect()
    }

    /// Name of the root link of each rigid group (group order of
    /// [`Self::hand_colliders`]).
    pub fn group_names(&self) -> Vec<&str> {
        self.groups
            .iter()
            .map(|g| self.hand.links[g.root_link].name.as_str())
            .collect()
    }

    /// Index of the rigid group of finger `f`'s distal link.
    pub fn distal_group(&self, f: usize) -> usize {
        self.link_group[self.hand.sensors[f]].0
    }
}

/// Every action on every object: one [`GraspWorld`] per object, built once
/// and reset per action (actions in index order), objects in parallel on
/// rayon's pool. Results are in object order and do not depend on the
/// thread count.
pub fn grasp_objects(
    hand: &HandModel,
    objects: &[(MeshSource, &TriMesh)],
    actions: &[Action],
    settings: &GraspSettings,
) -> Vec<Result<Vec<GraspRecord>, MeshError>> {
    use rayon::prelude::*;
    objects
        .par_iter()
        .map(|(source, mesh)| {
            let mut world = GraspWorld::new(hand, mesh, source, settings)?;
            Ok(actions.iter().map(|a| world.grasp(a)).collect())
        })
        .collect()
}
