//! Fault injection on the trainers, seeded and bounded: every trainer
//! (touch, recon, ae, DDQN_l, supervised) killed at every phase of an
//! epoch and of a checkpoint write (`ACTIVETOUCH_CRASH_AT`, see
//! `activetouch_training::run::interrupt`) and at seeded random instants
//! (SIGKILL), then resumed, must end with the bytes of a run never killed;
//! a run folder has one process at a time; damaged weights and reports are
//! refused, naming the file.
//!
//! One toy pipeline (6 objects) is made once and shared by the tests, in
//! `target/tmp/fault_injection`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

#[path = "support/cli.rs"]
mod cli;
use cli::{gen_dataset, ok, run_ok};

const CRASH: &str = "ACTIVETOUCH_CRASH_AT";

/// The toy pipeline: `ROOT/dataset` with touch charts, and the upstream
/// runs `touch`, `recon` (T_G) and `ae`; configs in `ROOT/configs`.
fn toy() -> &'static Path {
    static ROOT: OnceLock<PathBuf> = OnceLock::new();
    ROOT.get_or_init(|| {
        // One folder under the build's scratch space, made afresh by each
        // run of the tests (so no run leaves more than one behind).
        let root = Path::new(env!("CARGO_TARGET_TMPDIR")).join("fault_injection");
        if root.exists() {
            std::fs::remove_dir_all(&root).unwrap();
        }
        std::fs::create_dir_all(&root).unwrap();
        let configs = root.join("configs");
        std::fs::create_dir_all(&configs).unwrap();
        let toy = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/toy_pipeline");
        // The toy presets with a few more epochs (and networks, episodes),
        // so that a kill lands between checkpoints as well as before the
        // first and after the last.
        let fit = "[fit]\nepochs = 3\nbatch_size = 4\npatience = 3\n";
        std::fs::write(
            configs.join("touch.toml"),
            format!(
                "chart_points = 100\nground_truth_points = 100\nmax_train_touches = 8\n\
                 max_validation_touches = 4\n{fit}"
            ),
        )
        .unwrap();
        let recon = std::fs::read_to_string(toy.join("configs/recon_quickstart.toml")).unwrap();
        let recon = recon
            .replace("epochs = 1", "epochs = 3")
            .replace("patience = 1", "patience = 3");
        std::fs::write(configs.join("recon.toml"), recon).unwrap();
        let ae = std::fs::read_to_string(toy.join("configs/ae_quickstart.toml")).unwrap();
        let ae = ae
            .replace("epochs = 1", "epochs = 3")
            .replace("patience = 1", "patience = 3");
        std::fs::write(configs.join("ae.toml"), ae).unwrap();
        std::fs::write(
            configs.join("ddqn.toml"),
            "episodes = 6\nbatch_size = 2\nepsilon_decay = 0.9\nhidden = 8\nmemory = 50\n\
             target_every = 2\ncheckpoint_every = 2\n",
        )
        .unwrap();
        std::fs::write(
            configs.join("supervised.toml"),
            "epochs = 2\npatience = 2\nbatch_size = 2\nlayers = 2\nhidden = 8\n",
        )
        .unwrap();
        let dataset = root.join("dataset");
        run_ok(
            gen_dataset()
                .arg("--recipe")
                .arg(toy.join("toy.toml"))
                .arg("--out")
                .arg(&dataset),
        );
        run_ok(&mut Trainer::Touch.command(&root, &root.join("touch")));
        run_ok(
            gen_dataset()
                .arg("touch-charts")
                .arg(&dataset)
                .arg("--touch-model")
                .arg(root.join("touch")),
        );
        run_ok(&mut Trainer::Recon.command(&root, &root.join("recon")));
        run_ok(&mut Trainer::Ae.command(&root, &root.join("ae")));
        root
    })
}

/// The trainers under test.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Trainer {
    Touch,
    Recon,
    Ae,
    DdqnL,
    Supervised,
}

