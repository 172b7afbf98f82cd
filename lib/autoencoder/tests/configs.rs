//! Every field of every trainer's config is checked at load: a value outside
//! its range is one error naming the file, the field and the range; none is
//! silently changed. Each numeric field has a refusal case here, and a
//! field added without one fails its type's test.

use activetouch_autoencoder::train::AeConfig;
use activetouch_config::check;
use activetouch_config::testing::{Case, cases, check_cases};
use activetouch_recon::train::ReconConfig;
use activetouch_touch_cnn::train::TouchConfig;
use activetouch_training::run::{RunOptions, TrainerConfig};
use std::path::Path;

/// Fields that take any value (seeds; `max_*` limits where 0 means all).
const ANY: &[&str] = &[
    "seed",
    "max_train_touches",
    "max_validation_touches",
    "max_train_objects",
    "max_validation_objects",
    "max_test_objects",
];

/// The refusal cases of a config: the fields every trainer has, then the
/// files named (tests/cases/NAME.txt).
fn cases_of(files: &[&'static str]) -> Vec<Case> {
    let mut all = cases(include_str!("cases/fit.txt"));
    for &text in files {
        all.extend(cases(text));
    }
    all
}

fn touch_cases() -> Vec<Case> {
    cases_of(&[include_str!("cases/touch.txt")])
}

fn recon_cases() -> Vec<Case> {
    cases_of(&[
        include_str!("cases/gcn.txt"),
        include_str!("cases/recon.txt"),
    ])
}

fn ae_cases() -> Vec<Case> {
    cases_of(&[include_str!("cases/gcn.txt"), include_str!("cases/ae.txt")])
}

#[test]
fn the_defaults_and_the_shipped_presets_are_valid() {
    check(&TouchConfig::default(), Path::new("defaults")).unwrap();
    check(&ReconConfig::default(), Path::new("defaults")).unwrap();
    check(&AeConfig::default(), Path::new("defaults")).unwrap();
    let configs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/configs");
    for name in ["touch_paper", "touch_quickstart", "touch_mid"] {
        TouchConfig::load(&configs.join(format!("{name}.toml"))).unwrap();
    }
    // Every shipped reconstruction preset, the per-setting ones included.
    let mut recon = 0;
    for entry in std::fs::read_dir(&configs).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if name.starts_with("recon_") && name.ends_with(".toml") {
            ReconConfig::load(&path).unwrap();
            recon += 1;
        }
    }
    assert!(recon >= 6, "{recon} reconstruction presets in {configs:?}");
    for name in ["ae_paper", "ae_quickstart", "ae_mid"] {
        AeConfig::load(&configs.join(format!("{name}.toml"))).unwrap();
    }
}

/// (Each also fails on a numeric field without a refusal case.)
#[test]
fn touch_config_fields_are_checked() {
    check_cases::<TouchConfig>(&touch_cases(), ANY);
}

#[test]
fn recon_config_fields_are_checked() {
    check_cases::<ReconConfig>(&recon_cases(), ANY);
}

#[test]
fn autoencoder_config_fields_are_checked() {
    check_cases::<AeConfig>(&ae_cases(), ANY);
}

#[test]
fn several_bad_fields_are_one_error_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("recon.toml");
    std::fs::write(
        &path,
        "eval_points = 0\n[fit]\nepochs = 0\n[gcn]\nlayers = 0\nhidden = 8\nshared = 0.5\n",
    )
    .unwrap();
    let e = format!("{:#}", ReconConfig::load(&path).unwrap_err());
    assert!(
        e.contains("recon.toml") && e.contains("3 bad fields"),
        "{e}"
    );
    for f in ["fit.epochs = 0", "eval_points = 0", "gcn.layers = 0"] {
        assert!(e.contains(f), "{f} in {e}");
    }
}

