//! Simulation of activetouch: the URDF hand and its kinematics, hand
//! placement on the object's convex hull at one of the 50 actions
//! (`activetouch_geometry::actions`) and grasps closed in rapier
//! (appendix A.1).

pub mod grasp;
pub mod hand;
pub mod placement;
