//! Geometry core of activetouch: the triangle mesh and its validation, mesh
//! files in and out, normalisation, simplification, surface sampling, Chamfer
//! distance and F1 scores, and convex hulls with ray casts.
//!
//! Conventions: positions are `f32` metres in the object frame; meshes wind
//! counter-clockwise seen from outside; every random choice takes an explicit
//! seed.

pub mod bounding_volume;
pub mod chamfer;
pub mod error;
pub mod extent;
pub mod hull;
pub mod io;
pub mod math;
pub mod mesh;
pub mod normalize;
pub mod point;
pub mod primitives;
pub mod rng;
pub mod sample;
pub mod simplify;

pub use bounding_volume::Aabb;
pub use error::{MeshError, MeshProblem, MeshSource};
pub use mesh::{EdgeReport, TriMesh};
