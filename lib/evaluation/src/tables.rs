//! The report as Markdown: every table of results.json, in the paper's
//! layout.

use activetouch_policies::policy::PolicyKind;
use activetouch_recon::model::Setting;

use crate::{PolicyCell, Results, figures};

/// A table header with one column per number of actions, 0..=BUDGET:
/// `| first | 0 | 1 | … | 5 |` and its rule.
pub(crate) fn by_actions_header(first: &str) -> String {
    use activetouch_policies::policy::BUDGET;
    format!(
        "| {first} |{}\n|---|{}\n",
        (0..=BUDGET).map(|k| format!(" {k} |")).collect::<String>(),
        "---|".repeat(BUDGET + 1)
    )
}

pub(crate) fn row(values: &[f64], digits: usize) -> String {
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
    if !r.left_out.is_empty() {
        md.push_str(
            "## Left out

These run folders could not be read and are in no table below \
             (`--leave-out-incomplete`):

",
        );
        for left in &r.left_out {
            md.push_str(&format!(
                "- `{}`: {}\n",
                left.folder.display(),
                left.problem
            ));
        }
        md.push('\n');
    }
    if !r.policies.is_empty() {
        let settings: Vec<Setting> = Setting::ALL
            .into_iter()
            .filter(|s| r.policies.iter().any(|c| c.setting == *s))
            .collect();
        let policies: Vec<PolicyKind> = PolicyKind::TABLE_ORDER
            .into_iter()
            .filter(|p| r.policies.iter().any(|c| c.policy == *p))
            .collect();
        let labels: Vec<&str> = policies.iter().map(|p| p.label()).collect();
        md.push_str(
            "## Policies: CD after 5 actions, % of the initial CD (mean ± 95% CI over test objects)\n\n",
        );
        md.push_str(&format!("| setting | {} |\n", labels.join(" | ")));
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
            md.push_str(&format!("| {} | {} |\n", s.label(), cells.join(" | ")));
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
                    c.setting.label(),
                    c.policy.label(),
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
            "## {title}: CD after 0..5 actions, % of the initial CD\n\n{}",
            by_actions_header("setting")
        ));
        for s in Setting::ALL {
            if let Some(v) = table.get(&s) {
                md.push_str(&format!("| {} | {} |\n", s.label(), row(v, 2)));
            }
        }
        md.push('\n');
    }
    if !r.touch_vs_blind.is_empty() {
        md.push_str(
            "## Against a model blind to touches: CD after 0..5 random actions, % of the touch-blind model's CD\n\n\
             The same architecture trained and tested with no touch (`train-recon --touch-blind`); \
             mean over test objects of each object's ratio, same sampling seeds. Below 100: touches \
             (and training with them) help beyond the shape prior.\n\n",
        );
        md.push_str(&by_actions_header("setting"));
        for s in Setting::ALL {
            if let Some(v) = r.touch_vs_blind.get(&s) {
                md.push_str(&format!("| {} | {} |\n", s.label(), row(v, 2)));
            }
        }
        md.push('\n');
    }
    md.push_str(&crate::baselines::markdown(&r.baselines));
    md.push_str(&crate::predictions::markdown(
        &r.shapes,
        r.predictions_exported,
    ));
    if !r.f1.is_empty() {
        md.push_str("## Table 3's columns: vision only (no touch), F1 (%)\n\n| setting | F1^τ | F1^2τ |\n|---|---|---|\n");
        for (s, [a, b]) in &r.f1 {
            md.push_str(&format!("| {} | {a:.2} | {b:.2} |\n", s.label()));
        }
        md.push_str("\nτ = the reconstruction config's `f1_threshold` (metres).\n\n");
    }
    if !r.autoencoder.is_empty() {
        md.push_str("## Table 4: autoencoder CD (m²) after 0..5 grasps\n\n");
        md.push_str(&by_actions_header("setting"));
        for (s, v) in &r.autoencoder {
            md.push_str(&format!(
                "| {} | {} |\n",
                s.label(),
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
