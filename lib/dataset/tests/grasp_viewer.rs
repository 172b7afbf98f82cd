//! The grasp viewer file reads back with the mcap crate: Foxglove schemas,
//! one message per grasp, poses as written.

use activetouch_dataset::stages::grasp_viewer::write_grasp_viewer;
use activetouch_geometry::MeshSource;
use activetouch_geometry::actions::paper_actions;
use activetouch_geometry::primitives::cuboid;
use activetouch_simulation::grasp::{GraspSettings, GraspWorld};
use activetouch_simulation::hand::HandModel;
use foxglove::schemas::FrameTransforms;
use prost::Message;

#[test]
fn grasp_viewer_round_trips() {
    let hand = HandModel::allegro_right().unwrap();
    let mesh = cuboid([0.25, 0.15, 0.1]);
    let mut world = GraspWorld::new(
        &hand,
        &mesh,
        &MeshSource::generated("box"),
        &GraspSettings::default(),
    )
    .unwrap();
    let grasps: Vec<_> = paper_actions().iter().map(|a| world.grasp(a)).collect();
    let dir = tempfile::tempdir().unwrap();
    let path =
        write_grasp_viewer(&dir.path().join("box_grasps.mcap"), &mesh, &hand, &grasps).unwrap();
    assert!(!dir.path().join("box_grasps.mcap.tmp").exists());

    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("indexed file");
    let mut topics: Vec<(String, String)> = summary
        .channels
        .values()
        .map(|c| (c.topic.clone(), c.schema.as_ref().unwrap().name.clone()))
        .collect();
    topics.sort();
    assert_eq!(
        topics,
        vec![
            ("/hand".to_string(), "foxglove.SceneUpdate".to_string()),
            ("/object".to_string(), "foxglove.SceneUpdate".to_string()),
            ("/tf".to_string(), "foxglove.FrameTransforms".to_string()),
        ]
    );
    let mut tf_count = 0;
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let m = message.unwrap();
        if m.channel.topic == "/tf" {
            let tf = FrameTransforms::decode(&m.data[..]).unwrap();
            let g = &grasps[(m.log_time / 1_000_000_000) as usize];
            assert_eq!(tf.transforms.len(), 5);
            let middle = &tf.transforms[2];
            assert_eq!(middle.child_frame_id, "middle_sensor");
            let t = middle.translation.as_ref().unwrap();
            let expected = g.sensor_poses[1].translation.vector;
            assert!(
                (t.x - expected.x as f64).abs() < 1e-6 && (t.z - expected.z as f64).abs() < 1e-6
            );
            tf_count += 1;
        }
    }
    assert_eq!(tf_count, 50);
}
