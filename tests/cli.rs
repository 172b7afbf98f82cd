//! The command line a user meets: one layout of default paths (a dataset
//! and the runs made from it share `output/<run>/`), and options that
//! would be ignored are refused.

use std::process::Command;

#[path = "support/cli.rs"]
mod cli;
use cli::*;

/// With no `--out`, gen-dataset writes `output/<recipe name>/dataset` and
/// the touch trainer its run folder beside it, `output/<recipe name>/touch`.
#[test]
fn default_paths_put_the_dataset_and_its_runs_in_one_folder() {
    let tmp = tempfile::tempdir().unwrap();
    let recipe = write_recipe(
        tmp.path(),
        "name = \"layout\"\nseed = 5\n[objects]\ncount = 2\nground_truth_points = 200\n\
         [splits]\nreconstruction_train = 1\nautoencoder_train = 0\npolicy_train = 0\n\
         validation = 1\ntest = 0\n",
    );
    run_ok(
        gen_dataset()
            .current_dir(tmp.path())
            .arg("--recipe")
            .arg(&recipe)
            .env("XDG_RUNTIME_DIR", std::env::temp_dir()),
    );
    let dataset = tmp.path().join("output/layout/dataset");
    assert!(dataset.join("manifest.json").is_file());
    let config = tmp.path().join("touch.toml");
    std::fs::write(
        &config,
        "dataset = \"output/layout/dataset\"\nchart_points = 50\nground_truth_points = 50\n\
         max_train_touches = 8\nmax_validation_touches = 4\n[fit]\nepochs = 1\nbatch_size = 4\n",
    )
    .unwrap();
    run_ok(
        Command::new(env!("CARGO_BIN_EXE_train-touch"))
            .current_dir(tmp.path())
            .arg("--config")
            .arg(&config)
            .arg("--threads")
            .arg("2"),
    );
    assert!(tmp.path().join("output/layout/touch/report.json").is_file());
}

/// `train-ae latent` reads everything from its run folder: a training
/// option given with it is refused, named, not silently ignored.
#[test]
fn options_a_subcommand_would_ignore_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let e = run_err(
        Command::new(env!("CARGO_BIN_EXE_train-ae"))
            .arg("--config")
            .arg(tmp.path().join("ae.toml"))
            .arg("latent")
            .arg(tmp.path())
            .arg("--object")
            .arg("0"),
    );
    assert!(
        e.contains("--config would be ignored"),
        "unexpected error: {e}"
    );
    let e = run_err(
        gen_dataset()
            .arg("read-bench")
            .arg(tmp.path())
            .arg("--threads")
            .arg("0"),
    );
    assert!(e.contains("--threads 0"), "unexpected error: {e}");
}
