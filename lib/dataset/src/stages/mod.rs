//! The stages of `gen-dataset`, each reading only the outputs of earlier ones.

pub mod generate;
pub mod grasp_viewer;
pub mod inspect;
pub mod preview;
pub mod read_bench;
