use super::*;
use prost::Message;
use prost_types::FileDescriptorSet;

/// The wire format the datasets on disk were written in (format versions
/// 1 and 2): every message's fields with their types and numbers, and the
/// outcome enum. Renaming, renumbering, retyping or dropping a field of
/// `datasets/activetouch.proto` fails here; adding one means adding it here.
const WIRE_FORMAT: &[&str] = &[
    "Pose: double px=1, double py=2, double pz=3, double qx=4, double qy=5, double qz=6, double qw=7",
    "ObjectInfo: uint64 object_id=1, string split=2, string description=3, string family=4, \
     repeated string part_families=5, uint32 attempt=6, string source_file=7, uint32 vertex_count=8, \
     uint32 triangle_count=9, double surface_area_m2=10, double volume_m3=11, \
     uint32 ground_truth_points=12, string skipped_reason=13",
    "CameraModel: uint64 object_id=1, double fov_y_degrees=2, uint32 width=3, uint32 height=4, \
     double near=5, double far=6, Pose camera_to_object=7, repeated float object_color=8, \
     float ambient=9, repeated float lights_xyzi=10",
    "FingerTouch: uint32 finger=1, string finger_name=2, Outcome outcome=3, bool physics_contact=4, \
     uint32 contact_pixels=5, Pose sensor_to_object=6",
    "GraspOutcome: uint64 object_id=1, uint32 action=2, bool placed=3, repeated double hit_point=4, \
     repeated double hit_normal=5, Pose hand_to_object=6, double backoff_m=7, \
     repeated float joint_angles=8, repeated FingerTouch fingers=9",
    "TouchChart: uint32 finger=1, Outcome outcome=2, repeated float vertices=3",
    "TouchCharts: uint64 object_id=1, uint32 action=2, repeated TouchChart charts=3",
    "OracleStep: uint32 chosen_action=1, repeated double chamfer=2",
    "OracleTable: uint64 object_id=1, string setting=2, double initial_chamfer=3, \
     repeated OracleStep steps=4",
    "enum Outcome: OUTCOME_UNSPECIFIED=0, TOUCH=1, NO_TOUCH=2, NO_INTERSECTION=3",
];

#[test]
fn the_embedded_schema_keeps_the_datasets_wire_format() {
    use prost_types::field_descriptor_proto::{Label, Type};
    let set = FileDescriptorSet::decode(file_descriptor_set()).unwrap();
    let file = &set.file[0];
    let mut described: Vec<String> = file
        .message_type
        .iter()
        .map(|m| {
            let fields: Vec<String> = m
                .field
                .iter()
                .map(|f| {
                    let ty = match f.r#type() {
                        Type::Message | Type::Enum => {
                            f.type_name().rsplit('.').next().unwrap().to_string()
                        }
                        t => t.as_str_name().trim_start_matches("TYPE_").to_lowercase(),
                    };
                    let repeated = if f.label() == Label::Repeated {
                        "repeated "
                    } else {
                        ""
                    };
                    format!("{repeated}{ty} {}={}", f.name(), f.number())
                })
                .collect();
            format!("{}: {}", m.name(), fields.join(", "))
        })
        .collect();
    for e in &file.enum_type {
        let values: Vec<String> = e
            .value
            .iter()
            .map(|v| format!("{}={}", v.name(), v.number()))
            .collect();
        described.push(format!("enum {}: {}", e.name(), values.join(", ")));
    }
    let expected: Vec<String> = WIRE_FORMAT
        .iter()
        .map(|m| m.split_whitespace().collect::<Vec<_>>().join(" "))
        .collect();
    assert_eq!(described, expected);
    assert!(file.source_code_info.is_none(), "no comments embedded");
}
