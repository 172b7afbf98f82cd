//! Conversions from our types (nalgebra poses, meshes, hand links) to
//! Foxglove's messages. Units are metres; frames are named by the caller.

use activetouch_geometry::TriMesh;
use activetouch_simulation::hand::{HandModel, LinkGeometry};
use foxglove::schemas::{
    Color, CubePrimitive, FrameTransform, Point3, Pose, Quaternion, SpherePrimitive, Timestamp,
    TriangleListPrimitive, Vector3,
};
use nalgebra::Isometry3;

pub fn timestamp(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

pub fn vector3(v: &nalgebra::Vector3<f32>) -> Vector3 {
    Vector3 {
        x: v.x as f64,
        y: v.y as f64,
        z: v.z as f64,
    }
}

pub fn quaternion(q: &nalgebra::UnitQuaternion<f32>) -> Quaternion {
    Quaternion {
        x: q.i as f64,
        y: q.j as f64,
        z: q.k as f64,
        w: q.w as f64,
    }
}

pub fn pose(iso: &Isometry3<f32>) -> Pose {
    Pose {
        position: Some(vector3(&iso.translation.vector)),
        orientation: Some(quaternion(&iso.rotation)),
    }
}

/// `child` frame → `parent` frame at `ns`.
pub fn frame_transform(parent: &str, child: &str, iso: &Isometry3<f32>, ns: u64) -> FrameTransform {
    FrameTransform {
        timestamp: Some(timestamp(ns)),
        parent_frame_id: parent.to_string(),
        child_frame_id: child.to_string(),
        translation: Some(vector3(&iso.translation.vector)),
        rotation: Some(quaternion(&iso.rotation)),
    }
}

pub fn color(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

/// A mesh as an indexed triangle list (its own frame).
pub fn triangle_list(mesh: &TriMesh, color: Color) -> TriangleListPrimitive {
    TriangleListPrimitive {
        pose: Some(pose(&Isometry3::identity())),
        points: mesh
            .positions
            .iter()
            .map(|p| Point3 {
                x: p[0] as f64,
                y: p[1] as f64,
                z: p[2] as f64,
            })
            .collect(),
        color: Some(color),
        colors: Vec::new(),
        indices: mesh.triangles.iter().flatten().copied().collect(),
    }
}

/// The hand's collision boxes and spheres, placed by `link_poses` (link
/// frame → the scene's frame).
pub fn hand_primitives(
    hand: &HandModel,
    link_poses: &[Isometry3<f32>],
    color: Color,
) -> (Vec<CubePrimitive>, Vec<SpherePrimitive>) {
    let mut cubes = Vec::new();
    let mut spheres = Vec::new();
    for (l, link) in hand.links.iter().enumerate() {
        for shape in &link.shapes {
            let p = link_poses[l] * shape.pose;
            match shape.geometry {
                LinkGeometry::Box { half_extents } => cubes.push(CubePrimitive {
                    pose: Some(pose(&p)),
                    size: Some(vector3(&(half_extents * 2.0))),
                    color: Some(color),
                }),
                LinkGeometry::Sphere { radius } => spheres.push(SpherePrimitive {
                    pose: Some(pose(&p)),
                    size: Some(vector3(&nalgebra::Vector3::repeat(2.0 * radius))),
                    color: Some(color),
                }),
                // Cylinders and capsules drawn as their bounding boxes.
                LinkGeometry::Cylinder {
                    radius,
                    half_length,
                }
                | LinkGeometry::Capsule {
                    radius,
                    half_length,
                } => cubes.push(CubePrimitive {
                    pose: Some(pose(&p)),
                    size: Some(vector3(&nalgebra::Vector3::new(
                        2.0 * radius,
                        2.0 * radius,
                        2.0 * half_length,
                    ))),
                    color: Some(color),
                }),
            }
        }
    }
    (cubes, spheres)
}
