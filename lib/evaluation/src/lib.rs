//! `evaluate --run DIR`: the paper's tables and figures from a folder of
//! trained runs and a dataset, on the test split. Every number comes from
//! what the stages and trainers wrote (their `report.json` files and the
//! oracle stages' shards); the figures that need a model (Figure 4) load
//! the reconstruction run's weights. Writes `DIR/report/report.md`,
//! `results.json` (every number of the report) and the PNGs.
//!
//! A run folder is discovered by what it holds: a dataset (`manifest.json`
//! of format `activetouch-dataset`), a touch run (`report.json` with
//! `test_loss`), reconstruction runs (`setting` and `chamfer_by_actions`),
//! autoencoder runs (`chamfer_by_grasps`) and policy runs (`policy` and a
//! test row); several policy runs of one policy and setting (different
//! seeds) give a mean ± std. A run folder (one with a `config.toml` or a
//! `report.json`) whose report is missing or unreadable is refused, naming
//! it, or with [`Incomplete::LeaveOut`] left out and listed in the report:
//! a table never loses a run in silence.

pub mod baselines;
pub mod figures;
pub mod predictions;
pub mod test_sets;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use activetouch_policies::fit::PolicyReport;
use activetouch_policies::policy::PolicyKind;
use activetouch_recon::model::Setting;
use activetouch_shards::Dataset;
use activetouch_training::burn::tensor::Device;
use activetouch_training::run::durable;
use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

mod discover;
pub use discover::*;

mod statistics;
pub use statistics::*;

mod tables;
pub use tables::*;

/// One cell of the policy table: a policy in a setting over seeds.
#[derive(Clone, Debug, Serialize, Deserialize, schemars::JsonSchema)]
pub struct PolicyCell {
    /// The setting.
    pub setting: Setting,
    /// The policy.
    pub policy: PolicyKind,
    /// Final CD after 5 actions as % of the initial CD, per run (seed).
    pub runs: Vec<f64>,
    /// Mean of `runs`.
    pub mean: f64,
    /// Sample standard deviation over runs (0 for one run).
    pub std: f64,
    /// Mean CD (m²) after 0..=5 actions, averaged over runs.
    pub chamfer: Vec<f64>,
    /// Test objects per run.
    pub objects: usize,
    /// Half-width of the 95% confidence interval of `mean` over test
    /// objects (see [`confidence`]); `None` without per-object episodes.
    #[serde(default)]
    pub ci95: Option<f64>,
    /// The paired comparison with Random on the same test objects
    /// (points of % of the initial CD after 5 actions, this − Random).
    #[serde(default)]
    pub vs_random: Option<PairedDifference>,
}

/// A mean over test objects of paired per-object differences, with the
/// half-width of its 95% confidence interval.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct PairedDifference {
    /// Mean over objects of the per-object difference.
    pub mean_diff: f64,
    /// Half-width of its 95% confidence interval.
    pub ci95: f64,
    /// Objects paired.
    pub objects: usize,
}

