//! The documentation cannot go stale: the command-line reference of the
//! book is the tools' own `--help`, and every relative link of the README
//! and the book points at a file that exists (and, with `#anchor`, at one
//! of its headings).
//!
//! `ACTIVETOUCH_BLESS=1 cargo test --test docs` rewrites the generated
//! pages from the code.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// The tools, in the order of the book's reference.
const TOOLS: [(&str, &str); 6] = [
    ("gen-dataset", env!("CARGO_BIN_EXE_gen-dataset")),
    ("train-touch", env!("CARGO_BIN_EXE_train-touch")),
    ("train-recon", env!("CARGO_BIN_EXE_train-recon")),
    ("train-ae", env!("CARGO_BIN_EXE_train-ae")),
    ("train-policy", env!("CARGO_BIN_EXE_train-policy")),
    ("evaluate", env!("CARGO_BIN_EXE_evaluate")),
];

fn help(binary: &str, args: &[&str]) -> String {
    let out = Command::new(binary)
        .args(args)
        .arg("--help")
        .env("COLUMNS", "100")
        .output()
        .unwrap();
    assert!(out.status.success(), "{binary} {args:?} --help failed");
    String::from_utf8(out.stdout).unwrap()
}

/// The subcommands a `--help` lists under "Commands:" (without `help`).
fn subcommands(help: &str) -> Vec<String> {
    help.lines()
        .skip_while(|l| l.trim() != "Commands:")
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| l.split_whitespace().next())
        .filter(|name| *name != "help")
        .map(str::to_owned)
        .collect()
}

/// The book's command-line reference, made from every tool's `--help` and
/// every subcommand's.
fn cli_reference() -> String {
    let mut page = String::from(
        "# Command line\n\n\
         Every tool's `--help`, and every subcommand's, as this version prints \
         it (generated from the code by `ACTIVETOUCH_BLESS=1 cargo test --test docs`; \
         the test suite fails when it is stale).\n",
    );
    for (name, binary) in TOOLS {
        let top = help(binary, &[]);
        page += &format!("\n## `{name}`\n\n```text\n{}```\n", top);
        for sub in subcommands(&top) {
            page += &format!(
                "\n### `{name} {sub}`\n\n```text\n{}```\n",
                help(binary, &[&sub])
            );
        }
    }
    page
}

