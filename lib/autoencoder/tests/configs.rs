//! Every field of every trainer's config is checked at load: a value outside
//! its range is one error naming the file, the field and the range; none is
//! silently changed. Each numeric field has a refusal case here, and a
//! field added without one fails its type's test.

use activetouch_autoencoder::train::AeConfig;
use activetouch_config::check;
use activetouch_config::testing::{Case, check_cases};
use activetouch_recon::train::ReconConfig;
use activetouch_touch_cnn::train::TouchConfig;
use activetouch_training::run::TrainerConfig;
use std::path::Path;

fn gcn_cases() -> Vec<Case> {
    vec![
        "gcn.layers = 0 → gcn.layers = 0: must be at least 1",
        "gcn.hidden = 0 → gcn.hidden = 0: must be at least 1",
        "gcn.shared = 0.0 → gcn.shared = 0: must be within 0 < x ≤ 1",
        "gcn.shared = 1.5 → gcn.shared = 1.5: must be within 0 < x ≤ 1",
        "gcn.shared = 0.0001 → must share at least one",
        "grid.layers = [] → grid.layers = []: must list at least one value",
        "grid.layers = [0] → grid.layers[0] = 0: must be at least 1",
        "grid.hidden = [0] → grid.hidden[0] = 0: must be at least 1",
        "grid.shared = [2.0] → grid.shared[0] = 2: must be within 0 < x ≤ 1",
    ]
}

fn common_cases() -> Vec<Case> {
    vec![
        "learning_rate = 0.0 → learning_rate = 0: must be a finite number above 0",
        "learning_rate = -1e-3 → learning_rate = -0.001: must be a finite number above 0",
        "learning_rate = nan → learning_rate = NaN: must be a finite number above 0",
        "adam_epsilon = 0.0 → adam_epsilon = 0: must be a finite number above 0",
        "epochs = 0 → epochs = 0: must be at least 1",
        "batch_size = 0 → batch_size = 0: must be at least 1",
        "patience = 0 → patience = 0: must be at least 1",
        "device = \"gpu\" → device = \"gpu\": must be one of cpu",
    ]
}

/// Fields that take any value (seeds; `max_*` limits where 0 means all).
const ANY: &[&str] = &[
    "seed",
    "max_train_touches",
    "max_validation_touches",
    "max_train_objects",
    "max_validation_objects",
    "max_test_objects",
];

fn touch_cases() -> Vec<Case> {
    let mut cases = common_cases();
    cases.extend([
        "chart_points = 0 → chart_points = 0: must be at least 1",
        "ground_truth_points = 0 → ground_truth_points = 0: must be at least 1",
        "grid.learning_rate = [] → grid.learning_rate = []",
        "grid.learning_rate = [0.0] → grid.learning_rate[0] = 0",
        "grid.batch_size = [0] → grid.batch_size[0] = 0: must be at least 1",
    ]);
    cases
}

fn recon_cases() -> Vec<Case> {
    let mut cases = common_cases();
    cases.extend(gcn_cases());
    cases.extend([
        "mesh_points = 0 → mesh_points = 0: must be at least 1",
        "ground_truth_points = 0 → ground_truth_points = 0: must be at least 1",
        "eval_points = 0 → eval_points = 0: must be at least 1",
        "eval_samplings = 0 → eval_samplings = 0: must be at least 1",
        "f1_threshold = 0.0 → f1_threshold = 0: must be a finite number above 0",
        "architecture.touch_locality_m = -0.05 → architecture.touch_locality_m = -0.05: must be a finite number at or above 0",
        "architecture.mask_init_std = 0.0 → architecture.mask_init_std = 0: must be a finite number above 0",
    ]);
    cases
}

fn ae_cases() -> Vec<Case> {
    let mut cases = common_cases();
    cases.extend(gcn_cases());
    cases.extend([
        "fold_hidden = 0 → fold_hidden = 0: must be at least 1",
        "input_points = 0 → input_points = 0: must be at least 1",
    ]);
    cases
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
    for name in [
        "recon_paper",
        "recon_quickstart",
        "recon_mid",
        "recon_mid_vt_p",
        "recon_mid_vt_g",
    ] {
        ReconConfig::load(&configs.join(format!("{name}.toml"))).unwrap();
    }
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
        "epochs = 0\neval_points = 0\n[gcn]\nlayers = 0\nhidden = 8\nshared = 0.5\n",
    )
    .unwrap();
    let e = format!("{:#}", ReconConfig::load(&path).unwrap_err());
    assert!(
        e.contains("recon.toml") && e.contains("3 bad fields"),
        "{e}"
    );
    for f in ["epochs = 0", "eval_points = 0", "gcn.layers = 0"] {
        assert!(e.contains(f), "{f} in {e}");
    }
}

/// A trainer given a bad config in code (or through a command-line
/// override) refuses it before touching the run folder.
#[test]
fn trainers_refuse_a_bad_config_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let config = ReconConfig {
        eval_points: 0,
        ..ReconConfig::default()
    };
    let e = activetouch_recon::train::train(&config, &out, false, &|_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("eval_points = 0"), "{e}");
    assert!(!out.exists(), "nothing written");
    let config = AeConfig {
        gcn: activetouch_recon::layers::GcnShape {
            layers: 0,
            hidden: 8,
            shared: 0.5,
        },
        ..AeConfig::default()
    };
    let e = activetouch_autoencoder::train::train(&config, &out, false, &|_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("gcn.layers = 0"), "{e}");
    assert!(!out.exists(), "nothing written");
}
