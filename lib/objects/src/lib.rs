//! Object sources of activetouch: the procedural CAD-like generator (the
//! embedded default, see [`procedural`]) and folders of the user's own meshes
//! (see [`folder`]). Both yield closed meshes normalised to a longest side of
//! 0.5 m with about 500 vertices, as the appendix's objects.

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
