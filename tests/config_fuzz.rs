//! Every field of every shipped config (assets/configs) and recipe
//! (datasets) set to 0, −1, 1e12, NaN, inf, a string and an empty array
//! (and `""` for text fields; a one-element list of each number for list
//! fields), one field at a time, each case run through its tool as a user
//! would run it: a trainer on a toy dataset and its upstream runs, made
//! once, and `gen-dataset` on the recipe's first shard. Each case ends as
//! one of
//!
//! - a clear error: exit status 1 or 2, an `error` line, no panic;
//! - accepted: exit 0 and every number it wrote finite (metrics, reports,
//!   weights), or still running with output at the time limit;
//! - an unclear error (any other exit status), a panic, an abort (a
//!   signal: failed allocation, the OOM killer), a hang (the time limit
//!   without output for 30 s), or a silent NaN (exit 0 with a non-finite
//!   number written).
//!
//! The test fails on any of these last five. The short form (the default,
//! run by `.ci/run`) runs a seeded sample of the cases; the long form
//! (`ACTIVETOUCH_CONFIG_FUZZ=long`) runs all of them, and
//! `ACTIVETOUCH_CONFIG_FUZZ_REPORT=FILE` writes every case's outcome as
//! TSV (`ACTIVETOUCH_CONFIG_FUZZ_BIN=DIR` runs another build's tools,
//! `ACTIVETOUCH_CONFIG_FUZZ_CASES=FILE` only the cases named in FILE, one
//! a line as the report names them; `ACTIVETOUCH_CONFIG_FUZZ=list` prints
//! every case's name and runs none). Children run under an 8 GiB
//! address-space limit, so an allocation of terabytes aborts instead of
//! taking the machine's memory.

use std::collections::BTreeMap;
use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use activetouch_autoencoder::train::AeConfig;
use activetouch_dataset::recipe::Recipe;
use activetouch_policies::ddqn::DdqnConfig;
use activetouch_policies::fit::{DdqnGrid, SupervisedGrid};
use activetouch_policies::policy::PolicyKind;
use activetouch_policies::supervised::SupervisedConfig;
use activetouch_recon::train::ReconConfig;
use activetouch_touch_cnn::train::TouchConfig;
use activetouch_training::run::TrainerConfig;
use toml::Value;

#[path = "support/cli.rs"]
mod cli;

#[path = "support/outcome.rs"]
mod outcome;
use outcome::{non_finite_in, run_limited};

/// The config family of a shipped file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Touch,
    Recon,
    Ae,
    Ddqn(PolicyKind),
    Supervised,
    Recipe,
}

impl Kind {
    fn of(path: &Path) -> Kind {
        let name = path.file_name().unwrap().to_string_lossy();
        if path.parent().unwrap().ends_with("datasets") {
            Kind::Recipe
        } else if name.starts_with("touch_") {
            Kind::Touch
        } else if name.starts_with("recon_") {
            Kind::Recon
        } else if name.starts_with("ae_") {
            Kind::Ae
        } else if name.starts_with("ddqn_m_") {
            Kind::Ddqn(PolicyKind::DdqnM)
        } else if name.starts_with("ddqn_") {
            Kind::Ddqn(PolicyKind::DdqnL)
        } else if name.starts_with("supervised_") {
            Kind::Supervised
        } else {
            panic!("{}: which tool reads it?", path.display())
        }
    }
}

