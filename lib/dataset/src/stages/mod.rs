//! The stages of `gen-dataset`, each reading only the outputs of earlier ones.

pub mod grasp_viewer;
pub mod objects;
pub mod preview;
