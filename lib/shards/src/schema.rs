//! activetouch's own protobuf messages (package `activetouch`), for what no
//! Foxglove schema fits: object metadata, the vision camera model and the
//! grasp outcome table. The Rust types are prost messages with explicit tags;
//! the schema embedded in every file is a `FileDescriptorSet` built here from
//! the same field table, so Python's `mcap-protobuf-support` decodes them
//! with no generated code. `datasets/activetouch.proto` is the same schema as
//! text (for users who want generated classes) and `datasets/FORMAT.md`
//! documents every field.

use std::borrow::Cow;
use std::sync::OnceLock;

use prost::Message;
use prost_types::field_descriptor_proto::{Label, Type};
use prost_types::{
    DescriptorProto, EnumDescriptorProto, EnumValueDescriptorProto, FieldDescriptorProto,
    FileDescriptorProto, FileDescriptorSet,
};

/// A rigid transform: the child frame's pose in the parent frame (metres;
/// unit quaternion x, y, z, w).
#[derive(Clone, Copy, PartialEq, Message)]
pub struct Pose {
    #[prost(double, tag = "1")]
    pub px: f64,
    #[prost(double, tag = "2")]
    pub py: f64,
    #[prost(double, tag = "3")]
    pub pz: f64,
    #[prost(double, tag = "4")]
    pub qx: f64,
    #[prost(double, tag = "5")]
    pub qy: f64,
    #[prost(double, tag = "6")]
    pub qz: f64,
    #[prost(double, tag = "7")]
    pub qw: f64,
}

/// One object of the dataset (`/object/info`).
#[derive(Clone, PartialEq, Message)]
pub struct ObjectInfo {
    #[prost(uint64, tag = "1")]
    pub object_id: u64,
    /// reconstruction_train, autoencoder_train, policy_train, validation or test.
    #[prost(string, tag = "2")]
    pub split: String,
    /// Family (procedural) or file (user mesh), human-readable.
    #[prost(string, tag = "3")]
    pub description: String,
    /// Procedural family ("" for files).
    #[prost(string, tag = "4")]
    pub family: String,
    #[prost(string, repeated, tag = "5")]
    pub part_families: Vec<String>,
    /// The procedural draw that succeeded (0 = first).
    #[prost(uint32, tag = "6")]
    pub attempt: u32,
    /// The user's mesh file ("" for procedural objects).
    #[prost(string, tag = "7")]
    pub source_file: String,
    #[prost(uint32, tag = "8")]
    pub vertex_count: u32,
    #[prost(uint32, tag = "9")]
    pub triangle_count: u32,
    #[prost(double, tag = "10")]
    pub surface_area_m2: f64,
    #[prost(double, tag = "11")]
    pub volume_m3: f64,
    #[prost(uint32, tag = "12")]
    pub ground_truth_points: u32,
    /// Non-empty when the object could not be made: then it has no mesh,
    /// cloud, image or grasps, and no split lists it.
    #[prost(string, tag = "13")]
    pub skipped_reason: String,
}

/// The vision camera of one object's image (`/vision/camera`): OpenGL
/// convention (looks along −z, +y up), pixel (row, col) centre at
/// x = (col − c)/c·tan(fov/2)·aspect, y = −(row − r)/r·tan(fov/2) on the
/// z = −1 plane, c = (width − 1)/2, r = (height − 1)/2.
#[derive(Clone, PartialEq, Message)]
pub struct CameraModel {
    #[prost(uint64, tag = "1")]
    pub object_id: u64,
    #[prost(double, tag = "2")]
    pub fov_y_degrees: f64,
    #[prost(uint32, tag = "3")]
    pub width: u32,
    #[prost(uint32, tag = "4")]
    pub height: u32,
    #[prost(double, tag = "5")]
    pub near: f64,
    #[prost(double, tag = "6")]
    pub far: f64,
    /// Camera frame → object frame.
    #[prost(message, optional, tag = "7")]
    pub camera_to_object: Option<Pose>,
    /// The object's colour (linear RGB in 0..1).
    #[prost(float, repeated, tag = "8")]
    pub object_color: Vec<f32>,
    /// Ambient share and the point lights (x, y, z, intensity; object frame).
    #[prost(float, tag = "9")]
    pub ambient: f32,
    #[prost(float, repeated, tag = "10")]
    pub lights_xyzi: Vec<f32>,
}

/// What a finger's sensor reported.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, prost::Enumeration)]
#[repr(i32)]
pub enum Outcome {
    Unspecified = 0,
    /// A sensor depth pixel within the 25 mm sensing depth.
    Touch = 1,
    NoTouch = 2,
    /// The approach line missed the object's hull: the grasp did not happen.
    NoIntersection = 3,
}