impl Trainer {
    /// The trainer's command on the toy pipeline `root`, into `out`.
    fn command(self, root: &Path, out: &Path) -> Command {
        let bin = |name: &str| {
            Path::new(env!("CARGO_BIN_EXE_gen-dataset"))
                .parent()
                .unwrap()
                .join(name)
        };
        let configs = root.join("configs");
        let dataset = root.join("dataset");
        let mut c = match self {
            Trainer::Touch => {
                let mut c = Command::new(bin("train-touch"));
                c.arg("--config").arg(configs.join("touch.toml"));
                c
            }
            Trainer::Recon => {
                let mut c = Command::new(bin("train-recon"));
                c.arg("--config")
                    .arg(configs.join("recon.toml"))
                    .args(["--setting", "t_g"]);
                c
            }
            Trainer::Ae => {
                let mut c = Command::new(bin("train-ae"));
                c.arg("--config")
                    .arg(configs.join("ae.toml"))
                    .arg("--recon")
                    .arg(root.join("recon"));
                c
            }
            Trainer::DdqnL | Trainer::Supervised => {
                let (policy, config) = match self {
                    Trainer::DdqnL => ("ddqn_l", "ddqn.toml"),
                    _ => ("supervised", "supervised.toml"),
                };
                let mut c = Command::new(bin("train-policy"));
                c.args(["--policy", policy])
                    .arg("--config")
                    .arg(configs.join(config))
                    .arg("--recon")
                    .arg(root.join("recon"))
                    .arg("--ae")
                    .arg(root.join("ae"));
                c
            }
        };
        c.arg("--dataset").arg(dataset).arg("--out").arg(out);
        c.env_remove(CRASH);
        c
    }

    /// Where a kill is injected: every phase of an epoch (or episode, or
    /// network) and of a checkpoint write, at the first and at a later
    /// one (a checkpoint replacing an older one), and the report.
    fn kill_points(self) -> &'static [&'static str] {
        match self {
            Trainer::Touch | Trainer::Recon | Trainer::Ae => &[
                "step#1",
                "step#2",
                "validated#1",
                "best-weights#1",
                "logged#1",
                "checkpoint-files#1",
                "checkpoint-synced#1",
                "checkpoint-swapping#1",
                "checkpoint-swapped#1",
                "curves#1",
                "validated#2",
                "logged#2",
                "checkpoint-files#2",
                "checkpoint-swapping#2",
                "checkpoint-swapped#2",
                "checkpoint-swapped#3",
                "curves#3",
                "report#1",
            ],
            Trainer::DdqnL => &[
                "update#1",
                "update#4",
                "validated#1",
                "checkpoint-files#1",
                "checkpoint-synced#1",
                "checkpoint-swapping#1",
                "checkpoint-swapped#1",
                "validated#2",
                "checkpoint-swapping#2",
                "checkpoint-swapped#3",
                "report#1",
            ],
            Trainer::Supervised => &[
                "step#1",
                "step#3",
                "checkpoint-files#1",
                "checkpoint-synced#1",
                "checkpoint-swapping#1",
                "checkpoint-swapped#1",
                "checkpoint-swapping#2",
                "checkpoint-swapped#3",
                "checkpoint-swapped#5",
                "report#1",
            ],
        }
    }
}

/// Keys of the reports and metrics that hold timings or the run's own
/// path (they differ between any two runs).
/// (A policy's counts of reconstructions computed and answered from its
/// cache are this process's work: a resumed run starts with an empty
/// cache.)
const VARYING: [&str; 8] = [
    "seconds",
    "examples_per_second",
    "data_wait_seconds",
    "reconstructions_per_second",
    "reconstructions_computed",
    "reconstructions_cached",
    "run",
    "out",
];

