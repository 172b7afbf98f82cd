//! What the end-to-end tests share: the tools as commands, recipes written
//! into a folder, and runs that must succeed (a failure shows the tool's
//! output).
#![allow(dead_code)] // each test file uses a part

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn gen_dataset() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gen-dataset"))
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

/// `gen-dataset --recipe RECIPE --out OUT EXTRA…`, which must succeed.
pub fn generate(recipe: &Path, out: &Path, extra: &[&str]) -> Output {
    let result = gen_dataset()
        .arg("--recipe")
        .arg(recipe)
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .unwrap();
    ok(&result);
    result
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
