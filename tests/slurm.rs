//! The cluster guide runs for real: a single-node Slurm cluster on this
//! machine runs the guide's array job (tools/slurm/) for the quickstart
//! recipe in 4 shards, the merge as a job that depends on the array, and
//! the dataset it makes is byte-identical to one process's
//! (tests/slurm/cluster.sh). `#[ignore]`d: it needs root and Debian's
//! `slurm-wlm`, which `.ci/run` installs.

use std::process::Command;

#[path = "support/cli.rs"]
mod cli;

#[test]
#[ignore = "needs root and slurm-wlm (slurmctld, slurmd, munge): .ci/run installs them"]
fn the_guides_array_job_makes_the_dataset_one_process_makes() {
    let work = tempfile::tempdir().unwrap();
    let text = cli::run_ok(
        Command::new("bash")
            .arg(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/tests/slurm/cluster.sh"
            ))
            .arg(env!("CARGO_BIN_EXE_gen-dataset"))
            .arg(work.path()),
    );
    println!("{text}");
    assert!(text.contains("identical:"), "{text}");
}
