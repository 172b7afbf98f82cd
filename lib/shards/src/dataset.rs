//! The reader API of a dataset folder: random access to any object, vision
//! image, grasp and touch (object, action, finger) through the shards' MCAP
//! indexes, and streaming iteration over a split's touches. A `Dataset` is
//! `Sync`: share one between worker threads; shards open lazily, once.

use activetouch_config::protocol::Split;
use activetouch_config::protocol::{ACTIONS, FINGERS};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use activetouch_geometry::TriMesh;
use activetouch_sensor::TouchDepth;
use foxglove::messages::{CompressedImage, PointCloud, RawImage, SceneUpdate};
use nalgebra::Isometry3;
use prost::Message;

use crate::foxglove_convert::{mesh_of_scene, points_of_cloud, rgb8_of_image};
use crate::layout::{Stage, action_time_ns, object_time_ns, topic};
use crate::manifest::{Manifest, ManifestError};
use crate::reader::{ReadError, ShardReader};
use crate::schema::{CameraModel, GraspOutcome, ObjectInfo, OracleTable, Outcome, TouchCharts};

mod touches;
use touches::*;

/// Why a dataset read failed; every variant names the file.
#[derive(Debug, Clone, thiserror::Error)]
pub enum DatasetError {
    #[error(transparent)]
    Read(#[from] ReadError),
    #[error("{path}: {problem}")]
    Manifest { path: PathBuf, problem: String },
    #[error("{dir}: {problem}")]
    Request { dir: PathBuf, problem: String },
}

impl From<ManifestError> for DatasetError {
    fn from(e: ManifestError) -> Self {
        DatasetError::Manifest {
            path: e.path,
            problem: e.problem,
        }
    }
}

/// An object: its metadata, mesh and ground-truth cloud (object frame, m).
#[derive(Debug, Clone)]
pub struct ObjectRecord {
    pub info: ObjectInfo,
    pub mesh: TriMesh,
    pub ground_truth: Vec<[f32; 3]>,
}

/// An object's vision image (256 × 256 RGB, row-major) and camera.
#[derive(Debug, Clone)]
pub struct VisionRecord {
    pub object_id: u64,
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
    pub camera: CameraModel,
}

/// One finger's touch in one grasp.
#[derive(Debug, Clone, PartialEq)]
pub struct TouchRecord {
    pub object_id: u64,
    pub action: usize,
    pub finger: usize,
    pub outcome: Outcome,
    /// 121 × 121 × 3 RGB touch image, row-major.
    pub image: Vec<u8>,
    /// Ground-truth local surface points (object frame, metres); empty when
    /// not a touch.
    pub local_points: Vec<[f32; 3]>,
    /// Sensor camera frame → object frame.
    pub sensor_to_object: Isometry3<f32>,
}

/// A dataset folder, opened.
pub struct Dataset {
    root: PathBuf,
    manifest: Manifest,
    /// Per stage (in `Stage::ALL` order), per shard: opened on first use.
    shards: Vec<Vec<OnceLock<Result<ShardReader, ReadError>>>>,
    check_hashes: bool,
    no_contact: OnceLock<std::sync::Arc<Vec<u8>>>,
}

impl Dataset {
    /// Opens `dir` through its `manifest.json`. Each shard's SHA-256 is
    /// checked against the manifest when it is first used (about a second
    /// per 500 MB), so a changed byte is an error, never wrong data.
    pub fn open(dir: &Path) -> Result<Dataset, DatasetError> {
        Self::open_with(dir, true)
    }

    /// As [`Dataset::open`], without the hash check (sizes and MCAP
    /// structure are still checked): for trusted, already verified data.
    pub fn open_unchecked(dir: &Path) -> Result<Dataset, DatasetError> {
        Self::open_with(dir, false)
    }

    fn open_with(dir: &Path, check_hashes: bool) -> Result<Dataset, DatasetError> {
        let manifest = Manifest::load(dir)?;
        let shards = Stage::ALL
            .iter()
            .map(|s| {
                let n = manifest.stages.get(s.name()).map_or(0, |v| v.len());
                (0..n).map(|_| OnceLock::new()).collect()
            })
            .collect();
        Ok(Dataset {
            root: dir.to_path_buf(),
            manifest,
            shards,
            check_hashes,
            no_contact: OnceLock::new(),
        })
    }

    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    fn request(&self, problem: String) -> DatasetError {
        DatasetError::Request {
            dir: self.root.clone(),
            problem,
        }
    }

    /// The object ids of split `name`.
    pub fn split(&self, split: Split) -> Result<&[u64], DatasetError> {
        let name = split.name();
        self.manifest
            .splits
            .get(name)
            .map(|v| v.as_slice())
            .ok_or_else(|| {
                let known: Vec<&String> = self.manifest.splits.keys().collect();
                self.request(format!("no split {name:?} (the manifest has {known:?})"))
            })
    }