/// A trainer given a bad config in code (or through a command-line
/// override) refuses it before touching the run folder.
#[test]
fn trainers_refuse_a_bad_config_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let options = RunOptions::new(&out, false, &|_| {});
    let refused = |result: anyhow::Result<()>, field: &str| {
        let e = result.unwrap_err().to_string();
        assert!(e.contains(field), "{e}");
        assert!(!out.exists(), "nothing written");
    };
    let config = ReconConfig {
        eval_points: 0,
        ..ReconConfig::default()
    };
    refused(
        activetouch_recon::train::train(&config, &options).map(drop),
        "eval_points = 0",
    );
    let config = AeConfig {
        gcn: activetouch_recon::layers::GcnShape {
            layers: 0,
            hidden: 8,
            shared: 0.5,
        },
        ..AeConfig::default()
    };
    refused(
        activetouch_autoencoder::train::train(&config, &options).map(drop),
        "gcn.layers = 0",
    );
}

/// A `[fit]` given in part keeps the trainer's own defaults (the
/// appendix's), not one shared default, for the fields it leaves out.
#[test]
fn a_fit_table_given_in_part_keeps_the_trainers_defaults() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("recon.toml");
    std::fs::write(&path, "[fit]\nepochs = 3\n").unwrap();
    let fit = ReconConfig::load(&path).unwrap().fit;
    let defaults = ReconConfig::default().fit;
    assert_eq!(fit.epochs, 3);
    assert_eq!(
        (fit.learning_rate, fit.batch_size, fit.patience),
        (
            defaults.learning_rate,
            defaults.batch_size,
            defaults.patience
        )
    );
}

/// Config files and run folders written before `[fit]` (its fields at the
/// top level) read as the same config; a field given in both places is
/// refused, naming it.
#[test]
fn the_layout_before_fit_reads_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let (old, new) = (dir.path().join("old.toml"), dir.path().join("new.toml"));
    std::fs::write(
        &old,
        "learning_rate = 0.01\nepochs = 5\ndevice = \"cpu\"\nseed = 2\n",
    )
    .unwrap();
    std::fs::write(
        &new,
        "seed = 2\n[fit]\nlearning_rate = 0.01\nepochs = 5\ndevice = \"cpu\"\n",
    )
    .unwrap();
    assert_eq!(
        TouchConfig::load(&old).unwrap(),
        TouchConfig::load(&new).unwrap()
    );
    std::fs::write(&old, "epochs = 5\n[fit]\nepochs = 6\n").unwrap();
    let e = format!("{:#}", TouchConfig::load(&old).unwrap_err());
    assert!(
        e.contains("old.toml") && e.contains("epochs is given both"),
        "{e}"
    );
}

/// A run folder of an earlier version (its config.toml in the layout before
/// `[fit]`) resumes with the same config, its config.toml untouched; another
/// config is still refused.
#[test]
fn a_run_folder_in_the_layout_before_fit_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let config = AeConfig {
        dataset: dir.path().join("dataset"),
        recon: dir.path().join("recon"),
        ..AeConfig::default()
    };
    let fresh = RunOptions::new(&out, false, &|_| {});
    config.open_run(&fresh).unwrap();
    // The same config as an earlier version stored it.
    let stored = std::fs::read_to_string(out.join("config.toml")).unwrap();
    let mut table: toml::Table = toml::from_str(&stored).unwrap();
    let fit = table.remove("fit").unwrap();
    table.extend(fit.as_table().unwrap().clone());
    let legacy = toml::to_string(&table).unwrap();
    std::fs::write(out.join("config.toml"), &legacy).unwrap();
    assert_eq!(AeConfig::from_run(&out).unwrap().fit, config.fit);
    let resume = RunOptions::new(&out, true, &|_| {});
    config.open_run(&resume).unwrap();
    assert_eq!(
        std::fs::read_to_string(out.join("config.toml")).unwrap(),
        legacy
    );
    let other = AeConfig {
        seed: 7,
        ..config.clone()
    };
    let e = format!("{:#}", other.open_run(&resume).err().unwrap());
    assert!(e.contains("another configuration"), "{e}");
}