/// Compares a generated page with the committed one, or writes it when
/// blessing.
fn check_generated(relative: &str, text: &str) {
    let path = Path::new(ROOT).join(relative);
    if std::env::var_os("ACTIVETOUCH_BLESS").is_some() {
        std::fs::write(&path, text).unwrap();
        return;
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    if committed != text {
        let line = committed
            .lines()
            .zip(text.lines())
            .position(|(a, b)| a != b)
            .map_or(committed.lines().count().min(text.lines().count()), |i| i)
            + 1;
        panic!(
            "{relative} is stale (first difference at line {line}): run \
             `ACTIVETOUCH_BLESS=1 cargo test --test docs` and commit it"
        );
    }
}

#[test]
fn the_command_line_reference_is_the_tools_help() {
    check_generated("docs/src/reference/cli.md", &cli_reference());
}

/// The book's config reference: every field of the recipe and of each
/// trainer's config, from the types (doc comments, defaults, the ranges
/// their checks allow).
fn config_reference() -> String {
    use activetouch_config::reference::{config_table, config_table_of};
    let recipe: activetouch_dataset::recipe::Recipe =
        toml::from_str("name = \"example\"\nseed = 0").unwrap();
    let sections = [
        (
            "The dataset recipe (`gen-dataset --recipe`)",
            "A recipe must give `name` and `seed`; every other field takes the value shown \
             (the paper's). `datasets/quickstart.toml` is the small preset.",
            config_table_of(&recipe, &["name", "seed"]),
        ),
        (
            "`train-touch`",
            "Presets: `assets/configs/touch_*.toml`.",
            config_table::<activetouch_touch_cnn::train::TouchConfig>(),
        ),
        (
            "`train-recon`",
            "Presets: `assets/configs/recon_*.toml`.",
            config_table::<activetouch_recon::train::ReconConfig>(),
        ),
        (
            "`train-ae`",
            "Presets: `assets/configs/ae_*.toml`.",
            config_table::<activetouch_autoencoder::train::AeConfig>(),
        ),
        (
            "`train-policy` (DDQN)",
            "For `--policy ddqn-l` and `ddqn-m`. Presets: `assets/configs/ddqn_*.toml`.",
            config_table::<activetouch_policies::ddqn::DdqnConfig>(),
        ),
        (
            "`train-policy` (DDQN), its `[grid]` table",
            "The values `--grid` searches.",
            config_table::<activetouch_policies::fit::DdqnGrid>(),
        ),
        (
            "`train-policy` (supervised)",
            "For `--policy supervised`. Presets: `assets/configs/supervised_*.toml`.",
            config_table::<activetouch_policies::supervised::SupervisedConfig>(),
        ),
        (
            "`train-policy` (supervised), its `[grid]` table",
            "The values `--grid` searches.",
            config_table::<activetouch_policies::fit::SupervisedGrid>(),
        ),
    ];
    let mut page = String::from(
        "# Configs\n\n\
         Every field of the dataset recipe and of each trainer's config: its type, its \
         default (the paper's value), the values the tool accepts (anything else is refused \
         at load, naming the file and the field) and what it means. A file gives only the \
         fields it changes; a table given in part keeps the defaults of the fields it leaves \
         out. Generated from the config types by `ACTIVETOUCH_BLESS=1 cargo test --test docs`; \
         the test suite fails when it is stale.\n",
    );
    for (title, intro, table) in sections {
        page += &format!("\n## {title}\n\n{intro}\n\n{table}");
    }
    page
}

/// The book's reference of the JSON files a run writes.
fn run_files_reference() -> String {
    use activetouch_config::reference::json_table;
    let sections = [
        (
            "`report.json` of `train-touch`",
            json_table::<activetouch_touch_cnn::train::TouchReport>(),
        ),
        (
            "`report.json` of `train-recon`",
            json_table::<activetouch_recon::train::ReconReport>(),
        ),
        (
            "`report.json` of `train-ae`",
            json_table::<activetouch_autoencoder::train::AeReport>(),
        ),
        (
            "`report.json` of `train-policy`",
            json_table::<activetouch_policies::fit::PolicyReport>(),
        ),
        (
            "`report/results.json` of `evaluate`",
            json_table::<activetouch_evaluation::Results>(),
        ),
    ];
    let mut page = String::from(
        "# Run files\n\n\
         The JSON a finished run leaves in its folder, field by field (`a.b` is field `b` of \
         object `a`; `a[].b` is field `b` of each item of list `a`). Every figure the README \
         and the book quote from a committed run is read from these files. Generated from \
         the types that write them by `ACTIVETOUCH_BLESS=1 cargo test --test docs`; the test \
         suite fails when it is stale.\n",
    );
    for (title, table) in sections {
        page += &format!("\n## {title}\n\n{table}");
    }
    page
}

/// Every row of a generated reference table says what its field means
/// (its doc comment in the type).
fn assert_documented(page: &str) {
    let bare: Vec<&str> = page
        .lines()
        .filter(|l| l.starts_with("| `") && l.ends_with("|  |"))
        .filter_map(|l| l.split('|').nth(1))
        .collect();
    assert!(
        bare.is_empty(),
        "fields without a doc comment: {}",
        bare.join(",")
    );
}

#[test]
fn the_config_reference_is_the_config_types() {
    let page = config_reference();
    assert_documented(&page);
    check_generated("docs/src/reference/configs.md", &page);
}

#[test]
fn the_run_files_reference_is_the_report_types() {
    let page = run_files_reference();
    assert_documented(&page);
    check_generated("docs/src/reference/run-files.md", &page);
}

const TABLE_START: &str = "<!-- faithfulness table: generated from assets/results/mid/results.json and assets/paper.md by tests/docs.rs -->";
const TABLE_END: &str = "<!-- end of the faithfulness table -->";
const LEARNED: [&str; 6] = ["MFBA", "LEBA", "NN", "DDQN_m", "DDQN_l", "Supervised"];

/// The paper's policy table (assets/paper.md §10): setting → policy → % of
/// none after 5 actions.
fn paper_policy_table() -> Vec<(String, Vec<(String, f64)>)> {
    let text = std::fs::read_to_string(Path::new(ROOT).join("assets/paper.md")).unwrap();
    let section = &text[text.find("## 10.").expect("assets/paper.md §10")..];
    let rows: Vec<Vec<String>> = section
        .lines()
        .skip_while(|l| !l.starts_with("| setting |"))
        .take_while(|l| l.starts_with('|'))
        .map(|l| {
            l.trim_matches('|')
                .split('|')
                .map(|c| c.trim().to_owned())
                .collect()
        })
        .collect();
    let header = &rows[0];
    rows[2..]
        .iter()
        .map(|row| {
            let cells = header[1..]
                .iter()
                .zip(&row[1..])
                .map(|(policy, value)| (policy.clone(), value.parse::<f64>().unwrap()))
                .collect();
            (row[0].clone(), cells)
        })
        .collect()
}

/// The README's table of the paper's figures beside the committed mid
/// run's, from their sources.
fn faithfulness_rows() -> String {
    let results: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(Path::new(ROOT).join("assets/results/mid/results.json")).unwrap(),
    )
    .unwrap();
    let policies = results["policies"].as_array().unwrap();
    let ours = |setting: &str, policy: &str| {
        policies
            .iter()
            .find(|p| p["setting"] == setting && p["policy"] == policy)
            .map(|p| (p["mean"].as_f64().unwrap(), p["ci95"].as_f64().unwrap()))
    };
    let mut rows = String::new();
    for (name, paper) in paper_policy_table() {
        let setting = name.replace("V&T", "vt").to_lowercase();
        let paper_of = |policy: &str| paper.iter().find(|(p, _)| p == policy).unwrap().1;
        let (best_paper, best_paper_value) = LEARNED
            .iter()
            .map(|p| (*p, paper_of(p)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap();
        let here = |policy: &str| {
            ours(&setting, policy).map_or("–".to_owned(), |(m, h)| format!("{m:.1} ± {h:.1}"))
        };
        let best_here = LEARNED
            .iter()
            .filter_map(|p| ours(&setting, p).map(|v| (*p, v)))
            .min_by(|a, b| a.1.0.total_cmp(&b.1.0))
            .map_or("–".to_owned(), |(p, (m, h))| {
                format!("{m:.1} ± {h:.1} ({p})")
            });
        rows += &format!(
            "| {name} | {:.1} | {} | {:.1} | {} | {best_paper_value:.1} ({best_paper}) | {best_here} |\n",
            paper_of("Oracle"),
            here("Oracle"),
            paper_of("Random"),
            here("Random"),
        );
    }
    rows
}

#[test]
fn the_readme_quotes_the_committed_results() {
    let path = Path::new(ROOT).join("README.md");
    let readme = std::fs::read_to_string(&path).unwrap();
    let start = readme.find(TABLE_START).expect("the README's table marker");
    let body_start = readme[start..].find("|---").map(|i| start + i).unwrap();
    let body_start = body_start + readme[body_start..].find('\n').unwrap() + 1;
    let end = readme.find(TABLE_END).expect("the README's end marker");
    let rows = faithfulness_rows();
    if std::env::var_os("ACTIVETOUCH_BLESS").is_some() {
        std::fs::write(
            &path,
            format!("{}{rows}{}", &readme[..body_start], &readme[end..]),
        )
        .unwrap();
        return;
    }
    assert_eq!(
        &readme[body_start..end],
        rows,
        "README.md's faithfulness table differs from assets/results/mid/results.json: run \
         `ACTIVETOUCH_BLESS=1 cargo test --test docs` and commit it"
    );
}

/// Every Markdown file the README reaches and the book's sources.
fn documents() -> Vec<PathBuf> {
    let mut files = vec![Path::new(ROOT).join("README.md")];
    let mut stack = vec![Path::new(ROOT).join("docs/src")];
    while let Some(dir) = stack.pop() {
        let mut entries: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        entries.sort();
        for path in entries {
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "md") {
                files.push(path);
            }
        }
    }
    files
}

/// The link targets of a Markdown text: `](target)` outside code blocks.
fn links(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut fenced = false;
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if fenced {
            continue;
        }
        let mut rest = line;
        while let Some(i) = rest.find("](") {
            let tail = &rest[i + 2..];
            let Some(end) = tail.find(')') else { break };
            out.push(tail[..end].trim().to_owned());
            rest = &tail[end..];
        }
    }
    out
}

