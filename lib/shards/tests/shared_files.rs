//! The files every worker of a dataset writes (`plan.json`, `recipe.toml`,
//! `manifest.json`): any number of writers at once, all succeed, a reader
//! never sees a partial file, exactly one creates a create-once file.

use activetouch_shards::manifest::{
    Published, publish_once, remove_stale_tmp_files, write_atomically,
};

#[test]
fn many_writers_at_once_all_succeed_and_one_creates() {
    for trial in 0..20 {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("plan.json");
        let bytes = format!(
            "{{\"trial\": {trial}, \"pad\": \"{}\"}}",
            "x".repeat(100_000)
        );
        let barrier = std::sync::Barrier::new(16);
        let results: Vec<Published> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..16)
                .map(|_| {
                    s.spawn(|| {
                        barrier.wait();
                        publish_once(&path, bytes.as_bytes()).unwrap()
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        assert_eq!(
            results.iter().filter(|&&r| r == Published::Written).count(),
            1,
            "trial {trial}: {results:?}"
        );
        assert_eq!(std::fs::read_to_string(&path).unwrap(), bytes);
        // Replacing writers at once, with readers: every read is whole.
        std::thread::scope(|s| {
            for _ in 0..8 {
                s.spawn(|| write_atomically(&path, bytes.as_bytes()).unwrap());
                s.spawn(|| assert_eq!(std::fs::read_to_string(&path).unwrap(), bytes));
            }
        });
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["plan.json"], "no temporary file left");
    }
}

#[test]
fn stale_temporary_files_of_killed_writers_are_removed() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("grasps")).unwrap();
    std::fs::write(dir.path().join(".plan.json.123-0.tmp"), "x").unwrap();
    std::fs::write(dir.path().join("grasps/.shard-00001.json.9-4.tmp"), "x").unwrap();
    std::fs::write(dir.path().join("grasps/shard-00001.json"), "kept").unwrap();
    assert_eq!(remove_stale_tmp_files(dir.path()).unwrap(), 2);
    assert!(dir.path().join("grasps/shard-00001.json").exists());
}
