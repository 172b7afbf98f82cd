//! Each setting's reconstruction run with its config and test objects,
//! loaded once for the report's per-object sections ([`crate::baselines`],
//! [`crate::predictions`]).

use activetouch_shards::Split;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use activetouch_recon::data::ObjectData;
use activetouch_recon::model::Setting;
use activetouch_recon::train::{ReconConfig, ReconEvaluation, ReconReport, load_split};
use activetouch_shards::Dataset;
use activetouch_training::run::TrainerConfig;
use anyhow::{Context, Result};

/// A tested reconstruction run and the test objects as its model sees them.
pub struct TestSet<'a> {
    pub setting: Setting,
    pub folder: &'a Path,
    pub test: &'a ReconEvaluation,
    pub config: ReconConfig,
    pub objects: Vec<ObjectData>,
}

/// The test sets of the runs in `recon` that have a test evaluation.
pub fn test_sets<'a>(
    data: &Dataset,
    recon: &'a BTreeMap<Setting, (PathBuf, ReconReport)>,
) -> Result<Vec<TestSet<'a>>> {
    recon
        .iter()
        .filter_map(|(setting, (folder, report))| {
            report.test.as_ref().map(|test| (setting, folder, test))
        })
        .map(|(setting, folder, test)| {
            let config = ReconConfig::from_run(folder)
                .with_context(|| format!("{}: the run's config", folder.display()))?;
            let objects = load_split(&config, data, Split::Test, config.max_test_objects)?;
            Ok(TestSet {
                setting: *setting,
                folder,
                test,
                config,
                objects,
            })
        })
        .collect()
}