/// Every number of the report.
#[derive(Clone, Debug, Default, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Results {
    /// The folder evaluated.
    pub run: PathBuf,
    /// The dataset its runs were trained on.
    pub dataset: Option<PathBuf>,
    /// The dataset's recipe name (its manifest's).
    #[serde(default)]
    pub recipe_name: Option<String>,
    #[serde(default)]
    /// The recipe's hash.
    pub recipe_hash: Option<String>,
    /// The activetouch version of the evaluating binary, and the git
    /// commit it was built from (`ACTIVETOUCH_COMMIT` at build time, or
    /// `git rev-parse HEAD` of the working directory when evaluating;
    /// "+dirty" when that tree had uncommitted changes).
    #[serde(default)]
    pub tool_version: String,
    #[serde(default)]
    /// The git commit of the runs' binaries, when they recorded one.
    pub commit: Option<String>,
    /// Touch CNN test CD (m²) of the predicted charts.
    pub touch_test_chamfer: Option<f64>,
    /// Table 1: % of the initial CD after 0..=5 random actions, by setting
    /// (the paper's measure: the mean over test objects of each object's
    /// ratio).
    pub random: BTreeMap<Setting, Vec<f64>>,
    /// Table 2: the same for the greedy oracle (from the oracle stage).
    pub greedy: BTreeMap<Setting, Vec<f64>>,
    /// Beside Table 1: the mean CDs (m²) after 0..=5 random actions, by
    /// setting.
    #[serde(default)]
    pub random_mean_chamfer: BTreeMap<Setting, Vec<f64>>,
    #[serde(default)]
    /// Beside Table 1: 100·mean(CD_k)/mean(CD_0) after 0..=5 random actions, by setting.
    pub random_percent_of_mean_initial: BTreeMap<Setting, Vec<f64>>,
    #[serde(default)]
    /// Beside Table 2: the greedy oracle's mean CDs (m²) after 0..=5 actions, by setting.
    pub greedy_mean_chamfer: BTreeMap<Setting, Vec<f64>>,
    #[serde(default)]
    /// The greedy oracle's 100·mean(CD_k)/mean(CD_0), by setting.
    pub greedy_percent_of_mean_initial: BTreeMap<Setting, Vec<f64>>,
    /// Against a model blind to touches (same setting, test objects and
    /// sampling seeds): the mean over test objects of CD_k(touch model) /
    /// CD_k(touch-blind model), %, after 0..=5 random actions; below 100
    /// means touches help beyond what the shape prior alone gives.
    #[serde(default)]
    pub touch_vs_blind: BTreeMap<Setting, Vec<f64>>,
    /// Table 3's columns: F1^τ and F1^2τ (%) with vision and no touch.
    pub f1: BTreeMap<Setting, [f64; 2]>,
    /// Table 4: autoencoder CD (m²) after 0..=5 grasps, by setting.
    pub autoencoder: BTreeMap<Setting, Vec<f64>>,
    /// Beside the policy table: what the touches give without learning
    /// and the chart sphere's direct fit, by setting (see [`baselines`]).
    #[serde(default)]
    pub baselines: BTreeMap<Setting, baselines::Baselines>,
    /// Whether the predictions take the test objects' shapes, by setting
    /// (see [`predictions`]).
    #[serde(default)]
    pub shapes: BTreeMap<Setting, predictions::ShapeTaken>,
    /// Whether `report/predictions/` holds exported meshes.
    #[serde(default)]
    pub predictions_exported: bool,
    /// The policy table.
    pub policies: Vec<PolicyCell>,
    /// The PNGs written, relative to the report folder.
    pub figures: Vec<String>,
    /// Wall-clock seconds per phase of `tools/quickstart.sh`
    /// (`stage_times.tsv` of the run folder, summed over reruns), in the
    /// order the phases first ran.
    #[serde(default)]
    pub stage_seconds: Vec<(String, u64)>,
    /// Run folders left out of every table (`--leave-out-incomplete`),
    /// each with why.
    #[serde(default)]
    pub left_out: Vec<LeftOut>,
}

/// The phases of `dir/stage_times.tsv` (lines `name<TAB>seconds`), each
/// summed over reruns, in first-seen order; none if the file is absent.
pub fn stage_seconds(dir: &Path) -> Result<Vec<(String, u64)>> {
    let path = dir.join("stage_times.tsv");
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e).with_context(|| format!("cannot read {}", path.display())),
    };
    let mut out: Vec<(String, u64)> = Vec::new();
    for (i, line) in text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
    {
        let (name, seconds) = line
            .rsplit_once('\t')
            .and_then(|(n, s)| Some((n, s.trim().parse::<u64>().ok()?)))
            .with_context(|| {
                format!(
                    "{} line {}: not `phase<TAB>seconds`: {line:?}",
                    path.display(),
                    i + 1
                )
            })?;
        match out.iter_mut().find(|(n, _)| n == name) {
            Some((_, total)) => *total += seconds,
            None => out.push((name.to_string(), seconds)),
        }
    }
    Ok(out)
}