fn without_varying(mut v: serde_json::Value) -> serde_json::Value {
    match &mut v {
        serde_json::Value::Object(map) => {
            for k in VARYING {
                map.remove(k);
            }
            for value in map.values_mut() {
                *value = without_varying(value.take());
            }
        }
        serde_json::Value::Array(items) => {
            for value in items.iter_mut() {
                *value = without_varying(value.take());
            }
        }
        _ => {}
    }
    v
}

/// What a finished run folder holds that must not depend on a kill: every
/// weights file and picture byte for byte, the reports and the metrics
/// log without their timings (the checkpoint folder is left out: burn
/// writes random parameter ids into model.bpk).
fn outcome(dir: &Path) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if path.is_dir() || name == "lock" {
            continue;
        }
        let value = if name.ends_with(".json") {
            let v: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
            without_varying(v).to_string()
        } else if name.ends_with(".jsonl") {
            std::fs::read_to_string(&path)
                .unwrap()
                .lines()
                .map(|l| without_varying(serde_json::from_str(l).unwrap()).to_string() + "\n")
                .collect()
        } else {
            use sha2::Digest;
            let bytes = std::fs::read(&path).unwrap();
            format!("{:x}", sha2::Sha256::digest(&bytes))
        };
        out.insert(name, value);
    }
    out
}

fn text(out: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// A small seeded generator (splitmix64) for the random instants.
struct Seeded(u64);

impl Seeded {
    fn below(&mut self, n: u64) -> u64 {
        self.0 = self.0.wrapping_add(0x9e3779b97f4a7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58476d1ce4e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d049bb133111eb);
        (z ^ (z >> 31)) % n.max(1)
    }
}

/// Kills `trainer` at each of its kill points (each must be reached) and
/// at `random_kills` seeded instants, resumes each, and compares with an
/// uninterrupted run.
fn sweep(trainer: Trainer, random_kills: usize) {
    let root = toy();
    let base = root.join("sweep").join(format!("{trainer:?}"));
    std::fs::create_dir_all(&base).unwrap();
    let reference = base.join("reference");
    let started = std::time::Instant::now();
    ok(&trainer.command(root, &reference).output().unwrap());
    let duration = started.elapsed();
    let expected = outcome(&reference);
    assert!(
        expected.contains_key("report.json"),
        "{:?}",
        expected.keys()
    );
    let mut landed = 0;
    let resume_and_compare = |dir: &Path, what: &str| {
        let resumed = trainer.command(root, dir).arg("--resume").output().unwrap();
        let log = text(&resumed);
        assert!(
            resumed.status.success(),
            "{trainer:?} killed at {what}: --resume failed:\n{log}"
        );
        let got = outcome(dir);
        for (name, value) in &expected {
            assert_eq!(
                got.get(name),
                Some(value),
                "{trainer:?} killed at {what}: {name} differs from the uninterrupted run's\n{log}"
            );
        }
        assert_eq!(
            got.keys().collect::<Vec<_>>(),
            expected.keys().collect::<Vec<_>>(),
            "{trainer:?} killed at {what}"
        );
        // (A touch CNN's folder is 140 MB: only the reference is kept.)
        std::fs::remove_dir_all(dir).unwrap();
        log
    };
    for point in trainer.kill_points() {
        let dir = base.join(point.replace('#', "_"));
        let killed = trainer
            .command(root, &dir)
            .env(CRASH, point)
            .output()
            .unwrap();
        assert!(
            !killed.status.success(),
            "{trainer:?} never reached the kill point {point} (update its list)"
        );
        let log = text(&killed);
        assert!(
            log.contains(&format!("crash point {point}")),
            "{trainer:?} at {point} failed otherwise:\n{log}"
        );
        landed += 1;
        let resumed = resume_and_compare(&dir, point);
        // The killed process's PID is still in the lock file: taken over.
        assert!(
            resumed.contains("which no longer holds it (killed?): taken over"),
            "{trainer:?} at {point}: no note of the stale lock:\n{resumed}"
        );
    }
    let mut random = Seeded(0x6b696c6c ^ trainer as u64);
    let window = duration.as_millis() as u64;
    for k in 0..random_kills {
        let dir = base.join(format!("random_{k}"));
        let wait = std::time::Duration::from_millis(random.below(window));
        let mut child = trainer
            .command(root, &dir)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(wait);
        let _ = child.kill();
        let _ = child.wait();
        landed += 1;
        // A folder killed before it held a config is a fresh start.
        resume_and_compare(&dir, &format!("a random instant ({} ms)", wait.as_millis()));
    }
    println!(
        "{trainer:?}: {landed} kills ({} named points, {random_kills} random instants), every \
         resumed run identical to the uninterrupted one",
        landed - random_kills
    );
}

#[test]
fn a_touch_run_killed_at_any_phase_resumes_to_the_same_bytes() {
    sweep(Trainer::Touch, 3);
}

#[test]
fn a_recon_run_killed_at_any_phase_resumes_to_the_same_bytes() {
    sweep(Trainer::Recon, 3);
}

#[test]
fn an_ae_run_killed_at_any_phase_resumes_to_the_same_bytes() {
    sweep(Trainer::Ae, 2);
}

#[test]
fn a_ddqn_run_killed_at_any_phase_resumes_to_the_same_bytes() {
    sweep(Trainer::DdqnL, 2);
}

#[test]
fn a_supervised_run_killed_at_any_phase_resumes_to_the_same_bytes() {
    sweep(Trainer::Supervised, 2);
}

/// Copies the folder `from` to `to` (files and sub-folders).
fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let path = entry.unwrap().path();
        let dest = to.join(path.file_name().unwrap());
        if path.is_dir() {
            copy_tree(&path, &dest);
        } else {
            std::fs::copy(&path, &dest).unwrap();
        }
    }
}

