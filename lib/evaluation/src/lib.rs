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
//! seeds) give a mean ± std.

pub mod figures;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use activetouch_learning::autoencoder::train::AeReport;
use activetouch_learning::burn::tensor::Device;
use activetouch_learning::recon::train::ReconReport;
use activetouch_learning::touch_train::TouchReport;
use activetouch_policies::fit::PolicyReport;
use activetouch_shards::Dataset;
use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

/// The settings in the paper's order.
pub const SETTINGS: [&str; 4] = ["t_p", "t_g", "vt_p", "vt_g"];

/// The policies in the paper's column order.
pub const POLICY_ORDER: [&str; 9] = [
    "Oracle",
    "Random",
    "Even",
    "MFBA",
    "LEBA",
    "NN",
    "DDQN_m",
    "DDQN_l",
    "Supervised",
];

/// What a run folder holds.
#[derive(Debug, Default)]
pub struct Runs {
    pub dataset: Option<PathBuf>,
    pub touch: Option<(PathBuf, TouchReport)>,
    pub recon: BTreeMap<String, (PathBuf, ReconReport)>,
    /// Reconstruction runs blind to touches, by setting.
    pub blind: BTreeMap<String, (PathBuf, ReconReport)>,
    pub autoencoders: BTreeMap<String, (PathBuf, AeReport)>,
    pub policies: Vec<(PathBuf, PolicyReport)>,
}

fn read_json(path: &Path) -> Option<serde_json::Value> {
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
            runs.autoencoders
                .insert(r.setting.name().to_string(), (path, r));
        } else if report.get("setting").is_some() {
            let r: ReconReport = serde_json::from_value(report)
                .with_context(|| format!("{}: not a reconstruction report", path.display()))?;
            let runs_of = if r.touch_blind {
                &mut runs.blind
            } else {
                &mut runs.recon
            };
            runs_of.insert(r.setting.name().to_string(), (path, r));
        } else if report.get("train_touches").is_some() {
            let r: TouchReport = serde_json::from_value(report)
                .with_context(|| format!("{}: not a touch report", path.display()))?;
            runs.touch = Some((path, r));
        }
    }
    Ok(runs)
}

/// One cell of the policy table: a policy in a setting over seeds.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PolicyCell {
    pub setting: String,
    pub policy: String,
    /// Final CD after 5 actions as % of the initial CD, per run (seed).
    pub runs: Vec<f64>,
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
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PairedDifference {
    pub mean_diff: f64,
    pub ci95: f64,
    pub objects: usize,
}

/// Two-sided 97.5% quantile of Student's t with `df` degrees of freedom
/// (exact table up to 30, then the normal approximation's expansion).
pub fn t_quantile_975(df: usize) -> f64 {
    const TABLE: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
        2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
        2.052, 2.048, 2.045, 2.042,
    ];
    match df {
        0 => f64::NAN,
        1..=30 => TABLE[df - 1],
        _ => {
            // Cornish-Fisher expansion around z = 1.95996.
            let z = 1.959_964f64;
            let n = df as f64;
            z + (z.powi(3) + z) / (4.0 * n)
                + (5.0 * z.powi(5) + 16.0 * z.powi(3) + 3.0 * z) / (96.0 * n * n)
        }
    }
}

/// The mean of `values` and the half-width of its 95% confidence interval,
/// t_{n−1, 0.975} · s / √n (s the sample standard deviation): the
/// interval for a mean over test objects, each object one sample.
pub fn confidence(values: &[f64]) -> (f64, f64) {
    let (mean, std) = mean_std(values);
    let n = values.len();
    if n < 2 {
        return (mean, f64::NAN);
    }
    (mean, t_quantile_975(n - 1) * std / (n as f64).sqrt())
}

