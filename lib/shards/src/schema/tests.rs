use super::*;
use prost::Message;
use prost_types::FileDescriptorSet;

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
    let g = GraspOutcome {
        object_id: 7,
        action: 3,
        placed: true,
        hit_point: vec![1.0, 2.0, 3.0],
        hit_normal: vec![0.0, 0.0, 1.0],
        hand_to_object: Some(Pose::default()),
        backoff_m: 0.01,
        joint_angles: vec![0.5; 16],
        fingers: vec![FingerTouch {
            finger: 1,
            finger_name: "middle".into(),
            outcome: Outcome::Touch as i32,
            physics_contact: true,
            contact_pixels: 10,
            sensor_to_object: Some(Pose::default()),
        }],
    };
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

#[test]
fn the_embedded_schema_is_the_proto_file_in_datasets() {
    // Every message and field of datasets/activetouch.proto, by name and
    // number, is in the embedded descriptor (and nothing else is).
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../datasets/activetouch.proto"
    );
    let text = std::fs::read_to_string(path).unwrap();
    let mut in_proto: Vec<String> = Vec::new();
    let mut message = String::new();
    for line in text.lines().map(str::trim) {
        if line.starts_with("//") {
            continue;
        }
        if let Some(rest) = line.strip_prefix("message ") {
            message = rest.trim_end_matches(" {").to_string();
        } else if let Some((left, number)) = line.split_once(" = ") {
            let name = left.split_whitespace().last().unwrap();
            let number = number.trim_end_matches(';');
            if !message.is_empty() {
                in_proto.push(format!("{message}.{name}={number}"));
            }
        } else if line == "}" {
            message.clear();
        }
    }
    let set = FileDescriptorSet::decode(file_descriptor_set()).unwrap();
    let embedded: Vec<String> = set.file[0]
        .message_type
        .iter()
        .flat_map(|m| {
            m.field
                .iter()
                .map(move |f| format!("{}.{}={}", m.name(), f.name(), f.number()))
        })
        .collect();
    assert_eq!(embedded, in_proto);
    assert!(
        set.file[0].source_code_info.is_none(),
        "no comments embedded"
    );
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
