//! Every message type of the format written to a shard and read back
//! exactly, by random access and by streaming.

use activetouch_geometry::primitives::icosphere;
use activetouch_shards::foxglove_convert::{
    camera_calibration, color, frame_transform, mesh_of_scene, mesh_scene, point_cloud,
    points_of_cloud, rgb8_image, rgb8_of_image,
};
use activetouch_shards::layout::{action_time_ns, object_time_ns, topic};
use activetouch_shards::schema::{
    CameraModel, FingerTouch, GraspOutcome, ObjectInfo, Outcome, Pose, file_descriptor_set,
};
use activetouch_shards::{McapFile, ShardReader};
use foxglove::messages::{CameraCalibration, FrameTransforms, PointCloud, RawImage, SceneUpdate};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use prost::Message;
use prost_types::FileDescriptorSet;

#[test]
fn every_message_type_round_trips_through_a_shard() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("shard.mcap");
    let mesh = icosphere(0.2, 2);
    let points: Vec<[f32; 3]> = (0..1000)
        .map(|i| [i as f32 * 1e-3, -(i as f32) * 2e-3, 0.125 + i as f32 * 1e-7])
        .collect();
    let rgb: Vec<u8> = (0..121 * 121 * 3).map(|i| (i * 7 % 251) as u8).collect();
    let pose = Isometry3::from_parts(
        Translation3::new(0.1, -0.2, 0.3),
        UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3),
    );
    let info = ObjectInfo {
        object_id: 3,
        split: "test".into(),
        description: "union of box + cone".into(),
        family: "union".into(),
        part_families: vec!["box".into(), "cone".into()],
        attempt: 2,
        vertex_count: 162,
        triangle_count: 320,
        surface_area_m2: 0.5,
        volume_m3: 0.03,
        ground_truth_points: 1000,
        ..Default::default()
    };
    let camera = CameraModel {
        object_id: 3,
        fov_y_degrees: 60.0,
        width: 256,
        height: 256,
        near: 0.01,
        far: 10.0,
        camera_to_object: Some(Pose::from_isometry(&pose)),
        object_color: vec![0.1, 0.2, 0.3],
        ambient: 0.3,
        lights_xyzi: vec![0.6, 0.6, 0.6, 1.0],
    };
    let grasp = example_grasp(&pose);
    let (t0, t1) = (object_time_ns(3), action_time_ns(3, 49));
    let scene = mesh_scene(&mesh, "object_3", "object", color(1.0, 0.5, 0.0, 1.0), t0);
    let cloud = point_cloud(&points, "object", t1);
    let image = rgb8_image(&rgb, 121, 121, "middle_sensor", t1);
    let calibration = camera_calibration(60.0, 256, 256, "vision_camera_optical", t0);
    let tf = FrameTransforms {
        transforms: vec![frame_transform("object", "hand", &pose, t1)],
    };

    let mut file = McapFile::create_with_chunk_size(&path, 4096).unwrap();
    file.write(topic::OBJECT_INFO, t0, &info).unwrap();
    file.write(topic::OBJECT_MESH, t0, &scene).unwrap();
    file.write(topic::VISION_CAMERA, t0, &camera).unwrap();
    file.write(topic::VISION_CALIBRATION, t0, &calibration)
        .unwrap();
    file.write(topic::GRASP_OUTCOME, t1, &grasp).unwrap();
    file.write(topic::TF, t1, &tf).unwrap();
    file.write(&topic::touch_image(1), t1, &image).unwrap();
    file.write(&topic::touch_points(1), t1, &cloud).unwrap();
    assert_eq!(file.counts().values().sum::<u64>(), 8);
    file.finish().unwrap();

    let shard = ShardReader::open(&path).unwrap();
    assert_eq!(
        shard.decode::<ObjectInfo>(topic::OBJECT_INFO, t0).unwrap(),
        info
    );
    let read_scene: SceneUpdate = shard.decode(topic::OBJECT_MESH, t0).unwrap();
    assert_eq!(read_scene, scene);
    assert_eq!(mesh_of_scene(&read_scene).unwrap(), mesh);
    assert_eq!(
        shard
            .decode::<CameraModel>(topic::VISION_CAMERA, t0)
            .unwrap(),
        camera
    );
    assert_eq!(
        shard
            .decode::<CameraCalibration>(topic::VISION_CALIBRATION, t0)
            .unwrap(),
        calibration
    );
    let read_grasp: GraspOutcome = shard.decode(topic::GRASP_OUTCOME, t1).unwrap();
    assert_eq!(read_grasp, grasp);
    assert_eq!(read_grasp.fingers[1].outcome(), Outcome::Touch);
    let read_pose = read_grasp.hand_to_object.unwrap().to_isometry();
    assert!((read_pose.translation.vector - pose.translation.vector).norm() < 1e-7);
    assert!(read_pose.rotation.angle_to(&pose.rotation) < 1e-6);
    assert_eq!(shard.decode::<FrameTransforms>(topic::TF, t1).unwrap(), tf);
    let read_image: RawImage = shard.decode(&topic::touch_image(1), t1).unwrap();
    assert_eq!(rgb8_of_image(&read_image).unwrap(), rgb);
    let read_cloud: PointCloud = shard.decode(&topic::touch_points(1), t1).unwrap();
    assert_eq!(
        points_of_cloud(&read_cloud).unwrap(),
        points,
        "bit-exact points"
    );
    // Absent keys are None; schemas carry their names.
    assert!(shard.raw(topic::OBJECT_INFO, t1).unwrap().is_none());
    assert_eq!(
        shard.schema_name(topic::GRASP_OUTCOME).as_deref(),
        Some("activetouch.GraspOutcome")
    );
    assert_eq!(
        shard.schema_name(&topic::touch_image(1)).as_deref(),
        Some("foxglove.RawImage")
    );
    // Streaming gives the same messages in write order.
    let streamed: Vec<_> = shard.messages().map(|m| m.unwrap()).collect();
    let topics: Vec<&str> = streamed.iter().map(|m| m.topic.as_str()).collect();
    assert_eq!(
        topics,
        [
            "/object/info",
            "/object/mesh",
            "/vision/camera",
            "/vision/calibration",
            "/grasp/outcome",
            "/tf",
            "/touch/middle/image",
            "/touch/middle/points"
        ]
    );
    assert_eq!(
        streamed[4].data,
        shard.raw(topic::GRASP_OUTCOME, t1).unwrap().unwrap()
    );
}