/// The epochs `metrics.jsonl` of `dir` logs, in order.
fn logged_epochs(dir: &Path) -> Vec<u64> {
    std::fs::read_to_string(dir.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["epoch"]
                .as_u64()
                .unwrap()
        })
        .collect()
}

#[test]
fn a_run_folder_is_trained_by_one_process_at_a_time() {
    let root = toy();
    let base = root.join("locks");
    let reference = base.join("reference");
    ok(&Trainer::Touch.command(root, &reference).output().unwrap());
    let dir = base.join("touch");
    // A run killed after its first epoch.
    let killed = Trainer::Touch
        .command(root, &dir)
        .env(CRASH, "curves#1")
        .output()
        .unwrap();
    assert!(!killed.status.success(), "{}", text(&killed));
    // This process holds the lock, as a live trainer would: refused, naming
    // it.
    {
        use std::io::Write;
        let mut held = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(dir.join("lock"))
            .unwrap();
        held.try_lock().unwrap();
        held.set_len(0).unwrap();
        writeln!(held, "{}", std::process::id()).unwrap();
        let refused = Trainer::Touch
            .command(root, &dir)
            .arg("--resume")
            .output()
            .unwrap();
        let e = text(&refused);
        assert!(!refused.status.success(), "{e}");
        assert!(
            e.contains(&format!(
                "process {} is training in this run folder",
                std::process::id()
            )),
            "{e}"
        );
        held.set_len(0).unwrap();
    }
    // Two resumes started together: any that does not train is refused
    // with the holder named, and the run ends as one never interrupted,
    // each epoch logged once.
    let spawn = || {
        Trainer::Touch
            .command(root, &dir)
            .arg("--resume")
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (a, b) = (spawn(), spawn());
    let outputs = [a.wait_with_output().unwrap(), b.wait_with_output().unwrap()];
    assert!(
        outputs.iter().any(|o| o.status.success()),
        "{}\n{}",
        text(&outputs[0]),
        text(&outputs[1])
    );
    for o in outputs.iter().filter(|o| !o.status.success()) {
        assert!(
            text(o).contains("is training in this run folder"),
            "{}",
            text(o)
        );
    }
    run_ok(Trainer::Touch.command(root, &dir).arg("--resume"));
    assert_eq!(logged_epochs(&dir), [0, 1, 2]);
    assert_eq!(outcome(&dir), outcome(&reference));
}

/// Sets the first weight of the safetensors file `path` to `value` and
/// records the SHA-256 of the data so changed: a file whose digest holds
/// but whose values do not (as a diverged training would write).
fn nan_weight_with_matching_digest(path: &Path, value: f32) {
    use sha2::Digest;
    let bytes = std::fs::read(path).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let mut header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let mut data = bytes[8 + n..].to_vec();
    data[..4].copy_from_slice(&value.to_le_bytes());
    header["__metadata__"]["activetouch.data_sha256"] =
        format!("{:x}", sha2::Sha256::digest(&data)).into();
    let mut text = serde_json::to_vec(&header).unwrap();
    while !text.len().is_multiple_of(8) {
        text.push(b' ');
    }
    let mut out = (text.len() as u64).to_le_bytes().to_vec();
    out.extend(text);
    out.extend(data);
    std::fs::write(path, out).unwrap();
}

#[test]
fn damaged_weights_are_refused_naming_the_file() {
    let root = toy();
    let base = root.join("damaged");
    let dataset = base.join("dataset");
    copy_tree(&root.join("dataset"), &dataset);
    // A copied run folder makes the same charts: every shard is kept.
    let copy = base.join("touch_copy");
    copy_tree(&root.join("touch"), &copy);
    std::fs::remove_file(copy.join("lock")).ok();
    let kept = run_ok(
        gen_dataset()
            .arg("touch-charts")
            .arg(&dataset)
            .arg("--touch-model")
            .arg(&copy),
    );
    assert!(kept.contains("touch-charts: 0 shards made"), "{kept}");
    let charts = |model: &Path| {
        let out = gen_dataset()
            .arg("touch-charts")
            .arg(&dataset)
            .arg("--touch-model")
            .arg(model)
            .output()
            .unwrap();
        assert!(!out.status.success(), "{}", text(&out));
        text(&out)
    };
    // A changed byte of the tensor data: the recorded SHA-256 disagrees.
    let touch = base.join("touch");
    copy_tree(&root.join("touch"), &touch);
    let weights = touch.join("best.safetensors");
    let mut bytes = std::fs::read(&weights).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0x40;
    std::fs::write(&weights, &bytes).unwrap();
    let e = charts(&touch);
    assert!(
        e.contains(&weights.display().to_string()) && e.contains("SHA-256"),
        "{e}"
    );
    // A NaN weight whose digest matches: its values are checked.
    copy_tree(&root.join("touch"), &touch);
    nan_weight_with_matching_digest(&weights, f32::NAN);
    let e = charts(&touch);
    assert!(
        e.contains(&weights.display().to_string()) && e.contains("are not finite"),
        "{e}"
    );
    // A finite weight so large the charts land metres away: refused too.
    copy_tree(&root.join("touch"), &touch);
    nan_weight_with_matching_digest(&weights, 1e36);
    let e = charts(&touch);
    assert!(
        e.contains(&weights.display().to_string()) && e.contains("m from the object"),
        "{e}"
    );
    // None of these refusals touched the charts already made.
    let verified = run_ok(gen_dataset().arg("verify").arg(&dataset));
    assert!(verified.contains("no problems"), "{verified}");
    nan_weight_with_matching_digest(&weights, f32::NAN);
    // --resume of the finished run with that weight: refused, not a NaN
    // test loss.
    std::fs::remove_file(touch.join("report.json")).unwrap();
    let resumed = Command::new(env!("CARGO_BIN_EXE_train-touch"))
        .arg("--config")
        .arg(root.join("configs/touch.toml"))
        .arg("--dataset")
        .arg(&dataset)
        .arg("--out")
        .arg(&touch)
        .arg("--resume")
        .output()
        .unwrap();
    let e = text(&resumed);
    assert!(
        !resumed.status.success() && e.contains("are not finite"),
        "{e}"
    );
    // The charts the intact model made are still there and verify.
    let verified = run_ok(gen_dataset().arg("verify").arg(&dataset));
    assert!(verified.contains("no problems"), "{verified}");
    // A NaN weight in a reconstruction model: every tool reading it refuses.
    let recon = base.join("recon");
    copy_tree(&root.join("recon"), &recon);
    std::fs::remove_file(recon.join("lock")).ok();
    let recon_weights = recon.join("best.safetensors");
    nan_weight_with_matching_digest(&recon_weights, f32::NAN);
    let bin = Path::new(env!("CARGO_BIN_EXE_train-policy"));
    let out = Command::new(bin)
        .args(["--policy", "random", "--recon"])
        .arg(&recon)
        .arg("--dataset")
        .arg(&dataset)
        .arg("--out")
        .arg(base.join("policy_random"))
        .output()
        .unwrap();
    let e = text(&out);
    assert!(
        !out.status.success()
            && e.contains(&recon_weights.display().to_string())
            && e.contains("are not finite"),
        "{e}"
    );
    let out = gen_dataset()
        .arg("oracle")
        .arg(&dataset)
        .arg("--recon")
        .arg(&recon)
        .output()
        .unwrap();
    let e = text(&out);
    assert!(!out.status.success() && e.contains("are not finite"), "{e}");
}

/// `evaluate --run dir` without the slow parts (the direct fit, the
/// exported predictions), with `extra` options.
fn evaluate(dir: &Path, extra: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_evaluate"))
        .arg("--run")
        .arg(dir)
        .args(["--direct-fit-steps", "0", "--export-predictions", "0"])
        .args(extra)
        .output()
        .unwrap()
}

#[test]
fn evaluate_refuses_a_run_whose_report_is_missing_or_damaged() {
    let root = toy();
    let base = root.join("evaluate");
    std::fs::create_dir_all(&base).unwrap();
    #[cfg(unix)]
    for name in ["dataset", "recon"] {
        std::os::unix::fs::symlink(root.join(name), base.join(name)).unwrap();
    }
    copy_tree(&root.join("touch"), &base.join("touch"));
    let policy = base.join("policy_random_t_g_seed0");
    run_ok(
        Command::new(env!("CARGO_BIN_EXE_train-policy"))
            .args(["--policy", "random", "--recon"])
            .arg(base.join("recon"))
            .arg("--dataset")
            .arg(base.join("dataset"))
            .arg("--out")
            .arg(&policy),
    );
    let evaluate = |extra: &[&str]| evaluate(&base, extra);
    ok(&evaluate(&[]));
    // A report cut short, and a run without its report.
    let report = policy.join("report.json");
    let text_of = std::fs::read_to_string(&report).unwrap();
    std::fs::write(&report, &text_of[..text_of.len() / 2]).unwrap();
    std::fs::remove_file(base.join("touch/report.json")).unwrap();
    let refused = evaluate(&[]);
    let e = text(&refused);
    assert!(!refused.status.success(), "{e}");
    assert!(
        e.contains(&format!("{}: not valid JSON", report.display()))
            && e.contains(&format!(
                "{}: it has no report.json",
                base.join("touch").display()
            ))
            && e.contains("--leave-out-incomplete"),
        "{e}"
    );
    // Left out on request: said on stderr and in the report.
    let left = evaluate(&["--leave-out-incomplete"]);
    let log = text(&left);
    assert!(left.status.success(), "{log}");
    assert!(log.contains("left out"), "{log}");
    let md = std::fs::read_to_string(base.join("report/report.md")).unwrap();
    assert!(
        md.contains("## Left out") && md.contains("policy_random_t_g_seed0"),
        "{md}"
    );
}

#[test]
fn evaluate_finds_the_dataset_the_runs_trained_on() {
    // Runs kept apart from their dataset (a `runs/` folder): the recon
    // run's config names the dataset, and evaluate reads it from there.
    let root = toy();
    let base = root.join("apart/runs");
    let recon = base.join("recon_t_g");
    copy_tree(&root.join("recon"), &recon);
    let config = recon.join("config.toml");
    let text = std::fs::read_to_string(&config).unwrap();
    let dataset = root.join("dataset");
    let text: String = text
        .lines()
        .map(|l| {
            if l.starts_with("dataset = ") {
                format!("dataset = {:?}\n", dataset.display().to_string())
            } else {
                format!("{l}\n")
            }
        })
        .collect();
    std::fs::write(&config, text).unwrap();
    ok(&evaluate(&base, &[]));
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(base.join("report/results.json")).unwrap())
            .unwrap();
    let named = results["dataset"].as_str().unwrap_or_default();
    assert_eq!(
        std::fs::canonicalize(named).ok(),
        std::fs::canonicalize(&dataset).ok(),
        "{results}"
    );
    assert!(
        results["baselines"]["t_g"].is_object(),
        "the dataset was read: {results}"
    );
}