    /// The shard of `stage` holding `object`, opened (once) and checked
    /// against the manifest's size.
    pub fn shard(&self, stage: Stage, object: u64) -> Result<&ShardReader, DatasetError> {
        let entry = self.manifest.shard_of(stage, object).ok_or_else(|| {
            self.request(format!(
                "stage {} has no shard holding object {object} (objects 0..{}; is the stage generated?)",
                stage.name(),
                self.manifest.identity.objects
            ))
        })?;
        let stage_index = Stage::ALL.iter().position(|s| *s == stage).unwrap();
        let slot = &self.shards[stage_index][entry.index as usize];
        let path = self.root.join(&entry.file);
        let opened = slot.get_or_init(|| {
            let fail = |problem: String| ReadError {
                path: path.clone(),
                problem,
            };
            let size = std::fs::metadata(&path)
                .map(|m| m.len())
                .map_err(|e| fail(format!("cannot read: {e}")))?;
            if size != entry.bytes {
                return Err(fail(format!(
                    "{size} bytes, the manifest says {} (truncated or replaced?)",
                    entry.bytes
                )));
            }
            if self.check_hashes {
                let (sha, _) =
                    crate::manifest::file_sha256(&path).map_err(|e| fail(e.problem))?;
                if sha != entry.sha256 {
                    return Err(fail(format!(
                        "SHA-256 {sha} differs from the manifest's {}: the file changed after it was made",
                        entry.sha256
                    )));
                }
            }
            ShardReader::open(&path)
        });
        opened.as_ref().map_err(|e| e.clone().into())
    }

    fn decode<T: Message + Default>(
        &self,
        stage: Stage,
        object: u64,
        topic: &str,
        time: u64,
    ) -> Result<T, DatasetError> {
        Ok(self.shard(stage, object)?.decode(topic, time)?)
    }

    /// Object `id`'s metadata alone.
    pub fn object_info(&self, id: u64) -> Result<ObjectInfo, DatasetError> {
        self.decode(Stage::Objects, id, topic::OBJECT_INFO, object_time_ns(id))
    }

    /// Object `id`: metadata, mesh and ground-truth cloud.
    pub fn object(&self, id: u64) -> Result<ObjectRecord, DatasetError> {
        let info = self.object_info(id)?;
        if !info.skipped_reason.is_empty() {
            return Err(self.request(format!(
                "object {id} was skipped when the dataset was made: {}",
                info.skipped_reason
            )));
        }
        let shard = self.shard(Stage::Objects, id)?;
        let t = object_time_ns(id);
        let scene: SceneUpdate = shard.decode(topic::OBJECT_MESH, t)?;
        let mesh =
            mesh_of_scene(&scene).map_err(|p| shard.fail(format!("mesh of object {id}: {p}")))?;
        let cloud: PointCloud = shard.decode(topic::GROUND_TRUTH, t)?;
        let ground_truth = points_of_cloud(&cloud)
            .map_err(|p| shard.fail(format!("ground truth of object {id}: {p}")))?;
        Ok(ObjectRecord {
            info,
            mesh,
            ground_truth,
        })
    }

    /// Object `id`'s vision image and camera.
    pub fn vision(&self, id: u64) -> Result<VisionRecord, DatasetError> {
        let shard = self.shard(Stage::Vision, id)?;
        let t = object_time_ns(id);
        let image: RawImage = shard.decode(topic::VISION_IMAGE, t)?;
        let rgb = rgb8_of_image(&image)
            .map_err(|p| shard.fail(format!("vision image of object {id}: {p}")))?;
        Ok(VisionRecord {
            object_id: id,
            width: image.width,
            height: image.height,
            rgb,
            camera: shard.decode(topic::VISION_CAMERA, t)?,
        })
    }

    /// The outcome of action `action` on object `id`.
    pub fn grasp(&self, id: u64, action: usize) -> Result<GraspOutcome, DatasetError> {
        self.check_action(action, 0)?;
        self.decode(
            Stage::Grasps,
            id,
            topic::GRASP_OUTCOME,
            action_time_ns(id, action),
        )
    }

    /// The predicted touch charts of action `action` on object `id` (the
    /// touch-chart stage; one chart per finger, object frame).
    pub fn touch_charts(&self, id: u64, action: usize) -> Result<TouchCharts, DatasetError> {
        self.check_action(action, 0)?;
        self.decode(
            Stage::TouchCharts,
            id,
            topic::TOUCH_CHARTS,
            action_time_ns(id, action),
        )
    }

    /// The greedy oracle's table of object `id` for `setting` (t_p, t_g,
    /// vt_p, vt_g; made by `gen-dataset oracle`).
    pub fn oracle(&self, setting: &str, id: u64) -> Result<OracleTable, DatasetError> {
        let stage = Stage::oracle(setting).ok_or_else(|| {
            self.request(format!(
                "no setting {setting:?}: use t_p, t_g, vt_p or vt_g"
            ))
        })?;
        self.decode(stage, id, topic::ORACLE, object_time_ns(id))
    }