/// Per test object, its CD after 5 actions as % of its initial CD,
/// averaged over the runs (seeds) of one cell: object id → %.
fn per_object_final(reports: &[&PolicyReport]) -> Option<BTreeMap<u64, f64>> {
    let mut sums: BTreeMap<u64, (f64, usize)> = BTreeMap::new();
    for p in reports {
        if p.episodes.is_empty() {
            return None;
        }
        for e in &p.episodes {
            let (Some(&first), Some(&last)) = (e.chamfer.first(), e.chamfer.last()) else {
                continue;
            };
            if first > 0.0 && first.is_finite() && last.is_finite() {
                let entry = sums.entry(e.object).or_insert((0.0, 0));
                entry.0 += 100.0 * last / first;
                entry.1 += 1;
            }
        }
    }
    Some(
        sums.into_iter()
            .map(|(o, (s, n))| (o, s / n as f64))
            .collect(),
    )
}

/// Every number of the report.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Results {
    pub run: PathBuf,
    pub dataset: Option<PathBuf>,
    /// The dataset's recipe name and hash (its manifest's).
    #[serde(default)]
    pub recipe_name: Option<String>,
    #[serde(default)]
    pub recipe_hash: Option<String>,
    /// The activetouch version of the evaluating binary, and the git
    /// commit it was built from (`ACTIVETOUCH_COMMIT` at build time, or
    /// `git rev-parse HEAD` of the working directory when evaluating;
    /// "+dirty" when that tree had uncommitted changes).
    #[serde(default)]
    pub tool_version: String,
    #[serde(default)]
    pub commit: Option<String>,
    /// Touch CNN test CD (m²) of the predicted charts.
    pub touch_test_chamfer: Option<f64>,
    /// Table 1: % of the initial CD after 0..=5 random actions, by setting
    /// (the paper's measure: the mean over test objects of each object's
    /// ratio).
    pub random: BTreeMap<String, Vec<f64>>,
    /// Table 2: the same for the greedy oracle (from the oracle stage).
    pub greedy: BTreeMap<String, Vec<f64>>,
    /// Beside Tables 1 and 2: the mean CDs (m²) after 0..=5 actions and
    /// their ratio, 100·mean(CD_k)/mean(CD_0), by setting.
    #[serde(default)]
    pub random_mean_chamfer: BTreeMap<String, Vec<f64>>,
    #[serde(default)]
    pub random_percent_of_mean_initial: BTreeMap<String, Vec<f64>>,
    #[serde(default)]
    pub greedy_mean_chamfer: BTreeMap<String, Vec<f64>>,
    #[serde(default)]
    pub greedy_percent_of_mean_initial: BTreeMap<String, Vec<f64>>,
    /// Against a model blind to touches (same setting, test objects and
    /// sampling seeds): the mean over test objects of CD_k(touch model) /
    /// CD_k(touch-blind model), %, after 0..=5 random actions; below 100
    /// means touches help beyond what the shape prior alone gives.
    #[serde(default)]
    pub touch_vs_blind: BTreeMap<String, Vec<f64>>,
    /// Table 3's columns: F1^τ and F1^2τ (%) with vision and no touch.
    pub f1: BTreeMap<String, [f64; 2]>,
    /// Table 4: autoencoder CD (m²) after 0..=5 grasps, by setting.
    pub autoencoder: BTreeMap<String, Vec<f64>>,
    /// The policy table.
    pub policies: Vec<PolicyCell>,
    /// The PNGs written, relative to the report folder.
    pub figures: Vec<String>,
    /// Wall-clock seconds per phase of `tools/quickstart.sh`
    /// (`stage_times.tsv` of the run folder, summed over reruns), in the
    /// order the phases first ran.
    #[serde(default)]
    pub stage_seconds: Vec<(String, u64)>,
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

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n.max(1.0);
    let var = if v.len() > 1 {
        v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (mean, var.sqrt())
}