/// One finger of one grasp.
#[derive(Clone, PartialEq, Message)]
pub struct FingerTouch {
    /// 0 index, 1 middle, 2 ring, 3 thumb.
    #[prost(uint32, tag = "1")]
    pub finger: u32,
    #[prost(string, tag = "2")]
    pub finger_name: String,
    #[prost(enumeration = "Outcome", tag = "3")]
    pub outcome: i32,
    /// The simulator's contact of the distal link (a diagnostic).
    #[prost(bool, tag = "4")]
    pub physics_contact: bool,
    /// Sensor pixels with 0 < depth < 25 mm (= local points).
    #[prost(uint32, tag = "5")]
    pub contact_pixels: u32,
    /// Sensor camera frame → object frame.
    #[prost(message, optional, tag = "6")]
    pub sensor_to_object: Option<Pose>,
}

/// One action on one object (`/grasp/outcome`).
#[derive(Clone, PartialEq, Message)]
pub struct GraspOutcome {
    #[prost(uint64, tag = "1")]
    pub object_id: u64,
    /// 0..49, the index into the 50 actions.
    #[prost(uint32, tag = "2")]
    pub action: u32,
    /// False when the approach line missed the hull.
    #[prost(bool, tag = "3")]
    pub placed: bool,
    /// Where the approach line met the hull, and the hull's outward normal
    /// there (object frame; empty when not placed).
    #[prost(double, repeated, tag = "4")]
    pub hit_point: Vec<f64>,
    #[prost(double, repeated, tag = "5")]
    pub hit_normal: Vec<f64>,
    /// Hand (palm) frame → object frame.
    #[prost(message, optional, tag = "6")]
    pub hand_to_object: Option<Pose>,
    /// How far the hand was backed off along the normal (metres).
    #[prost(double, tag = "7")]
    pub backoff_m: f64,
    /// The 16 joint angles after closing (radians, URDF order).
    #[prost(float, repeated, tag = "8")]
    pub joint_angles: Vec<f32>,
    #[prost(message, repeated, tag = "9")]
    pub fingers: Vec<FingerTouch>,
}

/// One finger's predicted touch chart.
#[derive(Clone, PartialEq, Message)]
pub struct TouchChart {
    #[prost(uint32, tag = "1")]
    pub finger: u32,
    #[prost(enumeration = "Outcome", tag = "2")]
    pub outcome: i32,
    /// 25 × (x, y, z), object frame, metres; empty unless a touch.
    #[prost(float, repeated, tag = "3")]
    pub vertices: Vec<f32>,
}

/// The predicted charts of one action's four fingers (`/touch_charts`).
#[derive(Clone, PartialEq, Message)]
pub struct TouchCharts {
    #[prost(uint64, tag = "1")]
    pub object_id: u64,
    #[prost(uint32, tag = "2")]
    pub action: u32,
    #[prost(message, repeated, tag = "3")]
    pub charts: Vec<TouchChart>,
}

/// One greedy step of the oracle: the Chamfer distance (m², the
/// reconstruction model's prediction against the ground truth) after adding
/// each action to the actions already taken (NaN for those), and the one
/// chosen (the smallest).
#[derive(Clone, PartialEq, Message)]
pub struct OracleStep {
    #[prost(uint32, tag = "1")]
    pub chosen_action: u32,
    /// 50 entries, by action.
    #[prost(double, repeated, tag = "2")]
    pub chamfer: Vec<f64>,
}

/// The greedy oracle of one object (`/oracle`, object time): 5 steps.
#[derive(Clone, PartialEq, Message)]
pub struct OracleTable {
    #[prost(uint64, tag = "1")]
    pub object_id: u64,
    /// t_p, t_g, vt_p or vt_g.
    #[prost(string, tag = "2")]
    pub setting: String,
    /// The CD of the prediction with no action.
    #[prost(double, tag = "3")]
    pub initial_chamfer: f64,
    #[prost(message, repeated, tag = "4")]
    pub steps: Vec<OracleStep>,
}

/// (name, number, type, label, type name) of one field.
type Field = (&'static str, i32, Type, Label, &'static str);

const OPT: Label = Label::Optional;
const REP: Label = Label::Repeated;

