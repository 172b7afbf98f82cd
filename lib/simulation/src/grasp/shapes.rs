//! The hand links' collision shapes as rapier shapes, and their volumes
//! (from which the links' masses follow).

use crate::hand::LinkGeometry;
use nalgebra::{Isometry3, Vector3};
use rapier3d::prelude::*;

#[allow(unused_imports)]
use super::*;

/// The rapier shape of a URDF geometry, and the rotation from the rapier
/// shape's frame to the URDF shape frame (rapier's cylinder runs along y,
/// URDF's along z).
pub fn link_shape(geometry: &LinkGeometry) -> (SharedShape, Isometry3<f32>) {
    match *geometry {
        LinkGeometry::Box { half_extents: h } => {
            (SharedShape::cuboid(h.x, h.y, h.z), Isometry3::identity())
        }
        LinkGeometry::Sphere { radius } => (SharedShape::ball(radius), Isometry3::identity()),
        LinkGeometry::Cylinder {
            radius,
            half_length,
        } => (
            SharedShape::cylinder(half_length, radius),
            Isometry3::rotation(Vector3::x() * std::f32::consts::FRAC_PI_2),
        ),
        LinkGeometry::Capsule {
            radius,
            half_length,
        } => (
            SharedShape::capsule_z(half_length, radius),
            Isometry3::identity(),
        ),
    }
}

pub(crate) fn shape_volume(geometry: &LinkGeometry) -> f32 {
    use std::f32::consts::PI;
    match *geometry {
        LinkGeometry::Box { half_extents: h } => 8.0 * h.x * h.y * h.z,
        LinkGeometry::Sphere { radius } => 4.0 / 3.0 * PI * radius.powi(3),
        LinkGeometry::Cylinder {
            radius,
            half_length,
        } => PI * radius * radius * 2.0 * half_length,
        LinkGeometry::Capsule {
            radius,
            half_length,
        } => PI * radius * radius * 2.0 * half_length + 4.0 / 3.0 * PI * radius.powi(3),
    }
}