/// GitHub's and mdBook's anchor of a heading: lower case, spaces to
/// hyphens, punctuation other than hyphens and underscores dropped.
fn slug(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter_map(|c| match c {
            ' ' => Some('-'),
            c if c.is_alphanumeric() || c == '-' || c == '_' => Some(c),
            _ => None,
        })
        .collect()
}

fn anchors(text: &str) -> BTreeSet<String> {
    let mut fenced = false;
    let mut set = BTreeSet::new();
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
        } else if !fenced && line.starts_with('#') {
            set.insert(slug(line.trim_start_matches('#')));
        }
    }
    set
}

/// The numbers of every committed run's `results.json`
/// (`assets/results/*/results.json`), one group per JSON object: its
/// numbers and the numbers of its lists (a mean beside its interval, a
/// row of percentages beside its half-widths). Per-object series are left
/// out: among hundreds of numbers any figure would find a match.
fn committed_groups() -> Vec<Vec<f64>> {
    const PER_OBJECT: [&str; 8] = [
        "per_object",
        "objects",
        "truth",
        "predicted",
        "predicted_no_touch",
        "truth_thinness",
        "predicted_thinness",
        "predicted_thinness_no_touch",
    ];
    fn numbers(v: &serde_json::Value, out: &mut Vec<f64>) {
        match v {
            serde_json::Value::Number(n) => out.extend(n.as_f64()),
            serde_json::Value::Array(a) => a.iter().for_each(|x| numbers(x, out)),
            _ => {}
        }
    }
    fn walk(v: &serde_json::Value, groups: &mut Vec<Vec<f64>>) {
        match v {
            serde_json::Value::Object(o) => {
                let mut group = Vec::new();
                for (key, child) in o {
                    if PER_OBJECT.contains(&key.as_str()) || key == "episodes" {
                        continue;
                    }
                    numbers(child, &mut group);
                    walk(child, groups);
                }
                groups.push(group);
            }
            serde_json::Value::Array(a) => a.iter().for_each(|x| walk(x, groups)),
            _ => {}
        }
    }
    let mut groups = Vec::new();
    let dir = Path::new(ROOT).join("assets/results");
    for run in std::fs::read_dir(&dir).unwrap() {
        let path = run.unwrap().path().join("results.json");
        if let Ok(text) = std::fs::read_to_string(&path) {
            walk(&serde_json::from_str(&text).unwrap(), &mut groups);
        }
    }
    groups
}