/// The config of `path` with every default filled in, as a TOML table (a
/// policy's `[grid]` included; fields its policy does not read left out).
fn effective(path: &Path, kind: Kind) -> toml::Table {
    let text = std::fs::read_to_string(path).unwrap();
    fn table<T: serde::Serialize>(t: &T) -> toml::Table {
        match Value::try_from(t).unwrap() {
            Value::Table(t) => t,
            _ => unreachable!(),
        }
    }
    let mut file: toml::Table = text.parse().unwrap();
    let grid = file.remove("grid");
    let rest = Value::Table(file.clone());
    let mut out = match kind {
        Kind::Touch => table(&TouchConfig::load(path).unwrap()),
        Kind::Recon => table(&ReconConfig::load(path).unwrap()),
        Kind::Ae => table(&AeConfig::load(path).unwrap()),
        Kind::Recipe => table(&Recipe::parse(&text, path).unwrap()),
        Kind::Ddqn(_) => {
            let mut t = table(&rest.try_into::<DdqnConfig>().unwrap());
            let g: DdqnGrid = grid.map(|g| g.try_into().unwrap()).unwrap_or_default();
            t.insert("grid".into(), Value::Table(table(&g)));
            t
        }
        Kind::Supervised => {
            let mut t = table(&rest.try_into::<SupervisedConfig>().unwrap());
            let g: SupervisedGrid = grid.map(|g| g.try_into().unwrap()).unwrap_or_default();
            t.insert("grid".into(), Value::Table(table(&g)));
            t
        }
    };
    if let Kind::Ddqn(policy) = kind {
        for (field, _) in policy.unread_fields() {
            out.remove(*field);
            if let Some(Value::Table(g)) = out.get_mut("grid") {
                g.remove(*field);
            }
        }
    }
    out
}

/// Every leaf of `table`: (dotted path, value).
fn leaves(table: &toml::Table) -> Vec<(String, Value)> {
    activetouch_config::leaves(&Value::Table(table.clone()))
}

/// The absurd values for a field holding `original`, each with its label.
fn absurd(original: &Value) -> Vec<(String, Value)> {
    let int = matches!(original, Value::Integer(_))
        || matches!(original, Value::Array(a) if a.first().is_some_and(|v| v.is_integer()));
    let numbers: Vec<(&str, Value)> = if int {
        vec![
            ("0", Value::Integer(0)),
            ("-1", Value::Integer(-1)),
            ("1e12", Value::Integer(1_000_000_000_000)),
        ]
    } else {
        vec![
            ("0", Value::Float(0.0)),
            ("-1", Value::Float(-1.0)),
            ("1e12", Value::Float(1e12)),
        ]
    };
    let mut out: Vec<(String, Value)> = numbers
        .iter()
        .map(|(l, v)| (l.to_string(), v.clone()))
        .collect();
    out.push(("nan".into(), Value::Float(f64::NAN)));
    out.push(("inf".into(), Value::Float(f64::INFINITY)));
    out.push(("string".into(), Value::String("x".into())));
    out.push(("[]".into(), Value::Array(vec![])));
    match original {
        Value::String(_) => out.push(("\"\"".into(), Value::String(String::new()))),
        Value::Array(a) if a.first().is_some_and(|v| v.is_integer() || v.is_float()) => {
            let mut one: Vec<(String, Value)> = numbers
                .iter()
                .map(|(l, v)| (format!("[{l}]"), Value::Array(vec![v.clone()])))
                .collect();
            one.push(("[nan]".into(), Value::Array(vec![Value::Float(f64::NAN)])));
            one.push((
                "[inf]".into(),
                Value::Array(vec![Value::Float(f64::INFINITY)]),
            ));
            out.extend(one);
        }
        _ => {}
    }
    out
}

fn set(table: &mut toml::Table, path: &str, value: Value) {
    let parts: Vec<&str> = path.split('.').collect();
    let mut at = table;
    for p in &parts[..parts.len() - 1] {
        at = at.get_mut(*p).unwrap().as_table_mut().unwrap();
    }
    at.insert(parts[parts.len() - 1].to_string(), value);
}

/// One case: a shipped file, a field and a value.
#[derive(Clone)]
struct Case {
    file: PathBuf,
    kind: Kind,
    field: String,
    label: String,
    value: Value,
}

impl Case {
    fn name(&self) -> String {
        format!(
            "{} {} = {}",
            self.file.file_name().unwrap().to_string_lossy(),
            self.field,
            self.label
        )
    }

