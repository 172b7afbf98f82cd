//! activetouch's own protobuf messages (package `activetouch`), for what no
//! Foxglove schema fits: object metadata, the vision camera model, the
//! grasp outcome table, the predicted touch charts and the oracle tables.
//! Their one source is `datasets/activetouch.proto`: `build.rs` compiles it
//! into these prost types (prost-build) and into the `FileDescriptorSet`
//! embedded in every file (protox, a pure-Rust compiler), so Python's
//! `mcap-protobuf-support` decodes them with no generated code.
//! `datasets/FORMAT.md` documents where each message is stored.

use std::borrow::Cow;

use prost::Message;

include!(concat!(env!("OUT_DIR"), "/activetouch.rs"));

/// The serialised `FileDescriptorSet` of `datasets/activetouch.proto`.
pub fn file_descriptor_set() -> &'static [u8] {
    include_bytes!(concat!(env!("OUT_DIR"), "/activetouch.bin"))
}

impl OracleTable {
    /// The CDs the table computed: the one with no action, then each
    /// step's of every action not yet taken (the others are NaN by design).
    pub fn candidate_chamfers(&self) -> Vec<f64> {
        let mut values = vec![self.initial_chamfer];
        let mut taken = Vec::new();
        for step in &self.steps {
            values.extend(
                step.chamfer
                    .iter()
                    .enumerate()
                    .filter(|(a, _)| !taken.contains(a))
                    .map(|(_, &v)| v),
            );
            taken.push(step.chosen_action as usize);
        }
        values
    }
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
