//! A dataset written by `generate` reads back exactly what the pipeline
//! computed: meshes, ground truth, vision images, grasp outcomes, touch
//! images and local points, by random access, by streaming, and from two
//! threads at once.

use activetouch_config::protocol::Split;
use std::path::Path;

use activetouch_dataset::LoadedRecipe;
use activetouch_dataset::recipe::Recipe;
use activetouch_dataset::sensing::sense_grasps;
use activetouch_dataset::stages::generate::{GenerateOptions, generate};
use activetouch_geometry::MeshSource;
use activetouch_geometry::actions::paper_actions;
use activetouch_geometry::rng::derive_seed_path;
use activetouch_geometry::sample::sample_surface;
use activetouch_objects::ObjectCatalog;
use activetouch_rendering::renderer::DepthRenderer;
use activetouch_rendering::vision::VisionSetup;
use activetouch_rendering::vision::object_color;
use activetouch_shards::Dataset;
use activetouch_shards::schema::{Outcome, Pose};
use activetouch_simulation::grasp::{FingerOutcome, GraspWorld};

#[test]
fn a_generated_dataset_reads_back_exactly() {
    let tmp = tempfile::tempdir().unwrap();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/rb.toml");
    let recipe: LoadedRecipe = activetouch_dataset::recipe::load_recipe(&path).unwrap();
    let out = tmp.path().join("ds");
    let report = generate(&recipe, &GenerateOptions::everything(out.clone())).unwrap();
    assert_eq!(report.made.len(), 3);
    check(&recipe.recipe, &out, recipe.dir());
}

fn check(r: &Recipe, out: &Path, dir: &Path) {
    let dataset = Dataset::open(out).unwrap();
    let catalog = ObjectCatalog::new(&r.objects, r.seed, dir).unwrap();
    let renderer = DepthRenderer::new(true);
    let hand = r.hand.load(dir).unwrap();
    let mut all_touches = Vec::new();
    for id in 0..2 {
        let object = catalog.object(id).unwrap();
        let read = dataset.object(id).unwrap();
        assert_eq!(read.mesh, object.mesh);
        let cloud = sample_surface(
            &object.mesh,
            800,
            derive_seed_path(
                r.seed,
                &[activetouch_geometry::rng::streams::GROUND_TRUTH, id],
            ),
        );
        assert_eq!(read.ground_truth, cloud);
        let vision = dataset.vision(id).unwrap();
        let image = renderer.vision(
            &object.mesh,
            &VisionSetup::default(),
            object_color(r.seed, id),
        );
        assert_eq!(vision.rgb, image.rgb);
        assert_eq!(vision.camera.width, 256);

        let mut world =
            GraspWorld::new(&hand, &object.mesh, &MeshSource::generated("o"), &r.grasps).unwrap();
        let mut records: Vec<_> = paper_actions().iter().map(|a| world.grasp(a)).collect();
        let readings = sense_grasps(&renderer, &object.mesh, &mut records);
        for (a, (record, touches)) in records.iter().zip(&readings).enumerate() {
            let g = dataset.grasp(id, a).unwrap();
            assert_eq!(g.placed, record.placement.is_some());
            assert_eq!(g.joint_angles, record.joint_angles);
            for (f, touch) in touches.iter().enumerate() {
                let t = dataset.touch(id, a, f).unwrap();
                let expected = match record.fingers[f] {
                    FingerOutcome::Touch => Outcome::Touch,
                    FingerOutcome::NoTouch => Outcome::NoTouch,
                    FingerOutcome::NoIntersection => Outcome::NoIntersection,
                };
                assert_eq!(t.outcome, expected);
                assert_eq!(t.image, touch.image());
                // Derived on read through the stored pose (f64 in the
                // file, renormalised on read), as the reader derives them.
                let stored_pose = Pose::from_isometry(&touch.sensor_to_object).to_isometry();
                let points: Vec<[f32; 3]> = touch
                    .depth
                    .local_points(&stored_pose)
                    .iter()
                    .map(|p| [p.x, p.y, p.z])
                    .collect();
                assert_eq!(t.local_points, points);
                // And within a micrometre of the points of the unrounded pose.
                for (p, q) in t.local_points.iter().zip(touch.local_points()) {
                    assert!((0..3).all(|k| (p[k] - q[k]).abs() < 1e-6), "{p:?} vs {q:?}");
                }
                assert_eq!(
                    t.sensor_to_object.translation,
                    record.sensor_poses[f].translation
                );
                all_touches.push(t);
            }
        }
    }
    // Streaming over the splits gives the same records, in order.
    let mut streamed = Vec::new();
    for split in [Split::ReconstructionTrain, Split::Test] {
        let ids = dataset.split(split).unwrap().to_vec();
        let from_stream: Vec<_> = dataset
            .touches(split)
            .unwrap()
            .map(|t| t.unwrap())
            .collect();
        for id in &ids {
            assert_eq!(
                from_stream.iter().filter(|t| t.object_id == *id).count(),
                200
            );
        }
        assert!(from_stream.iter().all(|t| ids.contains(&t.object_id)));
        streamed.extend(from_stream);
    }
    streamed.sort_by_key(|t| (t.object_id, t.action, t.finger));
    assert_eq!(streamed, all_touches);
    // Two threads reading at once through one Dataset.
    std::thread::scope(|s| {
        let handles: Vec<_> = (0..2)
            .map(|k| {
                let dataset = &dataset;
                s.spawn(move || {
                    (0..50)
                        .map(|a| dataset.touch(k, a, 1).unwrap().image.len())
                        .sum::<usize>()
                })
            })
            .collect();
        for h in handles {
            assert_eq!(h.join().unwrap(), 50 * 121 * 121 * 3);
        }
    });
    // Bad requests name the folder and the problem.
    let e = dataset.touch(0, 50, 0).unwrap_err().to_string();
    assert!(e.contains("actions are 0..50"), "{e}");
    let e = "train".parse::<Split>().unwrap_err();
    assert!(e.contains("no split \"train\""), "{e}");
}
