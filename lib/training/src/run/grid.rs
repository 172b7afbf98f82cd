//! Grid search over a trainer's hyper-parameters: one run folder per
//! combination, the best linked.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

/// Grid search (appendix): one run folder per combination under `out`
/// (named by `name`), each trained by `train`, which returns the run's
/// best validation loss; writes `out/grid.tsv` (best first) and links
/// `out/best` to the best run. Returns the best run and its loss.
pub fn run_grid<T>(
    out: &Path,
    combinations: &[T],
    name: impl Fn(&T) -> String,
    mut train: impl FnMut(&T, &Path) -> Result<f64>,
    progress: &dyn Fn(&str),
) -> Result<(PathBuf, f64)> {
    if combinations.is_empty() {
        bail!("the grid is empty");
    }
    let mut results = Vec::new();
    for c in combinations {
        let dir = out.join(name(c));
        progress(&format!("grid run {}", dir.display()));
        results.push((train(c, &dir)?, dir));
    }
    results.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut summary = String::from("validation_loss\trun\n");
    for (loss, dir) in &results {
        summary.push_str(&format!("{loss:.6e}\t{}\n", dir.display()));
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    std::fs::write(out.join("grid.tsv"), &summary)
        .with_context(|| format!("cannot write {}", out.join("grid.tsv").display()))?;
    let (best_loss, best) = results.swap_remove(0);
    let link = out.join("best");
    let _ = std::fs::remove_file(&link);
    #[cfg(unix)]
    std::os::unix::fs::symlink(best.file_name().expect("a run folder name"), &link)
        .with_context(|| format!("cannot link {}", link.display()))?;
    Ok((best, best_loss))
}
