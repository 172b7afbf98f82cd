use super::*;
use activetouch_policies::fit::PolicyReport;
use std::path::{Path, PathBuf};

/// A policy run over `finals` (object id, CD after 5 actions; the
/// initial CD 1.0), as `report.json` holds it: its test row's last
/// percentage is the mean over the objects.
fn policy_run(policy: &str, finals: &[(u64, f64)]) -> (PathBuf, PolicyReport) {
    let episodes: Vec<serde_json::Value> = finals
        .iter()
        .map(|&(o, f)| {
            serde_json::json!({"object": o, "actions": [0, 1, 2, 3, 4],
                "chamfer": [1.0, 1.0, 1.0, 1.0, 1.0, f]})
        })
        .collect();
    let mean = 100.0 * finals.iter().map(|f| f.1).sum::<f64>() / finals.len() as f64;
    let test = serde_json::json!({"policy": policy, "objects": finals.len(),
        "chamfer": vec![1.0; 6], "percent_of_initial": [100.0, 100.0, 100.0, 100.0, 100.0, mean],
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

/// Random with two seeds and Oracle, on three objects: Random's
/// per-object CDs after 5 actions average 60% on every object, Oracle's are
/// 50, 40 and 30%.
fn random_and_oracle() -> Runs {
    Runs {
        policies: vec![
            policy_run("Random", &[(1, 0.5), (2, 0.6), (3, 0.7)]),
            policy_run("Random", &[(1, 0.7), (2, 0.6), (3, 0.5)]),
            policy_run("Oracle", &[(1, 0.5), (2, 0.4), (3, 0.3)]),
        ],
        ..Default::default()
    }
}

/// The paired comparison with Random, computed by hand: per-object
/// differences (Random's two seeds averaged first) 10, 20, 30 points →
/// mean 20, s = 10, half-width t(2) · 10/√3 = 4.303 · 5.7735.
#[test]
fn policies_are_compared_with_random_object_by_object() {
    let runs = random_and_oracle();
    let r = results(Path::new("."), &runs).unwrap();
    let oracle = r
        .policies
        .iter()
        .find(|c| c.policy == PolicyKind::Oracle)
        .unwrap();
    let d = oracle.vs_random.unwrap();
    assert_eq!(d.objects, 3);
    assert!((d.mean_diff - -20.0).abs() < 1e-9, "{d:?}");
    assert!((d.ci95 - 4.303 * 10.0 / 3f64.sqrt()).abs() < 1e-6, "{d:?}");
    let random = r
        .policies
        .iter()
        .find(|c| c.policy == PolicyKind::Random)
        .unwrap();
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

/// The policy table and the paired table against hand-computed cells
/// ([`random_and_oracle`]). Oracle's
/// objects 50, 40, 30% → mean 40, s = 10, half-width 4.303 · 10/√3 =
/// 24.84; Random's per-object means 60, 60, 60 → 60 ± 0; the paired
/// differences −10, −20, −30 → −20 with the same half-width.
#[test]
fn the_policy_tables_hold_hand_computed_cells() {
    let runs = random_and_oracle();
    let md = markdown(&results(Path::new("."), &runs).unwrap());
    assert!(md.contains("| setting | Oracle | Random |\n"), "{md}");
    assert!(
        md.contains("| T_G | 40.00 ± 24.84 | 60.00 ± 0.00 |\n"),
        "{md}"
    );
    assert!(
        md.contains("| T_G | Oracle | -20.00 | [-44.84, +4.84] | 3 |\n"),
        "{md}"
    );
    assert!(md.contains("Up to 2 run(s) per cell"), "{md}");
}

/// A run folder's parts are found by what they hold, whatever their
/// names; a report that does not parse is an error naming its folder.
#[test]
fn discovery_finds_the_dataset_and_the_runs_by_what_they_hold() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let write = |rel: &str, text: &str| {
        let path = d.join(rel);
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, text).unwrap();
    };
    write("data/manifest.json", r#"{"format": "activetouch-dataset"}"#);
    write("notes/readme.txt", "not a run");
    for (folder, policy) in [("b_random", "Random"), ("a_oracle", "Oracle")] {
        let (_, report) = policy_run(policy, &[(1, 0.5)]);
        write(
            &format!("{folder}/report.json"),
            &serde_json::to_string(&report).unwrap(),
        );
    }
    let runs = discover(d, Incomplete::Refuse).unwrap();
    assert_eq!(runs.dataset, Some(d.join("data")));
    let found: Vec<(PathBuf, PolicyKind)> = runs
        .policies
        .iter()
        .map(|(p, r)| (p.clone(), r.policy))
        .collect();
    assert_eq!(
        found,
        [
            (d.join("a_oracle"), PolicyKind::Oracle),
            (d.join("b_random"), PolicyKind::Random)
        ]
    );
    assert!(runs.touch.is_none() && runs.recon.is_empty() && runs.autoencoders.is_empty());

    write("c_bad/report.json", r#"{"policy": "Random", "test": 3}"#);
    write("d_unfinished/config.toml", "seed = 0\n");
    write("e_empty/report.json", "{}");
    write("f_cut/report.json", r#"{"policy": "Ran"#);
    let e = format!("{:#}", discover(d, Incomplete::Refuse).unwrap_err());
    for needle in [
        "4 run folders cannot be read",
        "c_bad/report.json: not a policy report",
        "d_unfinished: it has no report.json: the run did not finish",
        "e_empty/report.json: not the report of any trainer",
        "f_cut/report.json: not valid JSON",
        "--leave-out-incomplete",
    ] {
        assert!(e.contains(needle), "{needle:?} not in {e}");
    }
    // Left out, each is named, and the readable runs are all there.
    let runs = discover(d, Incomplete::LeaveOut).unwrap();
    let left: Vec<&Path> = runs.left_out.iter().map(|l| l.folder.as_path()).collect();
    assert_eq!(
        left,
        ["c_bad", "d_unfinished", "e_empty", "f_cut"].map(|f| d.join(f))
    );
    assert_eq!(runs.policies.len(), 2);
    let e = discover(&d.join("missing"), Incomplete::Refuse)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no such run folder"), "{e}");
}

/// Objects fall in their thinness class (bounds inclusive below), each
/// class's % of none is the mean of its objects' ratios, and a class
/// without objects is left out.
#[test]
fn thinness_classes_average_their_objects_ratios() {
    use crate::predictions::thinness_classes;
    let thinness = [0.1, 0.15, 0.2, 0.9, 1.0];
    let curve = |first: f64, last: f64| vec![first, first, first, first, first, last];
    let per_object = [
        curve(2.0, 1.0),
        curve(4.0, 1.0),
        curve(4.0, 3.0),
        curve(1.0, 0.5),
        curve(1.0, 1.5),
    ];
    let classes = thinness_classes(&thinness, &per_object);
    let bounds: Vec<(f64, f64, usize)> = classes
        .iter()
        .map(|c| (c.lower, c.upper, c.objects))
        .collect();
    assert_eq!(bounds, [(0.0, 0.15, 1), (0.15, 0.3, 2), (0.5, 1.0, 2)]);
    assert_eq!(
        classes[0].percent_of_none,
        [100.0; 5].iter().copied().chain([50.0]).collect::<Vec<_>>()
    );
    assert!(
        (classes[1].percent_of_none[5] - 50.0).abs() < 1e-12,
        "(25 + 75) / 2"
    );
    assert!(
        (classes[2].percent_of_none[5] - 100.0).abs() < 1e-12,
        "(50 + 150) / 2"
    );
    assert!(classes[0].half_width[5].is_nan(), "one object: no interval");
    assert!(classes[1].half_width[5] > 0.0);
}