/// The mean over objects of 100·a_k / b_k, k = 0..: paired per-object
/// curves of two models on the same objects.
pub fn ratio_to(a: &[Vec<f64>], b: &[Vec<f64>]) -> Vec<f64> {
    let len = a.iter().chain(b).map(|c| c.len()).min().unwrap_or(0);
    let pairs: Vec<(&Vec<f64>, &Vec<f64>)> = a
        .iter()
        .zip(b)
        .filter(|(_, y)| y.iter().take(len).all(|&v| v.is_finite() && v > 0.0))
        .collect();
    (0..len)
        .map(|k| pairs.iter().map(|(x, y)| 100.0 * x[k] / y[k]).sum::<f64>() / pairs.len() as f64)
        .collect()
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
        ..Default::default()
    };
    let dataset = match &runs.dataset {
        Some(d) => Some(Dataset::open(d)?),
        None => None,
    };
    if let Some(d) = &dataset {
        r.recipe_name = Some(d.manifest().recipe_name.clone());
        r.recipe_hash = Some(d.manifest().recipe_hash.clone());
    }
    r.tool_version = env!("CARGO_PKG_VERSION").to_string();
    r.commit = option_env!("ACTIVETOUCH_COMMIT")
        .map(str::to_string)
        .or_else(git_commit);
    for (setting, (_, report)) in &runs.recon {
        if let Some(test) = &report.test {
            r.random
                .insert(setting.clone(), test.percent_of_initial.clone());
            r.random_mean_chamfer
                .insert(setting.clone(), test.chamfer_by_actions.clone());
            r.random_percent_of_mean_initial
                .insert(setting.clone(), test.percent_of_mean_initial.clone());
            if let (Some(a), Some(b)) = (test.f1_tau, test.f1_2tau) {
                r.f1.insert(setting.clone(), [a, b]);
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
            let curves = activetouch_dataset::stages::oracle::greedy_curves(d, setting, "test")?;
            r.greedy
                .insert(setting.clone(), mean_percent_of_initial(&curves));
            r.greedy_mean_chamfer
                .insert(setting.clone(), mean_curve(&curves));
            r.greedy_percent_of_mean_initial
                .insert(setting.clone(), percent_of_mean_initial(&curves));
        }
    }
    for (setting, (_, report)) in &runs.recon {
        if let (Some(touch), Some((_, blind))) = (&report.test, runs.blind.get(setting))
            && let Some(blind) = &blind.test
            && !touch.per_object.is_empty()
            && touch.per_object.len() == blind.per_object.len()
        {
            r.touch_vs_blind.insert(
                setting.clone(),
                ratio_to(&touch.per_object, &blind.per_object),
            );
        }
    }
    for (setting, (_, report)) in &runs.autoencoders {
        if let Some(test) = &report.test {
            r.autoencoder
                .insert(setting.clone(), test.chamfer_by_grasps.clone());
        }
    }
    let mut groups: BTreeMap<(String, String), Vec<&PolicyReport>> = BTreeMap::new();
    for (_, p) in &runs.policies {
        groups
            .entry((p.setting.clone(), p.policy.clone()))
            .or_default()
            .push(p);
    }
    let finals_by_cell: BTreeMap<(String, String), BTreeMap<u64, f64>> = groups
        .iter()
        .filter_map(|(k, reports)| per_object_final(reports).map(|f| (k.clone(), f)))
        .collect();
    for ((setting, policy), reports) in groups {
        let own = finals_by_cell.get(&(setting.clone(), policy.clone()));
        let ci95 = own.map(|f| confidence(&f.values().copied().collect::<Vec<_>>()).1);
        let vs_random = match (
            own,
            finals_by_cell.get(&(setting.clone(), "Random".to_string())),
        ) {
            (Some(own), Some(random)) if policy != "Random" => {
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
            SETTINGS.iter().position(|s| *s == c.setting),
            POLICY_ORDER.iter().position(|p| *p == c.policy),
        )
    });
    Ok(r)
}

fn row(values: &[f64], digits: usize) -> String {
    values
        .iter()
        .map(|v| format!("{v:.digits$}"))
        .collect::<Vec<_>>()
        .join(" | ")
}