/// The field tables, in the order of the Rust structs above.
const MESSAGES: &[(&str, &[Field])] = &[
    (
        "Pose",
        &[
            ("px", 1, Type::Double, OPT, ""),
            ("py", 2, Type::Double, OPT, ""),
            ("pz", 3, Type::Double, OPT, ""),
            ("qx", 4, Type::Double, OPT, ""),
            ("qy", 5, Type::Double, OPT, ""),
            ("qz", 6, Type::Double, OPT, ""),
            ("qw", 7, Type::Double, OPT, ""),
        ],
    ),
    (
        "ObjectInfo",
        &[
            ("object_id", 1, Type::Uint64, OPT, ""),
            ("split", 2, Type::String, OPT, ""),
            ("description", 3, Type::String, OPT, ""),
            ("family", 4, Type::String, OPT, ""),
            ("part_families", 5, Type::String, REP, ""),
            ("attempt", 6, Type::Uint32, OPT, ""),
            ("source_file", 7, Type::String, OPT, ""),
            ("vertex_count", 8, Type::Uint32, OPT, ""),
            ("triangle_count", 9, Type::Uint32, OPT, ""),
            ("surface_area_m2", 10, Type::Double, OPT, ""),
            ("volume_m3", 11, Type::Double, OPT, ""),
            ("ground_truth_points", 12, Type::Uint32, OPT, ""),
            ("skipped_reason", 13, Type::String, OPT, ""),
        ],
    ),
    (
        "CameraModel",
        &[
            ("object_id", 1, Type::Uint64, OPT, ""),
            ("fov_y_degrees", 2, Type::Double, OPT, ""),
            ("width", 3, Type::Uint32, OPT, ""),
            ("height", 4, Type::Uint32, OPT, ""),
            ("near", 5, Type::Double, OPT, ""),
            ("far", 6, Type::Double, OPT, ""),
            (
                "camera_to_object",
                7,
                Type::Message,
                OPT,
                ".activetouch.Pose",
            ),
            ("object_color", 8, Type::Float, REP, ""),
            ("ambient", 9, Type::Float, OPT, ""),
            ("lights_xyzi", 10, Type::Float, REP, ""),
        ],
    ),
    (
        "FingerTouch",
        &[
            ("finger", 1, Type::Uint32, OPT, ""),
            ("finger_name", 2, Type::String, OPT, ""),
            ("outcome", 3, Type::Enum, OPT, ".activetouch.Outcome"),
            ("physics_contact", 4, Type::Bool, OPT, ""),
            ("contact_pixels", 5, Type::Uint32, OPT, ""),
            (
                "sensor_to_object",
                6,
                Type::Message,
                OPT,
                ".activetouch.Pose",
            ),
        ],
    ),
    (
        "GraspOutcome",
        &[
            ("object_id", 1, Type::Uint64, OPT, ""),
            ("action", 2, Type::Uint32, OPT, ""),
            ("placed", 3, Type::Bool, OPT, ""),
            ("hit_point", 4, Type::Double, REP, ""),
            ("hit_normal", 5, Type::Double, REP, ""),
            ("hand_to_object", 6, Type::Message, OPT, ".activetouch.Pose"),
            ("backoff_m", 7, Type::Double, OPT, ""),
            ("joint_angles", 8, Type::Float, REP, ""),
            ("fingers", 9, Type::Message, REP, ".activetouch.FingerTouch"),
        ],
    ),
    (
        "TouchChart",
        &[
            ("finger", 1, Type::Uint32, OPT, ""),
            ("outcome", 2, Type::Enum, OPT, ".activetouch.Outcome"),
            ("vertices", 3, Type::Float, REP, ""),
        ],
    ),
    (
        "TouchCharts",
        &[
            ("object_id", 1, Type::Uint64, OPT, ""),
            ("action", 2, Type::Uint32, OPT, ""),
            ("charts", 3, Type::Message, REP, ".activetouch.TouchChart"),
        ],
    ),
    (
        "OracleStep",
        &[
            ("chosen_action", 1, Type::Uint32, OPT, ""),
            ("chamfer", 2, Type::Double, REP, ""),
        ],
    ),
    (
        "OracleTable",
        &[
            ("object_id", 1, Type::Uint64, OPT, ""),
            ("setting", 2, Type::String, OPT, ""),
            ("initial_chamfer", 3, Type::Double, OPT, ""),
            ("steps", 4, Type::Message, REP, ".activetouch.OracleStep"),
        ],
    ),
];

const OUTCOMES: &[(&str, i32)] = &[
    ("OUTCOME_UNSPECIFIED", 0),
    ("TOUCH", 1),
    ("NO_TOUCH", 2),
    ("NO_INTERSECTION", 3),
];

