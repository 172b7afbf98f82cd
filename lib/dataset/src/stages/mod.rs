//! The stages of `gen-dataset`, each reading only the outputs of earlier ones.

pub mod objects;
