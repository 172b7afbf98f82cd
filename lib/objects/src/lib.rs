//! Object sources of activetouch: the procedural CAD-like generator (the
//! embedded default, see [`procedural`]) and folders of the user's own meshes
//! (see [`folder`]). Both yield closed meshes of about 500 vertices, as the
//! appendix's objects, normalised to a longest side of 1/3.1 ≈ 0.3226 m by
//! default, as the authors' release made them (the appendix says 0.5 m).

pub mod folder;
pub mod generate;
pub mod mesher;
pub mod procedural;
pub mod source;

pub use generate::{
    ProceduralObject, ProceduralSettings, generate_object, generate_object_of_family,
};
pub use procedural::Family;
pub use source::{Object, ObjectCatalog, ObjectError, ObjectOrigin, ObjectsConfig, SourceKind};
