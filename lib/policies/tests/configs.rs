//! Every field of the policies' configs is checked at load: one error naming
//! the file, the field and its range; nothing is silently changed (a DDQN
//! memory of 0 is not "unlimited", 0 layers do not become 1, a checkpoint
//! interval of 0 does not become 1).

use activetouch_config::testing::{Case, check_cases};
use activetouch_config::{Validate, check};
use activetouch_policies::ddqn::DdqnConfig;
use activetouch_policies::fit::{DdqnGrid, SupervisedGrid, load_policy_config};
use activetouch_policies::policy::PolicyKind;
use activetouch_policies::supervised::SupervisedConfig;
use std::path::Path;

fn run_cases<T>(cases: &[Case])
where
    T: serde::de::DeserializeOwned + serde::Serialize + Default + Validate,
{
    check_cases::<T>(cases, &["seed"]);
}

#[test]
fn ddqn_config_fields_are_checked() {
    run_cases::<DdqnConfig>(&[
        "episodes = 0 → episodes = 0: must be at least 1",
        "adam_epsilon = -1.0 → adam_epsilon = -1: must be within 0 < x ≤ 1",
        "learning_rate = 0.0 → learning_rate = 0: must be within 0 < x ≤ 1",
        "learning_rate = 1e12 → learning_rate = 1000000000000: must be within 0 < x ≤ 1",
        "batch_size = 0 → batch_size = 0: must be within 1 ..= 65536",
        "batch_size = 1000000000000 → batch_size = 1000000000000: must be within 1 ..= 65536",
        "epsilon_decay = 0.0 → epsilon_decay = 0: must be within 0 < x ≤ 1",
        "epsilon_decay = 1.01 → epsilon_decay = 1.01",
        "epsilon_min = -0.1 → epsilon_min = -0.1: must be within 0 ..= 1",
        "discount = 1.5 → discount = 1.5: must be within 0 ..= 1",
        "hidden = 0 → hidden = 0: must be within 1 ..= 65536",
        "hidden = 1000000000000 → hidden = 1000000000000: must be within 1 ..= 65536",
        "hidden = 65536 → memory: the networks",
        "layers = 0 → layers = 0: must be within 1 ..= 1000",
        "layers = 1000000000000 → layers = 1000000000000: must be within 1 ..= 1000",
        "memory = 0 → memory = 0: must be within 12 ..= 100000000",
        "memory = 11 → memory = 11: must be within 12 ..= 100000000",
        "memory = 1000000000000 → memory = 1000000000000: must be within 12 ..= 100000000",
        "target_every = 0 → target_every = 0: must be at least 1",
        "gcn_layers = 0 → gcn_layers = 0: must be within 1 ..= 1000",
        "gcn_layers = 1000000000000 → gcn_layers = 1000000000000: must be within 1 ..= 1000",
        "gcn_shared = 0.0 → gcn_shared = 0",
        "gcn_shared = 0.001 → share at least one",
        "checkpoint_every = 0 → checkpoint_every = 0: must be at least 1",
    ]);
}

#[test]
fn supervised_config_fields_are_checked() {
    run_cases::<SupervisedConfig>(&[
        "epochs = 0 → epochs = 0: must be at least 1",
        "patience = 0 → patience = 0: must be at least 1",
        "batch_size = 0 → batch_size = 0: must be within 1 ..= 65536",
        "layers = 0 → layers = 0: must be within 1 ..= 1000",
        "layers = 1000000000000 → layers = 1000000000000: must be within 1 ..= 1000",
        "hidden = 0 → hidden = 0: must be within 1 ..= 65536",
        "hidden = 1000000000000 → hidden = 1000000000000: must be within 1 ..= 65536",
        "hidden = 65536 → memory: the five 3 × 65536 wide networks",
        "adam_epsilon = 0.0 → adam_epsilon = 0: must be within 0 < x ≤ 1",
        "learning_rate = inf → learning_rate = inf: must be within 0 < x ≤ 1",
    ]);
}

#[test]
fn grid_fields_are_checked() {
    run_cases::<DdqnGrid>(&[
        "layers = [0] → layers[0] = 0: must be within 1 ..= 1000",
        "layers = [1000000000000] → layers[0] = 1000000000000: must be within 1 ..= 1000",
        "epsilon_decay = [0.0] → epsilon_decay[0] = 0",
        "discount = [] → discount = []: must list at least one value",
        "hidden = [0] → hidden[0] = 0: must be within 1 ..= 65536",
        "hidden = [1000000000000] → hidden[0] = 1000000000000: must be within 1 ..= 65536",
        "memory = [0] → memory[0] = 0: must be within 1 ..= 100000000",
        "reward = [] → reward = []: must list at least one value",
    ]);
    run_cases::<SupervisedGrid>(&[
        "layers = [0] → layers[0] = 0: must be within 1 ..= 1000",
        "hidden = [] → hidden = []",
        "hidden = [1000000000000] → hidden[0] = 1000000000000: must be within 1 ..= 65536",
        "learning_rate = [-1.0] → learning_rate[0] = -1",
        "learning_rate = [1e12] → learning_rate[0] = 1000000000000: must be within 0 < x ≤ 1",
    ]);
}

