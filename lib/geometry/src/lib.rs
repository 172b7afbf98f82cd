//! Geometry core of activetouch: the triangle mesh and its validation, mesh
//! files in and out, normalisation, simplification, surface sampling, Chamfer
//! distance and F1 scores, and convex hulls with ray casts; and the
//! protocol's fixed geometry (appendix A.1, C.1): the 50 action directions
//! around an object (`actions`) and the touch chart's template (`chart`),
//! which the simulator, the touch CNN, the reconstruction model and the
//! evaluation share without depending on one another.
//!
//! Conventions: positions are `f32` metres in the object frame; meshes wind
//! counter-clockwise seen from outside; every random choice takes an explicit
//! seed.

pub mod actions;
pub mod bounding_volume;
pub mod chamfer;
pub mod chart;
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