/// `report.md`'s text.
pub fn markdown(r: &Results) -> String {
    let mut md = String::new();
    md.push_str("# activetouch evaluation report\n\n");
    md.push_str(&format!(
        "Run folder `{}`; dataset `{}`; every number on the test split (`results.json` has them all). \
         A percentage of the initial CD is the paper's measure: the mean over test objects of each \
         object's CD after k actions divided by its own initial CD (`results.json` also keeps the \
         mean CDs and their ratio).\n\n",
        r.run.display(),
        r.dataset
            .as_ref()
            .map_or("(none found)".into(), |d| d.display().to_string())
    ));
    if !r.policies.is_empty() {
        let settings: Vec<&str> = SETTINGS
            .iter()
            .copied()
            .filter(|s| r.policies.iter().any(|c| c.setting == *s))
            .collect();
        let policies: Vec<&str> = POLICY_ORDER
            .iter()
            .copied()
            .filter(|p| r.policies.iter().any(|c| c.policy == *p))
            .collect();
        md.push_str(
            "## Policies: CD after 5 actions, % of the initial CD (mean ± 95% CI over test objects)\n\n",
        );
        md.push_str(&format!("| setting | {} |\n", policies.join(" | ")));
        md.push_str(&format!("|---|{}\n", "---|".repeat(policies.len())));
        for s in &settings {
            let cells: Vec<String> = policies
                .iter()
                .map(|p| {
                    r.policies
                        .iter()
                        .find(|c| c.setting == *s && c.policy == *p)
                        .map_or("–".into(), |c| match c.ci95 {
                            Some(ci) if ci.is_finite() => format!("{:.2} ± {:.2}", c.mean, ci),
                            _ if c.runs.len() > 1 => format!("{:.2} ± {:.2} (std)", c.mean, c.std),
                            _ => format!("{:.2}", c.mean),
                        })
                })
                .collect();
            md.push_str(&format!(
                "| {} | {} |\n",
                s.to_uppercase(),
                cells.join(" | ")
            ));
        }
        let runs = r.policies.iter().map(|c| c.runs.len()).max().unwrap_or(0);
        let objects = r.policies.iter().map(|c| c.objects).max().unwrap_or(0);
        md.push_str(&format!(
            "\nUp to {runs} run(s) per cell (seeds; a cell's per-object value is the mean over its runs), \
             {objects} test objects per run. The interval is t(n−1, 0.975)·s/√n over the n test objects' \
             own percentages (s their sample standard deviation). The paper's values are in \
             `assets/paper.md` §10 of the activetouch repository.\n\n"
        ));
        let paired: Vec<&PolicyCell> = r
            .policies
            .iter()
            .filter(|c| c.vs_random.is_some())
            .collect();
        if !paired.is_empty() {
            md.push_str(
                "### Against Random on the same test objects (points of %, policy − Random; 95% CI of the paired mean)\n\n\
                 | setting | policy | mean difference | 95% CI | objects |\n|---|---|---|---|---|\n",
            );
            for c in paired {
                let d = c.vs_random.expect("filtered");
                md.push_str(&format!(
                    "| {} | {} | {:+.2} | [{:+.2}, {:+.2}] | {} |\n",
                    c.setting.to_uppercase(),
                    c.policy,
                    d.mean_diff,
                    d.mean_diff - d.ci95,
                    d.mean_diff + d.ci95,
                    d.objects
                ));
            }
            md.push('\n');
        }
    }
    for (title, table) in [
        ("Table 1: random actions", &r.random),
        ("Table 2: greedy oracle", &r.greedy),
    ] {
        if table.is_empty() {
            continue;
        }
        md.push_str(&format!(
            "## {title}: CD after 0..5 actions, % of the initial CD\n\n| setting | 0 | 1 | 2 | 3 | 4 | 5 |\n|---|---|---|---|---|---|---|\n"
        ));
        for s in SETTINGS {
            if let Some(v) = table.get(s) {
                md.push_str(&format!("| {} | {} |\n", s.to_uppercase(), row(v, 2)));
            }
        }
        md.push('\n');
    }
    if !r.touch_vs_blind.is_empty() {
        md.push_str(
            "## Against a model blind to touches: CD after 0..5 random actions, % of the touch-blind model's CD\n\n\
             The same architecture trained and tested with no touch (`train-recon --touch-blind`); \
             mean over test objects of each object's ratio, same sampling seeds. Below 100: touches \
             (and training with them) help beyond the shape prior.\n\n\
             | setting | 0 | 1 | 2 | 3 | 4 | 5 |\n|---|---|---|---|---|---|---|\n",
        );
        for s in SETTINGS {
            if let Some(v) = r.touch_vs_blind.get(s) {
                md.push_str(&format!("| {} | {} |\n", s.to_uppercase(), row(v, 2)));
            }
        }
        md.push('\n');
    }
    if !r.f1.is_empty() {
        md.push_str("## Table 3's columns: vision only (no touch), F1 (%)\n\n| setting | F1^τ | F1^2τ |\n|---|---|---|\n");
        for (s, [a, b]) in &r.f1 {
            md.push_str(&format!("| {} | {a:.2} | {b:.2} |\n", s.to_uppercase()));
        }
        md.push_str("\nτ = the reconstruction config's `f1_threshold` (metres).\n\n");
    }
    if !r.autoencoder.is_empty() {
        md.push_str("## Table 4: autoencoder CD (m²) after 0..5 grasps\n\n| setting | 0 | 1 | 2 | 3 | 4 | 5 |\n|---|---|---|---|---|---|---|\n");
        for (s, v) in &r.autoencoder {
            md.push_str(&format!(
                "| {} | {} |\n",
                s.to_uppercase(),
                v.iter()
                    .map(|x| format!("{x:.4e}"))
                    .collect::<Vec<_>>()
                    .join(" | ")
            ));
        }
        md.push('\n');
    }
    if !r.stage_seconds.is_empty() {
        let total: u64 = r.stage_seconds.iter().map(|(_, s)| s).sum();
        md.push_str("## Time per phase (wall clock, `tools/quickstart.sh`)\n\n| phase | seconds |\n|---|---|\n");
        for (name, seconds) in &r.stage_seconds {
            md.push_str(&format!("| {name} | {seconds} |\n"));
        }
        md.push_str(&format!(
            "| total | {total} ({:.1} min) |\n\n",
            total as f64 / 60.0
        ));
    }
    if let Some(t) = r.touch_test_chamfer {
        md.push_str(&format!(
            "## Touch CNN\n\nTest CD of the predicted touch charts: {t:.4e} m².\n\n"
        ));
    }
    if !r.figures.is_empty() {
        md.push_str("## Figures\n\n");
        for f in &r.figures {
            md.push_str(&format!("![{f}]({f})\n\n"));
        }
        md.push_str(figures::LEGEND);
    }
    md
}

