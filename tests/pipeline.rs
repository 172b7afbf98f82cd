//! The whole pipeline end to end at toy scale: `tools/quickstart.sh` with
//! a 6-object recipe and tiny presets, on the tools this test build made;
//! then the report's files exist and its numbers are finite.

use std::path::Path;

#[path = "support/cli.rs"]
mod cli;

#[path = "support/fuzz.rs"]
mod fuzz;
use fuzz::fuzz_dataset;

#[test]
fn the_quickstart_pipeline_runs_end_to_end_and_reports_finite_numbers() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    // The 6-object recipe and the tiny presets (tests/data/toy_pipeline).
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/toy_pipeline");
    let recipe = data.join("toy.toml");
    let configs = data.join("configs");
    let bin = Path::new(env!("CARGO_BIN_EXE_gen-dataset"))
        .parent()
        .unwrap();
    let out = root.join("run");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/quickstart.sh");
    let pipeline = || {
        let run = std::process::Command::new("bash")
            .arg(&script)
            .env("RECIPE", &recipe)
            .env("OUT", &out)
            .env("CONFIGS", &configs)
            .env("BIN", bin)
            .env("SEEDS", "0 1")
            .output()
            .unwrap();
        let log = format!(
            "{}\n{}",
            String::from_utf8_lossy(&run.stdout),
            String::from_utf8_lossy(&run.stderr)
        );
        assert!(run.status.success(), "{log}");
        assert!(log.contains("the report is"), "{log}");
        log
    };
    pipeline();

    let report = out.join("report");
    let md = std::fs::read_to_string(report.join("report.md")).unwrap();
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report.join("results.json")).unwrap())
            .unwrap();
    println!("{md}");
    // Every setting's random and greedy rows, the T_G policy row with every
    // policy, the autoencoder row and the touch CD, all finite.
    for setting in ["t_p", "t_g", "vt_p", "vt_g"] {
        for table in ["random", "greedy"] {
            let row = results[table][setting].as_array().unwrap_or_else(|| {
                panic!("results.json has no {table} row for {setting}: {results}")
            });
            assert_eq!(row.len(), 6);
            assert!(row.iter().all(|v| v.as_f64().unwrap().is_finite()));
        }
    }
    let cells = results["policies"].as_array().unwrap();
    for policy in activetouch_policies::policy::PolicyKind::TABLE_ORDER {
        let cell = cells
            .iter()
            .find(|c| c["setting"] == "t_g" && c["policy"] == policy.label())
            .unwrap_or_else(|| panic!("no T_G cell for {}", policy.label()));
        assert!(cell["mean"].as_f64().unwrap().is_finite(), "{cell}");
    }
    let random = cells
        .iter()
        .find(|c| c["setting"] == "t_g" && c["policy"] == "Random")
        .unwrap();
    assert_eq!(random["runs"].as_array().unwrap().len(), 2, "two seeds");
    assert!(results["autoencoder"]["t_g"].as_array().unwrap().len() == 6);
    // Each setting's touch model against its touch-blind twin.
    for setting in ["t_p", "t_g", "vt_p", "vt_g"] {
        let row = results["touch_vs_blind"][setting]
            .as_array()
            .unwrap_or_else(|| panic!("no touch-vs-blind row for {setting}"));
        assert_eq!(row.len(), 6);
        assert!(row.iter().all(|v| v.as_f64().unwrap().is_finite()));
    }
    assert!(results["touch_test_chamfer"].as_f64().unwrap().is_finite());
    // Every setting's yardsticks and shapes, and the exported predictions.
    for setting in ["t_p", "t_g", "vt_p", "vt_g"] {
        let b = &results["baselines"][setting];
        for column in [
            "model_no_touch",
            "model",
            "nearest_training_object",
            "direct_fit",
        ] {
            let mean = b[column]["mean"].as_f64();
            assert!(mean.is_some_and(f64::is_finite), "{setting} {column}: {b}");
        }
        let shape = &results["shapes"][setting];
        assert!(
            shape["truth_thinness"]
                .as_array()
                .is_some_and(|v| !v.is_empty()),
            "{setting}: {shape}"
        );
        let exported = report.join("predictions").join(setting);
        assert!(
            exported.join("predictions.mcap").is_file(),
            "{}",
            exported.display()
        );
        let plys = std::fs::read_dir(&exported)
            .unwrap()
            .filter(|e| {
                e.as_ref()
                    .unwrap()
                    .path()
                    .extension()
                    .is_some_and(|x| x == "ply")
            })
            .count();
        assert!(plys >= 7, "{plys} PLY files in {}", exported.display());
    }
    assert!(md.contains("convex hull of touches"), "{md}");
    assert!(md.contains("Is the shape taken?"), "{md}");
    for f in results["figures"].as_array().unwrap() {
        let path = report.join(f.as_str().unwrap());
        assert!(
            std::fs::metadata(&path).unwrap().len() > 1000,
            "{}",
            path.display()
        );
    }
    assert!(
        results["figures"].as_array().unwrap().len() >= 6,
        "Figure 1, four Figure 3 panels and Figure 4"
    );
    assert!(md.contains("| T_G |"), "{md}");

    // A second run finds every stage done: nothing is retrained, and the
    // report's numbers are the same.
    let log = pipeline();
    for trainer in [
        "train-touch: epoch",
        "train-recon: epoch",
        "train-ae: epoch",
        "fitting",
    ] {
        assert!(!log.contains(trainer), "{trainer} ran again:\n{log}");
    }
    let again: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report.join("results.json")).unwrap())
            .unwrap();
    assert_eq!(again["policies"], results["policies"]);
    assert_eq!(again["greedy"], results["greedy"]);

    // Every stage's shards of the pipeline's dataset (touch charts and the
    // four oracle stages too) damaged at random: verify and the reader
    // report, never crash.
    let dataset = out.join("dataset");
    let (crashes, reported) = fuzz_dataset(&dataset, 120, 0x0dd);
    println!(
        "fuzz: 120 damaged shards of every stage, {} crashes, {reported} reported",
        crashes.len()
    );
    assert!(crashes.is_empty(), "{}", crashes.join("\n"));
    let verify = cli::gen_dataset()
        .arg("verify")
        .arg(&dataset)
        .output()
        .unwrap();
    assert!(verify.status.success(), "the loop restored every file");
}
