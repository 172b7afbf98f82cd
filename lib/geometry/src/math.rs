//! The one place where math types meet: our meshes store `[f32; 3]`, our
//! poses are nalgebra types (metres, radians), and parry/rapier 0.3x speak
//! glam through `parry3d::math`. Convert only through these functions.

use nalgebra::{Point3, Vector3};
use parry3d::math::Vector as ParryVector;

use crate::point::Point;

/// `[f32; 3]` → parry's vector.
#[inline]
pub fn to_parry(p: Point) -> ParryVector {
    ParryVector::new(p[0], p[1], p[2])
}

/// parry's vector → `[f32; 3]`.
#[inline]
pub fn from_parry(v: ParryVector) -> Point {
    [v.x, v.y, v.z]
}

/// nalgebra point → parry's vector.
#[inline]
pub fn point_to_parry(p: &Point3<f32>) -> ParryVector {
    ParryVector::new(p.x, p.y, p.z)
}

/// nalgebra vector → parry's vector.
#[inline]
pub fn vector_to_parry(v: &Vector3<f32>) -> ParryVector {
    ParryVector::new(v.x, v.y, v.z)
}

/// parry's vector → nalgebra point.
#[inline]
pub fn parry_to_point(v: ParryVector) -> Point3<f32> {
    Point3::new(v.x, v.y, v.z)
}

/// parry's vector → nalgebra vector.
#[inline]
pub fn parry_to_vector(v: ParryVector) -> Vector3<f32> {
    Vector3::new(v.x, v.y, v.z)
}

/// nalgebra isometry → parry's pose.
#[inline]
pub fn isometry_to_parry(iso: &nalgebra::Isometry3<f32>) -> parry3d::math::Pose {
    let q = iso.rotation;
    parry3d::math::Pose::from_parts(
        vector_to_parry(&iso.translation.vector),
        parry3d::math::Rot3::from_xyzw(q.i, q.j, q.k, q.w),
    )
}

/// parry's pose → nalgebra isometry.
#[inline]
pub fn parry_to_isometry(pose: &parry3d::math::Pose) -> nalgebra::Isometry3<f32> {
    let r = pose.rotation;
    nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::from(parry_to_vector(pose.translation)),
        nalgebra::UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(r.w, r.x, r.y, r.z)),
    )
}
