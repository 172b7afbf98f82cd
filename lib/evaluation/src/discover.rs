//! Finding a folder's runs: every report.json below it, by kind
//! (reconstruction, policy, autoencoder, touch).

use activetouch_autoencoder::train::AeReport;
use activetouch_policies::fit::PolicyReport;
use activetouch_recon::model::Setting;
use activetouch_recon::train::ReconReport;
use activetouch_touch_cnn::train::TouchReport;
use anyhow::{Context, Result, bail};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What a run folder holds.
#[derive(Debug, Default)]
pub struct Runs {
    pub dataset: Option<PathBuf>,
    pub touch: Option<(PathBuf, TouchReport)>,
    pub recon: BTreeMap<Setting, (PathBuf, ReconReport)>,
    /// Reconstruction runs blind to touches, by setting.
    pub blind: BTreeMap<Setting, (PathBuf, ReconReport)>,
    pub autoencoders: BTreeMap<Setting, (PathBuf, AeReport)>,
    pub policies: Vec<(PathBuf, PolicyReport)>,
    /// Run folders left out (with [`Incomplete::LeaveOut`]), each with why.
    pub left_out: Vec<LeftOut>,
}

/// A run folder the report leaves out, and why.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct LeftOut {
    /// The run folder.
    pub folder: PathBuf,
    /// Why it was left out.
    pub problem: String,
}

/// What to do with a run folder whose report is missing or unreadable.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Incomplete {
    /// Refuse the evaluation, naming every such folder (the default: a
    /// table that silently lost a run is worse than no table).
    #[default]
    Refuse,
    /// Leave them out, each named on stderr and in the report.
    LeaveOut,
}

pub(crate) fn read_json(path: &Path) -> Option<serde_json::Value> {
    serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()
}

/// A folder's `report.json` as JSON, or why it cannot be read.
fn read_report(path: &Path) -> std::result::Result<serde_json::Value, String> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            "it has no report.json: the run did not finish (run its trainer again with --resume)"
                .to_string()
        } else {
            format!("cannot read {}: {e}", path.display())
        }
    })?;
    serde_json::from_str(&text).map_err(|e| format!("{}: not valid JSON: {e}", path.display()))
}

/// Finds the dataset and the runs in `dir` (its sub-folders, and a
/// `best` grid link's target once). The dataset is the sub-folder that
/// holds a dataset manifest, else the one the reconstruction runs name. A sub-folder is a run when it holds a
/// `config.toml` or a `report.json`; one whose report is missing or not a
/// trainer's report is refused or left out as `incomplete` says (other
/// folders, the report's own among them, are not runs).
pub fn discover(dir: &Path, incomplete: Incomplete) -> Result<Runs> {
    if !dir.is_dir() {
        bail!("{}: no such run folder", dir.display());
    }
    let mut runs = Runs::default();
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot read {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    entries.sort();
    let mut problems = Vec::new();
    for path in entries {
        if path.join("manifest.json").is_file() {
            match read_json(&path.join("manifest.json")) {
                Some(m) if m["format"] == "activetouch-dataset" => {
                    runs.dataset = Some(path);
                }
                _ => problems.push(LeftOut {
                    folder: path.clone(),
                    problem: "its manifest.json is not a dataset manifest (damaged? `gen-dataset \
                              manifest` writes it again)"
                        .into(),
                }),
            }
            continue;
        }
        if !path.join("config.toml").is_file() && !path.join("report.json").exists() {
            continue;
        }
        if let Err(problem) = add_run(&mut runs, &path) {
            problems.push(LeftOut {
                folder: path,
                problem,
            });
        }
    }
    if runs.dataset.is_none() {
        runs.dataset = dataset_of_runs(&runs);
    }
    if !problems.is_empty() {
        match incomplete {
            Incomplete::Refuse => {
                let list: Vec<String> = problems
                    .iter()
                    .map(|p| format!("  {}: {}", p.folder.display(), p.problem))
                    .collect();
                bail!(
                    "{}: {} run folder{} cannot be read, and a table needs each:\n{}\n(finish or \
                     remove them, or pass --leave-out-incomplete to report without them)",
                    dir.display(),
                    problems.len(),
                    if problems.len() == 1 { "" } else { "s" },
                    list.join("\n")
                );
            }
            Incomplete::LeaveOut => runs.left_out = problems,
        }
    }
    Ok(runs)
}

/// Where no sub-folder is a dataset: the dataset the reconstruction runs
/// trained on (each run's config names it relative to the run), where
/// there is one.
fn dataset_of_runs(runs: &Runs) -> Option<PathBuf> {
    use activetouch_training::run::TrainerConfig;
    runs.recon
        .values()
        .chain(runs.blind.values())
        .filter_map(|(folder, _)| activetouch_recon::train::ReconConfig::from_run(folder).ok())
        .map(|config| config.dataset)
        .find(|dataset| dataset.join("manifest.json").is_file())
}

/// Reads the run folder `path`'s report into `runs`, by its kind; why not.
fn add_run(runs: &mut Runs, path: &Path) -> std::result::Result<(), String> {
    let report = read_report(&path.join("report.json"))?;
    let bad = |kind: &str, e: serde_json::Error| {
        format!(
            "{}: not a {kind} report: {e}",
            path.join("report.json").display()
        )
    };
    if report.get("policy").is_some() && report.get("test").is_some() {
        let r: PolicyReport = serde_json::from_value(report).map_err(|e| bad("policy", e))?;
        runs.policies.push((path.to_path_buf(), r));
    } else if report["test"].get("chamfer_by_grasps").is_some() {
        let r: AeReport = serde_json::from_value(report).map_err(|e| bad("autoencoder", e))?;
        runs.autoencoders.insert(r.setting, (path.to_path_buf(), r));
    } else if report.get("setting").is_some() {
        let r: ReconReport =
            serde_json::from_value(report).map_err(|e| bad("reconstruction", e))?;
        let runs_of = if r.touch_blind {
            &mut runs.blind
        } else {
            &mut runs.recon
        };
        runs_of.insert(r.setting, (path.to_path_buf(), r));
    } else if report.get("train_touches").is_some() {
        let r: TouchReport = serde_json::from_value(report).map_err(|e| bad("touch", e))?;
        runs.touch = Some((path.to_path_buf(), r));
    } else {
        return Err(format!(
            "{}: not the report of any trainer",
            path.join("report.json").display()
        ));
    }
    Ok(())
}