/// A grasp outcome with every field set (each of its 9 tags on the wire).
fn example_grasp(pose: &Isometry3<f32>) -> GraspOutcome {
    GraspOutcome {
        object_id: 3,
        action: 49,
        placed: true,
        hit_point: vec![0.1, 0.2, 0.3],
        hit_normal: vec![0.0, 0.6, 0.8],
        hand_to_object: Some(Pose::from_isometry(pose)),
        backoff_m: 0.002,
        joint_angles: (0..16).map(|j| j as f32 * 0.1).collect(),
        fingers: (0..4)
            .map(|f| FingerTouch {
                finger: f,
                finger_name: format!("f{f}"),
                outcome: if f == 1 {
                    Outcome::Touch
                } else {
                    Outcome::NoTouch
                } as i32,
                physics_contact: f < 2,
                contact_pixels: f * 100,
                sensor_to_object: Some(Pose::from_isometry(pose)),
            })
            .collect(),
    }
}

#[test]
fn the_descriptor_names_every_rust_field_with_its_tag() {
    let set = FileDescriptorSet::decode(file_descriptor_set()).unwrap();
    let file = &set.file[0];
    assert_eq!(file.package(), "activetouch");
    let names: Vec<&str> = file.message_type.iter().map(|m| m.name()).collect();
    assert_eq!(
        names,
        [
            "Pose",
            "ObjectInfo",
            "CameraModel",
            "FingerTouch",
            "GraspOutcome",
            "TouchChart",
            "TouchCharts",
            "OracleStep",
            "OracleTable"
        ]
    );
    // A message encoded by prost has exactly the tags the descriptor lists.
    let g = example_grasp(&Isometry3::identity());
    let bytes = g.encode_to_vec();
    assert_eq!(GraspOutcome::decode(bytes.as_slice()).unwrap(), g);
    let tags = top_level_tags(&bytes);
    let described: Vec<u32> = file.message_type[4]
        .field
        .iter()
        .map(|f| f.number() as u32)
        .collect();
    assert!(tags.iter().all(|t| described.contains(t)), "{tags:?}");
    assert_eq!(tags.len(), 9);
}

/// The distinct field numbers at the top level of an encoded message.
fn top_level_tags(mut bytes: &[u8]) -> Vec<u32> {
    let mut tags = Vec::new();
    while !bytes.is_empty() {
        let key = prost::encoding::decode_varint(&mut bytes).unwrap();
        let (tag, wire) = ((key >> 3) as u32, key & 7);
        match wire {
            0 => {
                prost::encoding::decode_varint(&mut bytes).unwrap();
            }
            1 => bytes = &bytes[8..],
            5 => bytes = &bytes[4..],
            2 => {
                let len = prost::encoding::decode_varint(&mut bytes).unwrap() as usize;
                bytes = &bytes[len..];
            }
            _ => panic!("wire type {wire}"),
        }
        if !tags.contains(&tag) {
            tags.push(tag);
        }
    }
    tags
}
