//! `gen-dataset verify`: every shard against the manifest — size and
//! SHA-256, the MCAP structure, message counts per topic, every message
//! decoded with its schema, object ids inside the shard's range — and the
//! manifest against itself (all shards present, splits disjoint and in
//! range), and each shard's sidecar against the manifest, and every float
//! of the messages that hold only meaningful floats is finite. A shard whose
//! size or hash is wrong is not decoded (its bytes are known to be
//! damaged); nothing in a damaged file can crash the check. Every problem is reported with its file and position; nothing
//! stops at the first.

use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

use foxglove::messages::{
    CameraCalibration, CompressedImage, FrameTransforms, PointCloud, RawImage, SceneUpdate,
};
use prost::Message;

use crate::layout::{Stage, key_of_time, shard_count, sidecar_file, topic};
use crate::manifest::{Manifest, ManifestError, ShardEntry, file_sha256, load_sidecar};
use crate::reader::ShardReader;
use crate::schema::{CameraModel, GraspOutcome, ObjectInfo};

/// One problem found.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    pub file: PathBuf,
    /// Where in the file ("whole file", "message /x at 3000000000 ns", …).
    pub position: String,
    pub problem: String,
}

impl std::fmt::Display for Problem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}: {}: {}",
            self.file.display(),
            self.position,
            self.problem
        )
    }
}

/// What `verify` checked and found.
#[derive(Debug, Default)]
pub struct VerifyReport {
    pub shards: usize,
    pub messages: u64,
    pub bytes: u64,
    pub problems: Vec<Problem>,
}

/// Decodes `data` as the message type of `topic`.
fn decode_as(topic_name: &str, data: &[u8]) -> Result<(), prost::DecodeError> {
    match topic_name {
        topic::OBJECT_INFO => ObjectInfo::decode(data).map(drop),
        topic::OBJECT_MESH => SceneUpdate::decode(data).map(drop),
        topic::GROUND_TRUTH => PointCloud::decode(data).map(drop),
        topic::VISION_IMAGE => RawImage::decode(data).map(drop),
        topic::VISION_CAMERA => CameraModel::decode(data).map(drop),
        topic::VISION_CALIBRATION => CameraCalibration::decode(data).map(drop),
        topic::GRASP_OUTCOME => GraspOutcome::decode(data).map(drop),
        topic::TOUCH_CHARTS => crate::schema::TouchCharts::decode(data).map(drop),
        topic::ORACLE => crate::schema::OracleTable::decode(data).map(drop),
        topic::TF => FrameTransforms::decode(data).map(drop),
        t if t.ends_with("/image") => RawImage::decode(data).map(drop),
        t if t.ends_with("/points") => PointCloud::decode(data).map(drop),
        t if t.ends_with("/depth") => CompressedImage::decode(data).map(drop),
        _ => Ok(()),
    }
}