#[test]
fn a_signal_stops_a_trainer_saying_where_and_the_run_resumes() {
    use std::io::{BufRead, BufReader};
    let root = toy();
    let base = root.join("signals");
    std::fs::create_dir_all(&base).unwrap();
    let config = base.join("touch_long.toml");
    let preset = std::fs::read_to_string(root.join("configs/touch.toml")).unwrap();
    std::fs::write(
        &config,
        preset
            .replace("epochs = 3", "epochs = 200")
            .replace("patience = 3", "patience = 200"),
    )
    .unwrap();
    let dir = base.join("touch");
    for (signal, status) in [("TERM", 143), ("INT", 130)] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_train-touch"))
            .arg("--config")
            .arg(&config)
            .arg("--dataset")
            .arg(root.join("dataset"))
            .arg("--out")
            .arg(&dir)
            .args(if signal == "INT" {
                &["--resume"][..]
            } else {
                &[]
            })
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
        // After an epoch has been checkpointed.
        let mut log = String::new();
        for line in lines.by_ref() {
            let line = line.unwrap();
            log.push_str(&line);
            log.push('\n');
            if line.contains(": train ") {
                break;
            }
        }
        let sent = Command::new("kill")
            .arg(format!("-{signal}"))
            .arg(child.id().to_string())
            .status()
            .unwrap();
        assert!(sent.success());
        for line in lines {
            log.push_str(&line.unwrap());
            log.push('\n');
        }
        let exit = child.wait().unwrap();
        assert_eq!(exit.code(), Some(status), "SIG{signal}:\n{log}");
        assert!(
            log.contains(&format!("train-touch: stopped by SIG{signal} at epoch"))
                && log.contains("keeps its checkpoint after")
                && log.contains("--resume continues from there"),
            "SIG{signal}:\n{log}"
        );
        // Stopped cleanly: the lock names no process.
        assert_eq!(std::fs::read_to_string(dir.join("lock")).unwrap(), "");
    }
    let resumed = Command::new(env!("CARGO_BIN_EXE_train-touch"))
        .arg("--config")
        .arg(&config)
        .arg("--dataset")
        .arg(root.join("dataset"))
        .arg("--out")
        .arg(&dir)
        .args(["--resume"])
        .env(CRASH, "curves#1")
        .output()
        .unwrap();
    // (Stopped once more after one epoch: the resumed run goes on.)
    let log = text(&resumed);
    assert!(
        log.contains("resuming after epoch") && !log.contains("note:"),
        "{log}"
    );
}
