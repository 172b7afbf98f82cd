//! Simulation of activetouch: the URDF hand and its kinematics, the 50
//! actions, hand placement on the object's convex hull and grasps closed in
//! rapier (appendix A.1).

pub mod actions;
pub mod grasp;
pub mod hand;
pub mod placement;