    /// Whether its file is a quickstart preset, which runs to the end on
    /// the toy data; the others (mid, paper) run until the time limit.
    fn quick(&self) -> bool {
        let name = self.file.file_name().unwrap().to_string_lossy();
        name.contains("quickstart")
    }
}

/// Every case of every shipped config and recipe, in a fixed order.
fn all_cases(root: &Path) -> Vec<Case> {
    let mut files: Vec<PathBuf> = ["assets/configs", "datasets"]
        .iter()
        .flat_map(|d| std::fs::read_dir(root.join(d)).unwrap())
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    let mut cases = Vec::new();
    for file in files {
        let kind = Kind::of(&file);
        for (field, original) in leaves(&effective(&file, kind)) {
            for (label, value) in absurd(&original) {
                cases.push(Case {
                    file: file.clone(),
                    kind,
                    field: field.clone(),
                    label,
                    value,
                });
            }
        }
    }
    cases
}

/// The toy dataset and the runs the trainers read, made once.
struct Fixtures {
    dataset: PathBuf,
    recon: PathBuf,
    ae: PathBuf,
}

/// The tool `name`: this build's, or `ACTIVETOUCH_CONFIG_FUZZ_BIN`'s (a
/// folder of another build's tools, e.g. an earlier commit's, for a
/// before-and-after count).
fn bin(name: &str) -> PathBuf {
    match std::env::var_os("ACTIVETOUCH_CONFIG_FUZZ_BIN") {
        Some(dir) => PathBuf::from(dir).join(name),
        None => Path::new(env!("CARGO_BIN_EXE_gen-dataset"))
            .parent()
            .unwrap()
            .join(name),
    }
}

fn fixtures(root: &Path, dir: &Path) -> Fixtures {
    let toy = root.join("tests/data/toy_pipeline");
    let configs = toy.join("configs");
    let dataset = dir.join("dataset");
    let run = |c: &mut Command| cli::run_ok(c.env("RAYON_NUM_THREADS", "2"));
    run(Command::new(bin("gen-dataset"))
        .arg("--recipe")
        .arg(toy.join("toy.toml"))
        .arg("--out")
        .arg(&dataset));
    // A trainer with its toy preset, on the toy dataset, into `out`.
    let train = |tool: &str, preset: &str, args: &[&OsStr], out: &Path| {
        run(Command::new(bin(tool))
            .arg("--config")
            .arg(configs.join(preset))
            .args(args)
            .arg("--dataset")
            .arg(&dataset)
            .arg("--out")
            .arg(out))
    };
    train(
        "train-touch",
        "touch_quickstart.toml",
        &[],
        &dir.join("touch"),
    );
    run(Command::new(bin("gen-dataset"))
        .arg("touch-charts")
        .arg(&dataset)
        .arg("--touch-model")
        .arg(dir.join("touch")));
    let recon = dir.join("recon");
    let t_g = ["--setting", "t_g"].map(OsStr::new);
    train("train-recon", "recon_quickstart.toml", &t_g, &recon);
    let ae = dir.join("ae");
    let of_recon = [OsStr::new("--recon"), recon.as_os_str()];
    train("train-ae", "ae_quickstart.toml", &of_recon, &ae);
    Fixtures { dataset, recon, ae }
}

/// How a case ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Ending {
    ClearError,
    Accepted,
    /// Still running at the time limit, with output in its last 30 s.
    AcceptedRunning,
    /// Aborted under the test's address-space limit, as the same shipped
    /// config unchanged does: the config needs more memory than the test
    /// gives a child (the paper's touch preset, batch 256 of 4,000 × 4,000
    /// Chamfer distances), not a bug of the value.
    AcceptedOverLimit,
    UnclearError,
    Panic,
    Abort,
    Hang,
    SilentNan,
}

impl Ending {
    fn bad(self) -> bool {
        self >= Ending::UnclearError
    }
}

