//! Dataset recipes and the stages of `gen-dataset`.
//!
//! A recipe (TOML, under `datasets/`) describes a whole dataset: its name,
//! its seed and one table per stage. Each stage reads only what earlier
//! stages wrote and writes its own output.

pub mod figures;
pub mod recipe;
pub mod sensing;
pub mod splits;
pub mod stages;

pub use recipe::{LoadedRecipe, Recipe, RecipeError};
