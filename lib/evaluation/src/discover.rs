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
}

pub(crate) fn read_json(path: &Path) -> Option<serde_json::Value> {
    serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()
}

/// Finds the dataset and the runs in `dir` (its sub-folders, and a
/// `best` grid link's target once).
pub fn discover(dir: &Path) -> Result<Runs> {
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
    for path in entries {
        if let Some(m) = read_json(&path.join("manifest.json"))
            && m["format"] == "activetouch-dataset"
        {
            runs.dataset = Some(path);
            continue;
        }
        let Some(report) = read_json(&path.join("report.json")) else {
            continue;
        };
        if report.get("policy").is_some() && report.get("test").is_some() {
            let r: PolicyReport = serde_json::from_value(report)
                .with_context(|| format!("{}: not a policy report", path.display()))?;
            runs.policies.push((path, r));
        } else if report["test"].get("chamfer_by_grasps").is_some() {
            let r: AeReport = serde_json::from_value(report)
                .with_context(|| format!("{}: not an autoencoder report", path.display()))?;
            runs.autoencoders.insert(r.setting, (path, r));
        } else if report.get("setting").is_some() {
            let r: ReconReport = serde_json::from_value(report)
                .with_context(|| format!("{}: not a reconstruction report", path.display()))?;
            let runs_of = if r.touch_blind {
                &mut runs.blind
            } else {
                &mut runs.recon
            };
            runs_of.insert(r.setting, (path, r));
        } else if report.get("train_touches").is_some() {
            let r: TouchReport = serde_json::from_value(report)
                .with_context(|| format!("{}: not a touch report", path.display()))?;
            runs.touch = Some((path, r));
        }
    }
    Ok(runs)
}
