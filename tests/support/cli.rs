//! What the end-to-end tests share: the tools as commands, recipes written
//! into a folder, and runs that must succeed (a failure shows the tool's
//! output).
#![allow(dead_code)] // each test file uses a part

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn gen_dataset() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gen-dataset"))
}

/// Runs a later stage of gen-dataset on `dataset` with the run it reads
/// (`touch-charts DATASET --touch-model RUN`, `oracle DATASET --recon
/// RUN`), which must succeed: its stdout.
pub fn gen_stage(stage: &str, dataset: &Path, run_flag: &str, run: &Path) -> String {
    run_ok(gen_dataset().arg(stage).arg(dataset).arg(run_flag).arg(run))
}

/// The text of a recipe of `count` procedural objects (every other setting
/// the default).
pub fn procedural_recipe(name: &str, seed: u64, count: usize) -> String {
    format!("name = \"{name}\"\nseed = {seed}\n[objects]\ncount = {count}\n")
}

/// [`procedural_recipe`] with `ground_truth_points` points per object and
/// one object per shard (the small recipes of the generation tests).
pub fn sharded_recipe(name: &str, seed: u64, count: usize, ground_truth_points: usize) -> String {
    procedural_recipe(name, seed, count)
        + &format!("ground_truth_points = {ground_truth_points}\n[shards]\nobjects_per_shard = 1\n")
}

/// `dir/recipe.toml` holding `body` (`dir` created).
pub fn write_recipe(dir: &Path, body: &str) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let path = dir.join("recipe.toml");
    std::fs::write(&path, body).unwrap();
    path
}

/// The stdout and stderr of a run that must have succeeded.
pub fn ok(out: &Output) -> String {
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{text}");
    text
}

/// Runs `command`, which must succeed: its stdout and stderr.
pub fn run_ok(command: &mut Command) -> String {
    ok(&command.output().unwrap())
}

/// Runs `command`, which must fail: its stderr.
pub fn run_err(command: &mut Command) -> String {
    let out = command.output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "it succeeded: {stderr}");
    stderr
}

/// `gen-dataset --recipe RECIPE --out OUT EXTRA…`.
fn generation(recipe: &Path, out: &Path, extra: &[&str]) -> Command {
    let mut command = gen_dataset();
    command
        .arg("--recipe")
        .arg(recipe)
        .arg("--out")
        .arg(out)
        .args(extra);
    command
}

/// `gen-dataset --recipe RECIPE --out OUT EXTRA…`, which must succeed.
pub fn generate(recipe: &Path, out: &Path, extra: &[&str]) -> Output {
    let result = generation(recipe, out, extra).output().unwrap();
    ok(&result);
    result
}

/// `gen-dataset --recipe RECIPE --out OUT EXTRA…`, which must fail: its
/// stderr.
pub fn generate_err(recipe: &Path, out: &Path, extra: &[&str]) -> String {
    run_err(&mut generation(recipe, out, extra))
}

/// A dataset generated for a test: its recipe file, its folder and the
/// run's output.
pub struct Generated {
    pub recipe: PathBuf,
    pub dataset: PathBuf,
    pub output: Output,
}

/// Writes `recipe_text` as `dir/recipe.toml` and generates it into
/// `dir/<folder>` with `extra` arguments (which must succeed).
pub fn generated(dir: &Path, recipe_text: &str, folder: &str, extra: &[&str]) -> Generated {
    let recipe = write_recipe(dir, recipe_text);
    let dataset = dir.join(folder);
    let output = generate(&recipe, &dataset, extra);
    Generated {
        recipe,
        dataset,
        output,
    }
}

/// Every file under `dir` (relative path, bytes), sorted.
pub fn files_under(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().to_string_lossy().into_owned();
                out.push((rel, std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}