    fn check_action(&self, action: usize, finger: usize) -> Result<(), DatasetError> {
        if action >= ACTIONS || finger >= FINGERS.len() {
            return Err(self.request(format!(
                "action {action}, finger {finger}: actions are 0..{ACTIONS}, fingers 0..{}",
                FINGERS.len()
            )));
        }
        Ok(())
    }

    /// One finger's touch in one grasp.
    pub fn touch(
        &self,
        id: u64,
        action: usize,
        finger: usize,
    ) -> Result<TouchRecord, DatasetError> {
        self.check_action(action, finger)?;
        let shard = self.shard(Stage::Grasps, id)?;
        let t = action_time_ns(id, action);
        let outcome: GraspOutcome = shard.decode(topic::GRASP_OUTCOME, t)?;
        let touched = outcome
            .fingers
            .get(finger)
            .is_some_and(|f| f.outcome() == Outcome::Touch);
        if !touched {
            let no_contact = self.no_contact_image(id)?;
            return assemble_touch(shard, &outcome, finger, None, &no_contact);
        }
        if self.manifest.format_version == 1 {
            let image: RawImage = shard.decode(&topic::touch_image(finger), t)?;
            let cloud: PointCloud = shard.decode(&topic::touch_points(finger), t)?;
            return assemble_touch(
                shard,
                &outcome,
                finger,
                Some(Stored::ImageAndPoints(&image, &cloud)),
                &[],
            );
        }
        let depth: CompressedImage = shard.decode(&topic::touch_depth(finger), t)?;
        assemble_touch(shard, &outcome, finger, Some(Stored::Depth(&depth)), &[])
    }

    /// What a format-version-2 shard stores of one touch: its depth code and
    /// the sensor pose (sensor camera → object frame), from which
    /// [`Dataset::touch`] derives the image and points. `None` for a finger
    /// without a touch; an error for a version 1 dataset.
    pub fn touch_depth(
        &self,
        id: u64,
        action: usize,
        finger: usize,
    ) -> Result<Option<(TouchDepth, Isometry3<f32>)>, DatasetError> {
        self.check_action(action, finger)?;
        if self.manifest.format_version < 2 {
            return Err(self.request(format!(
                "format version {} stores no depth codes (version 2 does)",
                self.manifest.format_version
            )));
        }
        let shard = self.shard(Stage::Grasps, id)?;
        let t = action_time_ns(id, action);
        let outcome: GraspOutcome = shard.decode(topic::GRASP_OUTCOME, t)?;
        let Some(f) = outcome
            .fingers
            .get(finger)
            .filter(|f| f.outcome() == Outcome::Touch)
        else {
            return Ok(None);
        };
        let image: CompressedImage = shard.decode(&topic::touch_depth(finger), t)?;
        let depth = stored_depth(&image, f)
            .map_err(|p| shard.fail(format!("object {id} action {action} finger {finger}: {p}")))?;
        Ok(Some((
            depth,
            f.sensor_to_object.unwrap_or_default().to_isometry(),
        )))
    }

    /// The no-contact touch image stored once in the grasps shard of
    /// `object` (every finger without a touch has it).
    pub fn no_contact_image(&self, object: u64) -> Result<std::sync::Arc<Vec<u8>>, DatasetError> {
        if let Some(image) = self.no_contact.get() {
            return Ok(image.clone());
        }
        let shard = self.shard(Stage::Grasps, object)?;
        let entry = self
            .manifest
            .shard_of(Stage::Grasps, object)
            .expect("the shard exists");
        let image: RawImage =
            shard.decode(topic::NO_CONTACT_IMAGE, object_time_ns(entry.first_object))?;
        let rgb =
            rgb8_of_image(&image).map_err(|p| shard.fail(format!("no-contact image: {p}")))?;
        Ok(self
            .no_contact
            .get_or_init(|| std::sync::Arc::new(rgb))
            .clone())
    }

    /// Every touch of the objects of split `name` (object, action, finger
    /// order), streamed shard by shard, one chunk decompressed at a time.
    pub fn touches<'a>(
        &'a self,
        split: Split,
    ) -> Result<impl Iterator<Item = Result<TouchRecord, DatasetError>> + 'a, DatasetError> {
        let mut ids: Vec<u64> = self.split(split)?.to_vec();
        ids.sort_unstable();
        let mut shards: Vec<u64> = ids
            .iter()
            .map(|id| id / self.manifest.identity.objects_per_shard.max(1))
            .collect();
        shards.dedup();
        let wanted: std::collections::HashSet<u64> = ids.into_iter().collect();
        Ok(shards.into_iter().flat_map(move |s| {
            let first = s * self.manifest.identity.objects_per_shard;
            let shard = self
                .shard(Stage::Grasps, first)
                .and_then(|shard| Ok((shard, self.no_contact_image(first)?)));
            let version = self.manifest.format_version;
            match shard {
                Ok((shard, no_contact)) => {
                    Box::new(stream_touches(shard, version, wanted.clone(), no_contact))
                        as Box<dyn Iterator<Item = Result<TouchRecord, DatasetError>>>
                }
                Err(e) => Box::new(std::iter::once(Err(e))),
            }
        }))
    }
}