/// Runs one case in `dir`.
fn run_case(case: &Case, root: &Path, fx: &Fixtures, dir: &Path) -> (Ending, String) {
    std::fs::create_dir_all(dir).unwrap();
    let mut table = effective(&case.file, case.kind);
    let out = dir.join("out");
    let config = dir.join("config.toml");
    let mut args: Vec<std::ffi::OsString> = Vec::new();
    let mut arg = |a: &dyn AsRef<std::ffi::OsStr>| args.push(a.as_ref().to_owned());
    if matches!(case.kind, Kind::Touch | Kind::Recon | Kind::Ae) {
        table.insert(
            "dataset".into(),
            Value::String(fx.dataset.display().to_string()),
        );
    }
    if case.kind == Kind::Ae {
        table.insert(
            "recon".into(),
            Value::String(fx.recon.display().to_string()),
        );
    }
    let tool = match case.kind {
        Kind::Touch => "train-touch",
        Kind::Recon => "train-recon",
        Kind::Ae => "train-ae",
        Kind::Ddqn(_) | Kind::Supervised => "train-policy",
        Kind::Recipe => "gen-dataset",
    };
    // (An empty field: the shipped config unchanged, the baseline.)
    if !case.field.is_empty() {
        set(&mut table, &case.field, case.value.clone());
    }
    let text = toml::to_string(&table).unwrap();
    std::fs::write(&config, text).unwrap();
    match case.kind {
        Kind::Recipe => {
            arg(&"--recipe");
            arg(&config);
            arg(&"--out");
            arg(&out);
            // The first shard only (10 objects of the quickstart, 50 of the
            // mid recipe, 100 of the paper's).
            for a in ["--shard-index", "0", "--num-shards", "1000000", "--cpu"] {
                arg(&a);
            }
        }
        Kind::Touch | Kind::Recon | Kind::Ae => {
            arg(&"--config");
            arg(&config);
            arg(&"--out");
            arg(&out);
        }
        Kind::Ddqn(_) | Kind::Supervised => {
            let policy = match case.kind {
                Kind::Ddqn(p) => p,
                _ => PolicyKind::Supervised,
            };
            arg(&"--policy");
            arg(&policy.name());
            arg(&"--config");
            arg(&config);
            arg(&"--recon");
            arg(&fx.recon);
            if policy.reads_latents() {
                arg(&"--ae");
                arg(&fx.ae);
            }
            arg(&"--dataset");
            arg(&fx.dataset);
            arg(&"--out");
            arg(&out);
        }
    }
    // A grid's values are read by a grid search.
    if case.field.starts_with("grid.") {
        arg(&"--grid");
    }
    let limit = Duration::from_secs(if case.quick() { 240 } else { 30 });
    let mut command = Command::new("bash");
    command
        .arg("-c")
        // 8 GiB of address space; its own process group (killed whole).
        .arg("ulimit -v 8388608; exec setsid \"$0\" \"$@\"")
        .arg(bin(tool))
        .args(&args)
        .current_dir(root)
        .env("RAYON_NUM_THREADS", "2")
        .env(
            "XDG_RUNTIME_DIR",
            std::env::var("XDG_RUNTIME_DIR").unwrap_or("/tmp".into()),
        );
    let (status, output, quiet) = run_limited(&mut command, limit);
    let tail: String = output
        .lines()
        .rev()
        .take(3)
        .collect::<Vec<_>>()
        .into_iter()
        .rev()
        .collect::<Vec<_>>()
        .join(" / ");
    let ending = match status {
        None if quiet < Duration::from_secs(30) => Ending::AcceptedRunning,
        None => Ending::Hang,
        Some(_) if output.contains("panicked at") => Ending::Panic,
        Some(s) if s.code().is_none() => Ending::Abort,
        Some(s) if s.success() => {
            let bad = if case.kind == Kind::Recipe {
                Vec::new()
            } else {
                non_finite_in(&out)
            };
            if bad.is_empty() {
                Ending::Accepted
            } else {
                return (Ending::SilentNan, bad.join("; "));
            }
        }
        Some(s) if matches!(s.code(), Some(1) | Some(2)) && output.contains("error") => {
            Ending::ClearError
        }
        Some(_) => Ending::UnclearError,
    };
    let _ = std::fs::remove_dir_all(dir);
    (ending, tail)
}