/// How many of a message's float values are NaN or infinite, for the
/// messages whose floats are all meant to be finite: the point clouds
/// (packed f32 fields), the object, camera and grasp records, the touch
/// charts and the oracle tables (whose NaN entries mark actions already
/// taken, by design). A message that does not decode counts none (that is
/// reported already).
fn non_finite_floats(topic_name: &str, data: &[u8]) -> usize {
    use crate::schema::{OracleTable, Pose, TouchCharts};
    fn bad<T: Copy + Into<f64>>(values: impl IntoIterator<Item = T>) -> usize {
        values
            .into_iter()
            .filter(|&v| !v.into().is_finite())
            .count()
    }
    let pose = |p: &Option<Pose>| {
        p.as_ref()
            .map_or(0, |p| bad([p.px, p.py, p.pz, p.qx, p.qy, p.qz, p.qw]))
    };
    match topic_name {
        topic::OBJECT_INFO => {
            ObjectInfo::decode(data).map_or(0, |m| bad([m.surface_area_m2, m.volume_m3]))
        }
        topic::VISION_CAMERA => CameraModel::decode(data).map_or(0, |m| {
            bad([m.fov_y_degrees, m.near, m.far])
                + pose(&m.camera_to_object)
                + bad(m.object_color.iter().copied())
                + bad([m.ambient])
                + bad(m.lights_xyzi.iter().copied())
        }),
        topic::GRASP_OUTCOME => GraspOutcome::decode(data).map_or(0, |m| {
            bad(m.hit_point.iter().copied())
                + bad(m.hit_normal.iter().copied())
                + bad([m.backoff_m])
                + bad(m.joint_angles.iter().copied())
                + m.fingers
                    .iter()
                    .map(|f| pose(&f.sensor_to_object))
                    .sum::<usize>()
        }),
        topic::TOUCH_CHARTS => TouchCharts::decode(data).map_or(0, |m| {
            m.charts
                .iter()
                .map(|c| bad(c.vertices.iter().copied()))
                .sum()
        }),
        topic::ORACLE => OracleTable::decode(data).map_or(0, |m| bad(m.candidate_chamfers())),
        t if t == topic::GROUND_TRUTH || t.ends_with("/points") => {
            PointCloud::decode(data).map_or(0, |m| {
                let float32 = foxglove::messages::packed_element_field::NumericType::Float32 as i32;
                let packed_f32 = !m.fields.is_empty()
                    && m.fields.iter().all(|f| f.r#type == float32)
                    && m.point_stride as usize == 4 * m.fields.len();
                if !packed_f32 {
                    return 0;
                }
                bad(m
                    .data
                    .chunks_exact(4)
                    .map(|b| f32::from_le_bytes(b.try_into().expect("4 bytes"))))
            })
        }
        _ => 0,
    }
}

/// What checking one shard found.
struct ShardCheck {
    bytes: u64,
    messages: u64,
    problems: Vec<Problem>,
}

fn problem(file: &Path, position: &str, text: String) -> Problem {
    Problem {
        file: file.to_path_buf(),
        position: position.to_string(),
        problem: text,
    }
}

/// The shard's sidecar (what a rerun of the generator trusts) must be the
/// manifest's entry.
fn check_sidecar(dir: &Path, stage: &str, entry: &ShardEntry, problems: &mut Vec<Problem>) {
    let Some(stage_kind) = Stage::from_name(stage) else {
        return;
    };
    let path = dir.join(sidecar_file(stage_kind, entry.index));
    match load_sidecar(&path) {
        Err(e) => problems.push(problem(&path, "sidecar", e.problem)),
        Ok(side) if &side != entry => problems.push(problem(
            &path,
            "sidecar",
            "differs from the manifest's entry for this shard (run `gen-dataset manifest` again, or remake the shard)".into(),
        )),
        Ok(_) => {}
    }
}

/// Size, hash, structure and (when the hash matches) every message of one
/// shard. A file whose size or hash is wrong is not decoded: its bytes are
/// known to be damaged.
fn check_shard(path: &Path, stage: &str, entry: &ShardEntry) -> ShardCheck {
    let mut found = ShardCheck {
        bytes: 0,
        messages: 0,
        problems: Vec::new(),
    };
    let problems = &mut found.problems;
    let damaged = match file_sha256(path) {
        Err(e) => {
            problems.push(problem(path, "whole file", e.problem));
            return found;
        }
        Ok((sha, bytes)) => {
            found.bytes = bytes;
            if bytes != entry.bytes {
                problems.push(problem(
                    path,
                    "whole file",
                    format!(
                        "{bytes} bytes, the manifest says {} (truncated or replaced)",
                        entry.bytes
                    ),
                ));
            }
            if sha != entry.sha256 {
                problems.push(problem(
                    path,
                    "whole file",
                    format!("SHA-256 {sha}, the manifest says {}", entry.sha256),
                ));
            }
            bytes != entry.bytes || sha != entry.sha256
        }
    };
    let reader = match ShardReader::open(path) {
        Ok(r) => r,
        Err(e) => {
            problems.push(problem(path, "MCAP structure", e.problem));
            return found;
        }
    };
    if damaged {
        problems.push(problem(
            path,
            "messages",
            "not decoded: the file's bytes are damaged (make the shard again)".into(),
        ));
        return found;
    }
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    for message in reader.messages() {
        let m = match message {
            Ok(m) => m,
            Err(e) => {
                problems.push(problem(path, "chunk", e.problem));
                break;
            }
        };
        found.messages += 1;
        *counts.entry(m.topic.clone()).or_insert(0) += 1;
        let position = format!("message {} at {} ns", m.topic, m.log_time);
        if let Err(e) = decode_as(&m.topic, &m.data) {
            problems.push(problem(path, &position, format!("does not decode: {e}")));
        } else {
            let bad = non_finite_floats(&m.topic, &m.data);
            if bad > 0 {
                problems.push(problem(
                    path,
                    &position,
                    format!(
                        "{bad} float values are NaN or infinite (the stage that wrote it: made \
                         with a damaged model?)"
                    ),
                ));
            }
        }
        let (object, _) = key_of_time(m.log_time);
        if !(entry.first_object..entry.end_object).contains(&object) {
            problems.push(problem(
                path,
                &position,
                format!(
                    "object {object} is outside the shard's objects {}..{}",
                    entry.first_object, entry.end_object
                ),
            ));
        }
    }
    if counts != entry.messages {
        for topic_name in counts
            .keys()
            .chain(entry.messages.keys())
            .collect::<std::collections::BTreeSet<_>>()
        {
            let (found_n, listed) = (
                counts.get(topic_name).copied().unwrap_or(0),
                entry.messages.get(topic_name).copied().unwrap_or(0),
            );
            if found_n != listed {
                problems.push(problem(
                    path,
                    &format!("topic {topic_name}"),
                    format!("{found_n} messages, the manifest says {listed} (stage {stage})"),
                ));
            }
        }
    }
    found
}

/// Verifies the dataset in `dir`. The error is only for an unreadable
/// manifest; everything else is a [`Problem`] in the report.
pub fn verify(dir: &Path) -> Result<VerifyReport, ManifestError> {
    let manifest = Manifest::load(dir)?;
    let manifest_path = dir.join("manifest.json");
    let mut report = VerifyReport::default();
    let mut problems = Vec::new();
    // The manifest itself.
    let expected_shards = shard_count(
        manifest.identity.objects,
        manifest.identity.objects_per_shard,
    );
    let mut seen = HashSet::new();
    for (name, ids) in &manifest.splits {
        for &id in ids {
            if id >= manifest.identity.objects {
                problems.push(problem(
                    &manifest_path,
                    "splits",
                    format!(
                        "split {name} lists object {id}, beyond the {} objects",
                        manifest.identity.objects
                    ),
                ));
            }
            if !seen.insert(id) {
                problems.push(problem(
                    &manifest_path,
                    "splits",
                    format!("object {id} is in more than one split"),
                ));
            }
        }
    }
    for (stage, shards) in &manifest.stages {
        if Stage::from_name(stage).is_none() {
            problems.push(problem(
                &manifest_path,
                "stages",
                format!("unknown stage {stage:?}"),
            ));
        }
        if shards.len() as u64 != expected_shards {
            problems.push(problem(
                &manifest_path,
                "stages",
                format!(
                    "stage {stage} lists {} shards, the dataset has {expected_shards}",
                    shards.len()
                ),
            ));
        }
        for (k, entry) in shards.iter().enumerate() {
            if entry.index != k as u64 {
                problems.push(problem(
                    &manifest_path,
                    "stages",
                    format!(
                        "stage {stage}: shard {k} is listed as index {}",
                        entry.index
                    ),
                ));
            }
            if entry.recipe_hash != manifest.identity.recipe_hash {
                problems.push(problem(
                    &manifest_path,
                    "stages",
                    format!(
                        "stage {stage} shard {k} was made from recipe {}, the dataset's is {}",
                        entry.recipe_hash, manifest.identity.recipe_hash
                    ),
                ));
            }
        }
    }
    // Every shard.
    for (stage, shards) in &manifest.stages {
        for entry in shards {
            let path = dir.join(&entry.file);
            report.shards += 1;
            check_sidecar(dir, stage, entry, &mut problems);
            // The MCAP library is not built for hostile input: a panic in it
            // is reported as a problem of the file, never a crash.
            let checked = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                check_shard(&path, stage, entry)
            }));
            match checked {
                Ok(found) => {
                    report.bytes += found.bytes;
                    report.messages += found.messages;
                    problems.extend(found.problems);
                }
                Err(_) => problems.push(problem(
                    &path,
                    "whole file",
                    "the MCAP reader failed on malformed data (damaged file)".into(),
                )),
            }
        }
    }
    report.problems = problems;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::schema::{OracleStep, OracleTable, TouchChart, TouchCharts};

    /// A NaN or infinite float is counted; an oracle table's NaN at an
    /// action already taken (by design) is not, one at an action still
    /// open is.
    #[test]
    fn non_finite_floats_are_counted_where_they_mean_damage() {
        let charts = |v: f32| {
            TouchCharts {
                object_id: 0,
                action: 0,
                charts: vec![TouchChart {
                    finger: 0,
                    outcome: 0,
                    vertices: vec![0.1, v, f32::INFINITY],
                }],
            }
            .encode_to_vec()
        };
        assert_eq!(non_finite_floats(topic::TOUCH_CHARTS, &charts(0.2)), 1);
        assert_eq!(non_finite_floats(topic::TOUCH_CHARTS, &charts(f32::NAN)), 2);
        let table = |second: Vec<f64>| {
            OracleTable {
                object_id: 0,
                setting: "t_g".into(),
                initial_chamfer: 1e-3,
                steps: vec![
                    OracleStep {
                        chosen_action: 1,
                        chamfer: vec![2e-3, 1e-3, 3e-3],
                    },
                    OracleStep {
                        chosen_action: 0,
                        chamfer: second,
                    },
                ],
            }
            .encode_to_vec()
        };
        let taken_is_nan = table(vec![1e-3, f64::NAN, 2e-3]);
        assert_eq!(non_finite_floats(topic::ORACLE, &taken_is_nan), 0);
        let open_is_nan = table(vec![1e-3, f64::NAN, f64::NAN]);
        assert_eq!(non_finite_floats(topic::ORACLE, &open_is_nan), 1);
        // A message that does not decode counts nothing here (it is
        // reported as not decoding).
        assert_eq!(non_finite_floats(topic::ORACLE, &[0xff, 0xff]), 0);
    }
}