/// Runs the whole evaluation of `dir`; returns the report folder and the
/// results.
pub fn evaluate(
    dir: &Path,
    figure_policy: Option<&str>,
    device: &Device,
) -> Result<(PathBuf, Results)> {
    let runs = discover(dir)?;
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
    r.figures = figures::write_all(&out, &runs, &r, figure_policy, device)?;
    std::fs::write(out.join("results.json"), serde_json::to_string_pretty(&r)?)
        .with_context(|| format!("cannot write {}", out.join("results.json").display()))?;
    std::fs::write(out.join("report.md"), markdown(&r))
        .with_context(|| format!("cannot write {}", out.join("report.md").display()))?;
    Ok((out, r))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A policy run over `finals` (object id, CD after 5 actions; the
    /// initial CD 1.0), as `report.json` holds it.
    fn policy_run(policy: &str, finals: &[(u64, f64)]) -> (PathBuf, PolicyReport) {
        let episodes: Vec<serde_json::Value> = finals
            .iter()
            .map(|&(o, f)| {
                serde_json::json!({"object": o, "actions": [0, 1, 2, 3, 4],
                    "chamfer": [1.0, 1.0, 1.0, 1.0, 1.0, f]})
            })
            .collect();
        let test = serde_json::json!({"policy": policy, "objects": finals.len(),
            "chamfer": vec![1.0; 6], "percent_of_initial": vec![100.0; 6],
            "action_counts": vec![0; 50]});
        let report = serde_json::json!({"policy": policy, "setting": "t_g", "recon": "r",
            "test": test, "validation": null, "episodes": episodes, "training": null,
            "reconstructions_computed": 0, "reconstructions_cached": 0, "seconds": 0.0,
            "reconstructions_per_second": 0.0});
        (
            PathBuf::from(policy),
            serde_json::from_value(report).unwrap(),
        )
    }

    /// The paired comparison with Random, computed by hand: per-object
    /// differences (Random's two seeds averaged first) 10, 20, 30 points →
    /// mean 20, s = 10, half-width t(2) · 10/√3 = 4.303 · 5.7735.
    #[test]
    fn policies_are_compared_with_random_object_by_object() {
        let runs = Runs {
            policies: vec![
                policy_run("Random", &[(1, 0.5), (2, 0.6), (3, 0.7)]),
                policy_run("Random", &[(1, 0.7), (2, 0.6), (3, 0.5)]),
                policy_run("Oracle", &[(1, 0.5), (2, 0.4), (3, 0.3)]),
            ],
            ..Default::default()
        };
        let r = results(Path::new("."), &runs).unwrap();
        let oracle = r.policies.iter().find(|c| c.policy == "Oracle").unwrap();
        let d = oracle.vs_random.unwrap();
        assert_eq!(d.objects, 3);
        assert!((d.mean_diff - -20.0).abs() < 1e-9, "{d:?}");
        assert!((d.ci95 - 4.303 * 10.0 / 3f64.sqrt()).abs() < 1e-6, "{d:?}");
        let random = r.policies.iter().find(|c| c.policy == "Random").unwrap();
        assert!(random.vs_random.is_none());
        // Random's own interval: per-object means 60, 60, 60 → zero width.
        assert!(random.ci95.unwrap().abs() < 1e-9);
    }

    #[test]
    fn phase_times_are_summed_over_reruns_and_a_bad_line_is_named() {
        let dir = tempfile::tempdir().unwrap();
        assert!(stage_seconds(dir.path()).unwrap().is_empty());
        std::fs::write(
            dir.path().join("stage_times.tsv"),
            "gen-dataset\t30\ntrain-recon t_g\t12\ngen-dataset\t2\n",
        )
        .unwrap();
        assert_eq!(
            stage_seconds(dir.path()).unwrap(),
            [
                ("gen-dataset".to_string(), 32),
                ("train-recon t_g".to_string(), 12)
            ]
        );
        std::fs::write(dir.path().join("stage_times.tsv"), "oops\n").unwrap();
        let e = stage_seconds(dir.path()).unwrap_err().to_string();
        assert!(e.contains("stage_times.tsv line 1"), "{e}");
    }

    /// The interval against a hand computation and a scipy value:
    /// scipy.stats.t.ppf(0.975, 4) = 2.7764, and for 120 degrees of
    /// freedom 1.9799.
    #[test]
    fn confidence_intervals_follow_students_t() {
        assert!((t_quantile_975(4) - 2.776).abs() < 1e-3);
        assert!((t_quantile_975(120) - 1.97993).abs() < 2e-4);
        assert!((t_quantile_975(31) - 2.0395).abs() < 2e-3);
        // values 1..5: mean 3, s = √2.5, half-width 2.776·√2.5/√5.
        let (mean, ci) = confidence(&[1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(mean, 3.0);
        assert!((ci - 2.776 * (2.5f64).sqrt() / 5f64.sqrt()).abs() < 1e-9);
        assert!(confidence(&[1.0]).1.is_nan());
    }

    #[test]
    fn paired_ratios_are_the_mean_of_per_object_ratios() {
        // Object a: touches halve the blind model's CD at k = 1; object b:
        // level. Mean of 50% and 100%.
        let touch = vec![vec![2.0, 1.0], vec![4.0, 4.0]];
        let blind = vec![vec![2.0, 2.0], vec![4.0, 4.0]];
        assert_eq!(ratio_to(&touch, &blind), [100.0, 75.0]);
        // A pair whose blind CD is not positive is left out.
        let blind = vec![vec![2.0, 2.0], vec![0.0, 4.0]];
        assert_eq!(ratio_to(&touch, &blind), [100.0, 50.0]);
    }
}