/// The serialised `FileDescriptorSet` of `activetouch.proto`.
pub fn file_descriptor_set() -> &'static [u8] {
    static BYTES: OnceLock<Vec<u8>> = OnceLock::new();
    BYTES.get_or_init(|| {
        let message_type = MESSAGES
            .iter()
            .map(|(name, fields)| DescriptorProto {
                name: Some(name.to_string()),
                field: fields
                    .iter()
                    .map(
                        |&(field, number, ty, label, type_name)| FieldDescriptorProto {
                            name: Some(field.to_string()),
                            number: Some(number),
                            label: Some(label as i32),
                            r#type: Some(ty as i32),
                            type_name: (!type_name.is_empty()).then(|| type_name.to_string()),
                            json_name: Some(field.to_string()),
                            ..Default::default()
                        },
                    )
                    .collect(),
                ..Default::default()
            })
            .collect();
        let file = FileDescriptorProto {
            name: Some("activetouch.proto".into()),
            package: Some("activetouch".into()),
            message_type,
            enum_type: vec![EnumDescriptorProto {
                name: Some("Outcome".into()),
                value: OUTCOMES
                    .iter()
                    .map(|&(name, number)| EnumValueDescriptorProto {
                        name: Some(name.into()),
                        number: Some(number),
                        ..Default::default()
                    })
                    .collect(),
                ..Default::default()
            }],
            syntax: Some("proto3".into()),
            ..Default::default()
        };
        FileDescriptorSet { file: vec![file] }.encode_to_vec()
    })
}

/// The schema as `.proto` text (what `datasets/activetouch.proto` holds;
/// a test keeps the two equal).
pub fn proto_text() -> String {
    let scalar = |t: Type| match t {
        Type::Double => "double",
        Type::Float => "float",
        Type::Uint64 => "uint64",
        Type::Uint32 => "uint32",
        Type::Bool => "bool",
        Type::String => "string",
        _ => unreachable!("only these scalars are used"),
    };
    let mut text = String::from(
        "// activetouch's own messages, embedded in every shard as a FileDescriptorSet.\n\
         // Generated from lib/shards/src/schema.rs; see datasets/FORMAT.md for the meaning\n\
         // of every field.\nsyntax = \"proto3\";\n\npackage activetouch;\n\nenum Outcome {\n",
    );
    for (name, number) in OUTCOMES {
        text.push_str(&format!("  {name} = {number};\n"));
    }
    text.push_str("}\n");
    for (message, fields) in MESSAGES {
        text.push_str(&format!("\nmessage {message} {{\n"));
        for &(field, number, ty, label, type_name) in fields.iter() {
            let ty = match ty {
                Type::Message | Type::Enum => {
                    type_name.trim_start_matches(".activetouch.").to_string()
                }
                t => scalar(t).to_string(),
            };
            let repeated = if label == Label::Repeated {
                "repeated "
            } else {
                ""
            };
            text.push_str(&format!("  {repeated}{ty} {field} = {number};\n"));
        }
        text.push_str("}\n");
    }
    text
}

/// Our messages as Foxglove `Encode` types, so the shard writer embeds
/// their schema like Foxglove's.
macro_rules! encode_as_protobuf {
    ($($t:ident),*) => {$(
        impl foxglove::Encode for $t {
            type Error = prost::EncodeError;
            fn get_schema() -> Option<foxglove::Schema> {
                Some(foxglove::Schema {
                    name: concat!("activetouch.", stringify!($t)).to_string(),
                    encoding: "protobuf".to_string(),
                    data: Cow::Borrowed(file_descriptor_set()),
                })
            }
            fn get_message_encoding() -> String {
                "protobuf".to_string()
            }
            fn encode(&self, buf: &mut impl bytes::BufMut) -> Result<(), Self::Error> {
                Message::encode(self, buf)
            }
            fn encoded_len(&self) -> Option<usize> {
                Some(Message::encoded_len(self))
            }
        }
    )*};
}

encode_as_protobuf!(
    ObjectInfo,
    CameraModel,
    GraspOutcome,
    TouchCharts,
    OracleTable
);

/// Pose conversions.
impl Pose {
    pub fn from_isometry(iso: &nalgebra::Isometry3<f32>) -> Self {
        let (t, q) = (iso.translation.vector, iso.rotation);
        Pose {
            px: t.x as f64,
            py: t.y as f64,
            pz: t.z as f64,
            qx: q.i as f64,
            qy: q.j as f64,
            qz: q.k as f64,
            qw: q.w as f64,
        }
    }

    pub fn to_isometry(&self) -> nalgebra::Isometry3<f32> {
        nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::new(self.px as f32, self.py as f32, self.pz as f32),
            nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                self.qw as f32,
                self.qx as f32,
                self.qy as f32,
                self.qz as f32,
            )),
        )
    }
}

#[cfg(test)]
mod tests;