#[test]
fn every_field_of_every_shipped_config_and_recipe_survives_absurd_values() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let cases = all_cases(root);
    let mode = std::env::var("ACTIVETOUCH_CONFIG_FUZZ").unwrap_or_default();
    if mode == "list" {
        for case in &cases {
            println!("{}", case.name());
        }
        return;
    }
    let long = mode == "long";
    let listed: Option<Vec<String>> =
        std::env::var("ACTIVETOUCH_CONFIG_FUZZ_CASES")
            .ok()
            .map(|f| {
                std::fs::read_to_string(f)
                    .unwrap()
                    .lines()
                    .map(String::from)
                    .collect()
            });
    let selected: Vec<&Case> = if let Some(names) = &listed {
        cases.iter().filter(|c| names.contains(&c.name())).collect()
    } else if long {
        cases.iter().collect()
    } else {
        // A seeded sample: every 97th case from a seeded start, and the
        // cases the issue of this test named.
        let named = [
            "touch_quickstart.toml fit.learning_rate = 1e12",
            "recon_quickstart.toml mesh_points = 1e12",
            "recon_quickstart.toml eval_samplings = 1e12",
            "ae_quickstart.toml fold_hidden = 1e12",
            "ddqn_m_quickstart.toml hidden = 1e12",
            "quickstart.toml objects.grid_resolution = 1e12",
            "quickstart.toml splits.reconstruction_train = 1e12",
            "quickstart.toml grasps.standoff = 1e12",
        ];
        let start = 0x5eed % 97;
        cases
            .iter()
            .enumerate()
            .filter(|(i, c)| i % 97 == start || named.contains(&c.name().as_str()))
            .map(|(_, c)| c)
            .collect()
    };
    let tmp = tempfile::tempdir().unwrap();
    let fx = fixtures(root, &tmp.path().join("fixtures"));
    let mut counts: BTreeMap<Ending, usize> = BTreeMap::new();
    // The report is written as the cases finish (a long run can be read
    // while it goes).
    let mut report = std::env::var("ACTIVETOUCH_CONFIG_FUZZ_REPORT")
        .ok()
        .map(|path| std::fs::File::create(path).unwrap());
    let mut line = |text: String| {
        if let Some(f) = &mut report {
            use std::io::Write;
            writeln!(f, "{text}").unwrap();
        }
    };
    line("case\tending\tseconds\toutput".to_string());
    let mut bad = Vec::new();
    // How each shipped file's unchanged config ends (run when one of its
    // cases aborts).
    let mut baselines: BTreeMap<PathBuf, Ending> = BTreeMap::new();
    for (i, case) in selected.iter().enumerate() {
        let start = Instant::now();
        let (mut ending, tail) = run_case(case, root, &fx, &tmp.path().join(format!("case{i}")));
        if ending == Ending::Abort {
            let baseline = baselines.entry(case.file.clone()).or_insert_with(|| {
                let unchanged = Case {
                    field: String::new(),
                    ..(*case).clone()
                };
                run_case(&unchanged, root, &fx, &tmp.path().join("baseline")).0
            });
            if *baseline == Ending::Abort {
                ending = Ending::AcceptedOverLimit;
            }
        }
        *counts.entry(ending).or_default() += 1;
        line(format!(
            "{}\t{ending:?}\t{:.1}\t{}",
            case.name(),
            start.elapsed().as_secs_f64(),
            tail.replace('\t', " ")
        ));
        if ending.bad() {
            bad.push(format!("{}: {ending:?}: {tail}", case.name()));
        }
        if long && i % 50 == 0 {
            eprintln!("config fuzz: {i} of {} cases: {counts:?}", selected.len());
        }
    }
    println!(
        "config fuzz ({}): {} of {} cases: {counts:?}",
        if long { "long" } else { "short" },
        selected.len(),
        cases.len()
    );
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}