/// The number ending at (or starting at) a position of `text`, as written.
fn number_before(text: &str) -> Option<String> {
    let t = text.trim_end();
    let start = t
        .char_indices()
        .rev()
        .take_while(|(_, c)| c.is_ascii_digit() || *c == '.' || *c == '−' || *c == '-')
        .last()
        .map(|(i, _)| i)?;
    Some(t[start..].to_string())
}

fn number_after(text: &str) -> Option<String> {
    let t = text.trim_start();
    let n: String = t
        .chars()
        .take_while(|c| c.is_ascii_digit() || *c == '.' || *c == 'e' || *c == '-')
        .collect();
    let n = n.trim_end_matches(['.', '-', 'e']).to_string();
    (!n.is_empty()).then_some(n)
}

/// Whether `written` (as the docs print it: "55.9", "−7.1", "7.25e-3") is
/// one of `numbers` rounded to the digits shown.
fn is_among(written: &str, numbers: &[f64]) -> bool {
    let w = written.replace('−', "-");
    let Ok(value) = w.parse::<f64>() else {
        return false;
    };
    let (mantissa, exponent) = match w.split_once('e') {
        Some((m, e)) => (m, e.parse::<i32>().unwrap_or(0)),
        None => (w.as_str(), 0),
    };
    let decimals = mantissa.split_once('.').map_or(0, |(_, d)| d.len()) as i32 - exponent;
    let half_unit = 0.5 * 10f64.powi(-decimals) * (1.0 + 1e-9);
    numbers.iter().any(|&n| (n - value).abs() <= half_unit)
}