/// The preset `configs/NAME.toml` of `policy` and its `[grid]` table
/// both read and pass their checks, as train-policy reads them.
fn check_preset<C, G>(configs: &Path, name: &str, policy: PolicyKind)
where
    C: serde::de::DeserializeOwned + Validate + Default,
    G: serde::de::DeserializeOwned + Validate + Default,
{
    let path = configs.join(format!("{name}.toml"));
    load_policy_config::<C, G>(Some(&path), policy).unwrap();
}

/// A field the policy does not read is refused, in the table or its grid,
/// with the reason (DDQN_m has no fully connected layers; DDQN_l no GCN).
#[test]
fn fields_a_policy_does_not_read_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ddqn_m.toml");
    std::fs::write(&path, "hidden = 32\nlayers = 2\n[grid]\nlayers = [2, 3]\n").unwrap();
    let e = load_policy_config::<DdqnConfig, DdqnGrid>(Some(&path), PolicyKind::DdqnM)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("ddqn_m.toml") && e.contains("2 bad fields"),
        "{e}"
    );
    assert!(
        e.contains("layers = 2: DDQN_m has no fully connected layers of its own")
            && e.contains("grid.layers = [2, 3]: DDQN_m"),
        "{e}"
    );
    std::fs::write(&path, "gcn_layers = 3\n").unwrap();
    let e = load_policy_config::<DdqnConfig, DdqnGrid>(Some(&path), PolicyKind::DdqnL)
        .unwrap_err()
        .to_string();
    assert!(e.contains("gcn_layers = 3: DDQN_l reads latents"), "{e}");
    // The same file is DDQN_m's own.
    load_policy_config::<DdqnConfig, DdqnGrid>(Some(&path), PolicyKind::DdqnM).unwrap();
}

#[test]
fn the_defaults_and_the_shipped_presets_are_valid() {
    check(&DdqnConfig::default(), Path::new("defaults")).unwrap();
    check(&SupervisedConfig::default(), Path::new("defaults")).unwrap();
    check(&DdqnGrid::default(), Path::new("defaults")).unwrap();
    check(&SupervisedGrid::default(), Path::new("defaults")).unwrap();
    let configs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/configs");
    for name in ["ddqn_quickstart", "ddqn_mid", "ddqn_paper"] {
        check_preset::<DdqnConfig, DdqnGrid>(&configs, name, PolicyKind::DdqnL);
    }
    for name in ["ddqn_m_quickstart", "ddqn_m_mid", "ddqn_m_paper"] {
        check_preset::<DdqnConfig, DdqnGrid>(&configs, name, PolicyKind::DdqnM);
    }
    for name in [
        "supervised_quickstart",
        "supervised_mid",
        "supervised_paper",
    ] {
        check_preset::<SupervisedConfig, SupervisedGrid>(&configs, name, PolicyKind::Supervised);
    }
    // The paper files hold the appendix's values and grids.
    let paper = |name: &str| -> toml::Table {
        std::fs::read_to_string(configs.join(name))
            .unwrap()
            .parse()
            .unwrap()
    };
    let (l, m) = (paper("ddqn_paper.toml"), paper("ddqn_m_paper.toml"));
    assert_eq!(l["batch_size"].as_integer(), Some(12));
    assert_eq!(m["batch_size"].as_integer(), Some(128));
    assert_eq!(l["grid"]["layers"].as_array().unwrap().len(), 2);
    assert_eq!(m["grid"]["hidden"].as_array().unwrap().len(), 2);
    assert!(m.get("layers").is_none() && l.get("gcn_layers").is_none());
    assert_eq!(l["episodes"].as_integer(), Some(500_000));
}

/// A job built in code is checked before any work, and a grid's every
/// combination before its first run (a memory smaller than a batch).
#[test]
fn a_policy_job_with_a_bad_config_is_refused_before_any_work() {
    use activetouch_policies::fit::{PolicyJob, train_policy, train_policy_grid};
    use activetouch_policies::policy::PolicyKind;
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let mut job = PolicyJob::new(PolicyKind::DdqnL, &dir.path().join("no_recon"), &out);
    job.ddqn.hidden = 0;
    let e = train_policy(&job, &|_| {}).unwrap_err().to_string();
    assert!(e.contains("hidden = 0"), "{e}");
    job.ddqn.hidden = 10;
    let grid = DdqnGrid {
        memory: vec![100, 5],
        ..DdqnGrid::default()
    };
    let e = format!(
        "{:#}",
        train_policy_grid(&job, &grid, &SupervisedGrid::default(), &|_| {}).unwrap_err()
    );
    assert!(
        e.contains("memory = 5: must be within 12 ..= 100000000"),
        "{e}"
    );
    assert!(!out.exists(), "nothing written");
}