/// `git rev-parse HEAD` of the working directory, "+dirty" if `git status
/// --porcelain --untracked-files=no` lists a change; `None` outside a
/// repository or without git.
fn git_commit() -> Option<String> {
    let run = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    let head = run(&["rev-parse", "HEAD"])?;
    let dirty =
        run(&["status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| !s.is_empty());
    Some(if dirty { format!("{head}+dirty") } else { head })
}

/// Collects the numbers of `runs`.
pub fn results(dir: &Path, runs: &Runs) -> Result<Results> {
    let mut r = Results {
        run: dir.to_path_buf(),
        dataset: runs.dataset.clone(),
        touch_test_chamfer: runs.touch.as_ref().and_then(|(_, t)| t.test_loss),
        left_out: runs.left_out.clone(),
        ..Default::default()
    };
    let dataset = match &runs.dataset {
        Some(d) => Some(Dataset::open(d)?),
        None => None,
    };
    if let Some(d) = &dataset {
        r.recipe_name = Some(d.manifest().identity.recipe_name.clone());
        r.recipe_hash = Some(d.manifest().identity.recipe_hash.clone());
    }
    r.tool_version = env!("CARGO_PKG_VERSION").to_string();
    r.commit = option_env!("ACTIVETOUCH_COMMIT")
        .map(str::to_string)
        .or_else(git_commit);
    for (setting, (_, report)) in &runs.recon {
        if let Some(test) = &report.test {
            r.random.insert(*setting, test.percent_of_initial.clone());
            r.random_mean_chamfer
                .insert(*setting, test.chamfer_by_actions.clone());
            r.random_percent_of_mean_initial
                .insert(*setting, test.percent_of_mean_initial.clone());
            if let (Some(a), Some(b)) = (test.f1_tau, test.f1_2tau) {
                r.f1.insert(*setting, [a, b]);
            }
        }
        if let Some(d) = &dataset
            && d.manifest()
                .stages
                .contains_key(&format!("oracle_{setting}"))
        {
            use activetouch_geometry::chamfer::{
                mean_curve, mean_percent_of_initial, percent_of_mean_initial,
            };
            let curves = activetouch_labels::oracle::greedy_curves(
                d,
                *setting,
                activetouch_shards::Split::Test,
            )?;
            r.greedy.insert(*setting, mean_percent_of_initial(&curves));
            r.greedy_mean_chamfer.insert(*setting, mean_curve(&curves));
            r.greedy_percent_of_mean_initial
                .insert(*setting, percent_of_mean_initial(&curves));
        }
    }
    for (setting, (_, report)) in &runs.recon {
        if let (Some(touch), Some((_, blind))) = (&report.test, runs.blind.get(setting))
            && let Some(blind) = &blind.test
            && !touch.per_object.is_empty()
            && touch.per_object.len() == blind.per_object.len()
        {
            r.touch_vs_blind
                .insert(*setting, ratio_to(&touch.per_object, &blind.per_object));
        }
    }
    for (setting, (_, report)) in &runs.autoencoders {
        if let Some(test) = &report.test {
            r.autoencoder
                .insert(*setting, test.chamfer_by_grasps.clone());
        }
    }
    let mut groups: BTreeMap<(Setting, PolicyKind), Vec<&PolicyReport>> = BTreeMap::new();
    for (_, p) in &runs.policies {
        groups.entry((p.setting, p.policy)).or_default().push(p);
    }
    let finals_by_cell: BTreeMap<(Setting, PolicyKind), BTreeMap<u64, f64>> = groups
        .iter()
        .filter_map(|(k, reports)| per_object_final(reports).map(|f| (*k, f)))
        .collect();
    for ((setting, policy), reports) in groups {
        let own = finals_by_cell.get(&(setting, policy));
        let ci95 = own.map(|f| confidence(&f.values().copied().collect::<Vec<_>>()).1);
        let vs_random = match (own, finals_by_cell.get(&(setting, PolicyKind::Random))) {
            (Some(own), Some(random)) if policy != PolicyKind::Random => {
                let diffs: Vec<f64> = own
                    .iter()
                    .filter_map(|(o, v)| random.get(o).map(|r| v - r))
                    .collect();
                let (mean_diff, ci95) = confidence(&diffs);
                Some(PairedDifference {
                    mean_diff,
                    ci95,
                    objects: diffs.len(),
                })
            }
            _ => None,
        };
        let finals: Vec<f64> = reports
            .iter()
            .map(|p| p.test.percent_of_initial[activetouch_policies::policy::BUDGET])
            .collect();
        let (mean, std) = mean_std(&finals);
        let steps = reports[0].test.chamfer.len();
        let chamfer = (0..steps)
            .map(|i| reports.iter().map(|p| p.test.chamfer[i]).sum::<f64>() / reports.len() as f64)
            .collect();
        r.policies.push(PolicyCell {
            setting,
            policy,
            runs: finals,
            mean,
            std,
            chamfer,
            objects: reports[0].test.objects,
            ci95,
            vs_random,
        });
    }
    r.policies.sort_by_key(|c| {
        (
            Setting::ALL.iter().position(|s| *s == c.setting),
            PolicyKind::TABLE_ORDER.iter().position(|p| *p == c.policy),
        )
    });
    Ok(r)
}

/// What [`evaluate`] computes besides what the runs report.
#[derive(Clone, Copy, Debug, Default)]
pub struct EvaluateOptions {
    /// The policy whose shapes Figure 4 shows (DDQN_l, else Oracle).
    pub figure_policy: Option<PolicyKind>,
    /// The chart sphere's direct fit of [`baselines`] (`steps = 0`: none).
    pub direct_fit: activetouch_recon::baselines::DirectFit,
    /// How many test objects' predicted meshes [`predictions`] writes.
    pub export_predictions: usize,
    /// A run folder whose report is missing or unreadable: refused, or
    /// left out and said so.
    pub incomplete: Incomplete,
}

/// Runs the whole evaluation of `dir`; returns the report folder and the
/// results.
pub fn evaluate(
    dir: &Path,
    options: EvaluateOptions,
    device: &Device,
    progress: &dyn Fn(&str),
) -> Result<(PathBuf, Results)> {
    let figure_policy = options.figure_policy;
    let runs = discover(dir, options.incomplete)?;
    for left in &runs.left_out {
        progress(&format!(
            "left out {}: {}",
            left.folder.display(),
            left.problem
        ));
    }
    if runs.recon.is_empty() && runs.policies.is_empty() {
        bail!(
            "{}: no reconstruction or policy runs found (sub-folders with a report.json)",
            dir.display()
        );
    }
    let mut r = results(dir, &runs)?;
    r.stage_seconds = stage_seconds(dir)?;
    let out = dir.join("report");
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    if let Some(dataset) = &runs.dataset {
        let data = Dataset::open(dataset)?;
        let sets = test_sets::test_sets(&data, &runs.recon)?;
        r.baselines = baselines::baselines(&data, &sets, options.direct_fit, progress)?;
        r.shapes = predictions::predictions(
            &out,
            &data,
            &sets,
            options.export_predictions,
            device,
            progress,
        )?;
        r.predictions_exported = options.export_predictions > 0 && !r.shapes.is_empty();
    }
    r.figures = figures::write_all(&out, &runs, &r, figure_policy, device)?;
    durable::write_file(
        &out.join("results.json"),
        serde_json::to_string_pretty(&r)?.as_bytes(),
    )?;
    durable::write_file(&out.join("report.md"), markdown(&r).as_bytes())?;
    Ok((out, r))
}

#[cfg(test)]
mod tests;