/// The figures the README and the book quote from the committed runs:
/// every `mean ± half-width` in them (both numbers), and the Chamfer
/// distances the results page quotes in scientific notation (alone).
fn quoted_figures() -> Vec<(PathBuf, Vec<String>)> {
    let mut quoted = Vec::new();
    for doc in documents() {
        let rel = doc
            .strip_prefix(ROOT)
            .unwrap()
            .to_string_lossy()
            .to_string();
        // Generated pages (the references, the evaluation reports) and the
        // developers' timings are not figures of a committed run.
        if rel.starts_with("docs/src/reference/")
            || rel.starts_with("docs/src/results/")
            || rel.starts_with("docs/src/developers/")
            || rel.starts_with("assets/")
        {
            continue;
        }
        let text = std::fs::read_to_string(&doc).unwrap();
        for (i, _) in text.match_indices('±') {
            let (before, after) = (&text[..i], &text[i + '±'.len_utf8()..]);
            if let (Some(a), Some(b)) = (number_before(before), number_after(after)) {
                quoted.push((doc.clone(), vec![a, b]));
            }
        }
        if rel == "docs/src/results.md" {
            for word in text.split(|c: char| c.is_whitespace() || c == ',' || c == '(' || c == ')')
            {
                let w = word.trim_end_matches(['.', ';', ':']);
                if w.contains("e-") && w.chars().next().is_some_and(|c| c.is_ascii_digit()) {
                    quoted.push((doc.clone(), vec![w.to_string()]));
                }
            }
        }
    }
    quoted
}

#[test]
fn the_figures_quoted_are_the_committed_results() {
    let groups = committed_groups();
    let quoted = quoted_figures();
    assert!(quoted.len() > 20, "{quoted:?}");
    let unknown: Vec<String> = quoted
        .iter()
        .filter(|(_, figure)| !groups.iter().any(|g| figure.iter().all(|n| is_among(n, g))))
        .map(|(doc, figure)| {
            let rel = doc.strip_prefix(ROOT).unwrap().display();
            format!("{rel}: {}", figure.join(" ± "))
        })
        .collect();
    assert!(
        unknown.is_empty(),
        "figures in the docs that no committed results.json holds:\n{}",
        unknown.join("\n")
    );
}

#[test]
fn every_relative_link_of_the_docs_resolves() {
    let mut broken = Vec::new();
    for file in documents() {
        let text = std::fs::read_to_string(&file).unwrap();
        for link in links(&text) {
            if link.contains("://") || link.starts_with("mailto:") || link.is_empty() {
                continue;
            }
            let (path, anchor) = match link.split_once('#') {
                Some((p, a)) => (p, Some(a)),
                None => (link.as_str(), None),
            };
            let target = if path.is_empty() {
                file.clone()
            } else {
                file.parent().unwrap().join(path)
            };
            let shown = file.strip_prefix(ROOT).unwrap_or(&file).display();
            if !target.exists() {
                broken.push(format!("{shown}: {link} (no such file)"));
                continue;
            }
            if let Some(anchor) = anchor {
                let heads = anchors(&std::fs::read_to_string(&target).unwrap_or_default());
                if !heads.contains(anchor) {
                    broken.push(format!("{shown}: {link} (no such heading)"));
                }
            }
        }
    }
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
}

/// The README stays a front page: what it is, install, the quick start,
/// the tools, and links into the book.
#[test]
fn the_readme_fits_on_a_few_screens() {
    let lines = std::fs::read_to_string(Path::new(ROOT).join("README.md"))
        .unwrap()
        .lines()
        .count();
    assert!(lines <= 200, "README.md has {lines} lines (at most 200)");
}

#[test]
fn what_a_user_reads_names_no_internal_issue_numbers() {
    let mut found = Vec::new();
    for doc in documents() {
        let text = std::fs::read_to_string(&doc).unwrap().to_lowercase();
        for (i, _) in text.match_indices("issue") {
            let rest = text[i + "issue".len()..].trim_start_matches(['s', ' ', '#']);
            if rest.starts_with(|c: char| c.is_ascii_digit()) {
                let line = text[..i].lines().count();
                found.push(format!(
                    "{}:{line}",
                    doc.strip_prefix(ROOT).unwrap().display()
                ));
            }
        }
    }
    assert!(
        found.is_empty(),
        "internal issue numbers: {}",
        found.join(", ")
    );
}
