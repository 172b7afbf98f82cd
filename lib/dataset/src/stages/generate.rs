//! `gen-dataset`'s first three stages as sharded MCAP files: objects
//! (metadata, mesh, ground-truth cloud), vision (image and camera) and
//! grasps (outcome table, sensor poses, touch images and local points).
//!
//! - Distributable: shard `i` of every stage covers the same objects, so a
//!   worker that makes shards `{i : i mod N = I}` (`--shard-index I
//!   --num-shards N`) needs no coordinator; `gen-dataset manifest` merges.
//! - Deterministic: every object's data depends only on the recipe and the
//!   object's id; objects are computed in parallel and written in id order;
//!   zstd runs single-threaded. Same recipe → same bytes, whatever the thread
//!   count or worker split (for one depth renderer: wgpu and ray casting
//!   differ by micrometres).
//! - Resumable: a shard is written to a temporary file, synced and renamed,
//!   then its sidecar (counts, SHA-256) is written the same way. A rerun
//!   skips a shard whose file matches its sidecar's hash and recipe, and
//!   redoes anything else.
//! - Each stage reads only earlier stages' shards: vision and grasps read
//!   the meshes from the objects shard.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use activetouch_geometry::rng::derive_seed_path;
use activetouch_geometry::sample::sample_surface;
use activetouch_geometry::{MeshSource, TriMesh};
use activetouch_objects::{ObjectCatalog, ObjectOrigin};
use activetouch_rendering::renderer::{DepthRenderer, TouchReading};
use activetouch_rendering::touch::no_contact_image;
use activetouch_rendering::vision::VisionSetup;
use activetouch_shards::foxglove_convert::{
    camera_calibration, color, depth_png_image, frame_transform, mesh_of_scene, mesh_scene,
    point_cloud, rgb8_image,
};
use activetouch_shards::layout::{
    FORMAT_VERSION, Stage, action_time_ns, frame, object_time_ns, shard_count, shard_file,
    shard_objects, sidecar_file, topic,
};
use activetouch_shards::manifest::{
    Manifest, Published, ShardEntry, SkippedObject, file_sha256, load_sidecar, publish_once,
    remove_stale_tmp_files, write_atomically,
};
use activetouch_shards::schema::{
    CameraModel, FingerTouch, GraspOutcome, ObjectInfo, Outcome, Pose,
};
use activetouch_shards::{McapFile, ShardReader};
use activetouch_simulation::actions::{Action, paper_actions};
use activetouch_simulation::grasp::{FingerOutcome, GraspRecord, GraspSettings, GraspWorld};
use activetouch_simulation::hand::HandModel;
use anyhow::{Context, Result, bail};
use foxglove::messages::{FrameTransforms, SceneUpdate};
use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::progress::Progress;
use crate::recipe::LoadedRecipe;
use crate::sensing::sense_grasps;
use crate::splits::{assign_splits, split_lists};
use crate::stages::preview::object_color;

/// Stream label of the ground-truth sampling ("gt").
pub const GROUND_TRUTH_STREAM: u64 = 0x6774;

/// The dataset's fixed facts, written first (`DIR/plan.json`) by every
/// worker with the same bytes: what `gen-dataset manifest` merges against.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    pub recipe_name: String,
    pub recipe_hash: String,
    pub recipe: String,
    pub seed: u64,
    pub objects: u64,
    pub objects_per_shard: u64,
    pub num_shards: u64,
    /// Split of every object id.
    pub splits: Vec<String>,
    /// The format version of the dataset's shards (`datasets/FORMAT.md`);
    /// plans of version 1 did not say.
    #[serde(default = "format_version_1")]
    pub format_version: u32,
}

fn format_version_1() -> u32 {
    1
}

impl Plan {
    pub fn load(dir: &Path) -> Result<Plan> {
        let path = dir.join("plan.json");
        let text = std::fs::read_to_string(&path).with_context(|| {
            format!(
                "cannot read {} (is {} a dataset folder made by gen-dataset?)",
                path.display(),
                dir.display()
            )
        })?;
        serde_json::from_str(&text).with_context(|| format!("{}: not a valid plan", path.display()))
    }
}

/// Which shards this run makes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShardSelection {
    All,
    /// Shards `i` with `i mod count == index` (a Slurm array task or a
    /// Kubernetes indexed job).
    Worker {
        index: u64,
        count: u64,
    },
}

impl ShardSelection {
    pub fn includes(self, shard: u64) -> bool {
        match self {
            ShardSelection::All => true,
            ShardSelection::Worker { index, count } => shard % count == index,
        }
    }
}

/// What to generate, where.
#[derive(Debug, Clone)]
pub struct GenerateOptions {
    pub out: PathBuf,
    pub stages: Vec<Stage>,
    pub selection: ShardSelection,
    pub allow_gpu: bool,
    /// Show progress (bar on a terminal, log lines otherwise).
    pub progress: bool,
}

impl GenerateOptions {
    /// Every stage of the recipe, every shard, into `out`: the GPU renderer
    /// if there is one, no progress display (tests, benches).
    pub fn everything(out: PathBuf) -> Self {
        GenerateOptions {
            out,
            stages: Stage::RECIPE.to_vec(),
            selection: ShardSelection::All,
            allow_gpu: true,
            progress: false,
        }
    }
}

/// What a run did.
#[derive(Debug)]
pub struct GenerateReport {
    pub made: Vec<ShardEntry>,
    /// Shards found complete (hash checked) and kept.
    pub kept: usize,
    /// Shards found partial or stale and made again.
    pub redone: usize,
    pub manifest: Option<PathBuf>,
    pub renderer: Option<String>,
    pub elapsed: Duration,
    pub objects: u64,
}

/// Everything a shard job needs.
struct Job<'a> {
    recipe: &'a LoadedRecipe,
    catalog: ObjectCatalog,
    plan: Plan,
    out: PathBuf,
    renderer: Option<(DepthRenderer, String)>,
    hand: Option<HandModel>,
    progress: Progress,
}

/// Runs the selected stages for the selected shards of `recipe`.
pub fn generate(recipe: &LoadedRecipe, options: &GenerateOptions) -> Result<GenerateReport> {
    let start = Instant::now();
    let r = &recipe.recipe;
    let catalog = ObjectCatalog::new(&r.objects, r.seed, recipe.dir())
        .with_context(|| format!("recipe {}", recipe.path.display()))?;
    let objects = catalog.len() as u64;
    let sizes = r.split_sizes(objects);
    if sizes.total() != objects {
        bail!(
            "recipe {}: [splits] add up to {} objects but the source has {objects}",
            recipe.path.display(),
            sizes.total()
        );
    }
    let per_shard = r.shards.objects_per_shard;
    let plan = Plan {
        recipe_name: r.name.clone(),
        recipe_hash: recipe.hash.clone(),
        recipe: r.to_toml(),
        seed: r.seed,
        objects,
        objects_per_shard: per_shard,
        num_shards: shard_count(objects, per_shard),
        splits: assign_splits(r.seed, objects, &sizes)
            .into_iter()
            .map(String::from)
            .collect(),
        format_version: FORMAT_VERSION,
    };
    prepare_folder(&options.out, &plan)?;

    let shards: Vec<u64> = (0..plan.num_shards)
        .filter(|&s| options.selection.includes(s))
        .collect();
    let needs_renderer = options
        .stages
        .iter()
        .any(|s| matches!(s, Stage::Vision | Stage::Grasps));
    let renderer = needs_renderer.then(|| {
        let d = DepthRenderer::new(options.allow_gpu);
        let name = match &d {
            DepthRenderer::Gpu(g) => format!("wgpu: {}", g.adapter),
            DepthRenderer::RayCast => "cpu raster".to_string(),
        };
        (d, name)
    });
    let hand = if options.stages.contains(&Stage::Grasps) {
        Some(r.hand.load(recipe.dir())?)
    } else {
        None
    };
    let work: u64 = shards
        .iter()
        .map(|&s| {
            let (a, b) = shard_objects(s, per_shard, objects);
            b - a
        })
        .sum::<u64>()
        * options.stages.len() as u64;
    let progress = if options.progress {
        Progress::new("generate", "object-stages", work)
    } else {
        Progress::silent(work)
    };
    let ctx = Job {
        recipe,
        catalog,
        plan,
        out: options.out.clone(),
        renderer,
        hand,
        progress,
    };
    let (mut made, mut kept, mut redone) = (Vec::new(), 0, 0);
    for &shard in &shards {
        for &stage in Stage::ALL.iter().filter(|s| options.stages.contains(s)) {
            let (a, b) = shard_objects(shard, per_shard, objects);
            match check_complete(&ctx.out, stage, shard, &ctx.plan.recipe_hash)? {
                Completeness::Complete => {
                    kept += 1;
                    ctx.progress.inc(b - a);
                    continue;
                }
                Completeness::Partial => redone += 1,
                Completeness::Absent => {}
            }
            let entry = match stage {
                Stage::Objects => make_objects_shard(&ctx, shard)?,
                Stage::Vision => make_vision_shard(&ctx, shard)?,
                Stage::Grasps => make_grasps_shard(&ctx, shard)?,
                Stage::TouchCharts => bail!("touch charts are made by `gen-dataset touch-charts`"),
                Stage::OracleTP | Stage::OracleTG | Stage::OracleVtP | Stage::OracleVtG => {
                    bail!("oracle tables are made by `gen-dataset oracle`")
                }
            };
            made.push(entry);
        }
    }
    ctx.progress.finish();
    let manifest = if options.selection == ShardSelection::All {
        Some(merge_manifest(&ctx.out, IncompleteStages::LeaveOut)?)
    } else {
        None
    };
    Ok(GenerateReport {
        made,
        kept,
        redone,
        manifest,
        renderer: ctx.renderer.map(|(_, n)| n),
        elapsed: start.elapsed(),
        objects,
    })
}

/// Creates `out` and its `plan.json` and `recipe.toml`, or checks that an
/// existing folder holds the same plan. Safe for any number of workers
/// started at once on one folder: each file is created once, atomically
/// (`publish_once`), and every other worker compares what it finds with
/// what it would have written.
fn prepare_folder(out: &Path, plan: &Plan) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let plan_path = out.join("plan.json");
    let text = serde_json::to_string_pretty(plan).expect("a plan serialises");
    if publish_once(&plan_path, text.as_bytes())? == Published::AlreadyThere {
        let existing = Plan::load(out)?;
        if existing.recipe_hash != plan.recipe_hash {
            bail!(
                "{} holds a dataset of recipe {:?} (hash {}); this recipe {:?} has hash {}: \
                 choose another --out, or remove the folder to start again",
                out.display(),
                existing.recipe_name,
                existing.recipe_hash,
                plan.recipe_name,
                plan.recipe_hash
            );
        }
        if existing.format_version != plan.format_version {
            bail!(
                "{}: a dataset of format version {} (made by another version of gen-dataset); \
                 this one writes version {}, and one folder holds one version: choose another \
                 --out (the older dataset stays readable)",
                out.display(),
                existing.format_version,
                plan.format_version
            );
        }
        if &existing != plan {
            bail!(
                "{}: the same recipe, but another plan (objects, shards or splits differ: made by \
                 another version of gen-dataset?); choose another --out",
                plan_path.display()
            );
        }
    }
    let recipe_path = out.join("recipe.toml");
    if publish_once(&recipe_path, plan.recipe.as_bytes())? == Published::AlreadyThere {
        let existing = std::fs::read_to_string(&recipe_path)
            .with_context(|| format!("cannot read {}", recipe_path.display()))?;
        if existing != plan.recipe {
            bail!(
                "{}: differs from the plan's recipe (edited by hand?); restore it or choose another --out",
                recipe_path.display()
            );
        }
    }
    Ok(())
}

pub(crate) enum Completeness {
    Complete,
    Partial,
    Absent,
}

/// Whether shard `index` of `stage` is complete: its sidecar names this
/// recipe and the file's size and SHA-256 match it. Anything else (a
/// temporary file, a file without sidecar, a mismatch) is removed.
pub(crate) fn check_complete(
    out: &Path,
    stage: Stage,
    index: u64,
    recipe_hash: &str,
) -> Result<Completeness> {
    check_complete_with(out, stage, index, recipe_hash, None)
}

/// As [`check_complete`], also requiring the sidecar's `model` when given.
pub(crate) fn check_complete_with(
    out: &Path,
    stage: Stage,
    index: u64,
    recipe_hash: &str,
    model: Option<&str>,
) -> Result<Completeness> {
    let file = out.join(shard_file(stage, index));
    let sidecar = out.join(sidecar_file(stage, index));
    let tmp = file.with_extension("mcap.tmp");
    let mut partial = false;
    if tmp.exists() {
        partial = true;
        std::fs::remove_file(&tmp).with_context(|| format!("cannot remove {}", tmp.display()))?;
    }
    if sidecar.exists() && file.exists() {
        if let Ok(entry) = load_sidecar(&sidecar)
            && entry.recipe_hash == recipe_hash
            && (model.is_none() || entry.model.as_deref() == model)
            && file_sha256(&file)? == (entry.sha256.clone(), entry.bytes)
        {
            return Ok(Completeness::Complete);
        }
        partial = true;
    } else if sidecar.exists() || file.exists() {
        partial = true;
    }
    for p in [&file, &sidecar] {
        if p.exists() {
            std::fs::remove_file(p).with_context(|| format!("cannot remove {}", p.display()))?;
        }
    }
    Ok(if partial {
        Completeness::Partial
    } else {
        Completeness::Absent
    })
}

/// Where a shard is written and what its entry records besides counts.
pub(crate) struct ShardTarget<'a> {
    pub out: &'a Path,
    pub plan: &'a Plan,
    pub stage: Stage,
    pub index: u64,
    pub chunk_bytes: u64,
    pub renderer: Option<String>,
    pub model: Option<String>,
}

/// Shards this process has started writing (for [`pause_point`]).
static SHARDS_STARTED: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// A test hook: with `ACTIVETOUCH_PAUSE_AT=writing:K` the process stops
/// while its K-th shard is half written (its temporary file open), with
/// `ACTIVETOUCH_PAUSE_AT=written:K` right after the K-th shard and its
/// sidecar are complete. It prints `activetouch: paused at …` on stderr
/// and sleeps until killed, so a test can SIGKILL the generator at a point
/// it chooses rather than after a delay (which depends on the machine).
fn pause_point(kind: &str, shard: u64) {
    let Ok(at) = std::env::var("ACTIVETOUCH_PAUSE_AT") else {
        return;
    };
    if at == format!("{kind}:{shard}") {
        eprintln!("activetouch: paused at {at}");
        loop {
            std::thread::sleep(Duration::from_secs(3600));
        }
    }
}

/// Writes a shard: `write` fills the file (returning the objects it
/// skipped); then it is finished, hashed and its sidecar written. On an
/// error nothing of the shard is left (the temporary file is removed).
pub(crate) fn write_shard_file(
    target: ShardTarget,
    write: impl FnOnce(&mut McapFile) -> Result<Vec<SkippedObject>>,
) -> Result<ShardEntry> {
    let (stage, index) = (target.stage, target.index);
    let rel = shard_file(stage, index);
    let path = target.out.join(&rel);
    let started = SHARDS_STARTED.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
    let mut file = McapFile::create_with_chunk_size(&path, target.chunk_bytes)?;
    let skipped = write(&mut file)?;
    pause_point("writing", started);
    let messages = file.counts().clone();
    file.finish()?;
    let (sha256, bytes) = file_sha256(&path)?;
    let (first_object, end_object) =
        shard_objects(index, target.plan.objects_per_shard, target.plan.objects);
    let entry = ShardEntry {
        stage: stage.name().into(),
        index,
        file: rel,
        first_object,
        end_object,
        messages,
        bytes,
        sha256,
        recipe_hash: target.plan.recipe_hash.clone(),
        renderer: target.renderer,
        model: target.model,
        skipped,
    };
    let text = serde_json::to_string_pretty(&entry).expect("an entry serialises");
    write_atomically(
        &target.out.join(sidecar_file(stage, index)),
        text.as_bytes(),
    )?;
    pause_point("written", started);
    Ok(entry)
}

/// [`write_shard_file`] for a stage made from the recipe.
fn write_shard(
    ctx: &Job,
    stage: Stage,
    index: u64,
    renderer: Option<String>,
    write: impl FnOnce(&mut McapFile) -> Result<Vec<SkippedObject>>,
) -> Result<ShardEntry> {
    write_shard_file(
        ShardTarget {
            out: &ctx.out,
            plan: &ctx.plan,
            stage,
            index,
            chunk_bytes: ctx.recipe.recipe.shards.chunk_bytes,
            renderer,
            model: None,
        },
        write,
    )
}

/// Objects `[a, b)` in batches of the thread count: computed in parallel,
/// handed to `write` in id order, so memory stays bounded.
fn in_batches<T: Send>(
    a: u64,
    b: u64,
    compute: impl Fn(u64) -> Result<T> + Sync,
    mut write: impl FnMut(u64, T) -> Result<()>,
) -> Result<()> {
    let batch = rayon::current_num_threads().max(1) as u64;
    let mut at = a;
    while at < b {
        let end = (at + batch).min(b);
        let results: Vec<Result<T>> = (at..end).into_par_iter().map(&compute).collect();
        for (id, result) in (at..end).zip(results) {
            write(id, result?)?;
        }
        at = end;
    }
    Ok(())
}

/// One object's objects-stage data, or why it was skipped.
enum ObjectData {
    Made {
        info: ObjectInfo,
        mesh: TriMesh,
        cloud: Vec<[f32; 3]>,
    },
    Skipped(ObjectInfo),
}

fn make_objects_shard(ctx: &Job, index: u64) -> Result<ShardEntry> {
    let (a, b) = shard_objects(index, ctx.plan.objects_per_shard, ctx.plan.objects);
    let r = &ctx.recipe.recipe;
    write_shard(ctx, Stage::Objects, index, None, |file| {
        let mut skipped = Vec::new();
        in_batches(
            a,
            b,
            |id| {
                let split = ctx.plan.splits[id as usize].clone();
                let data = match ctx.catalog.object(id) {
                    Ok(object) => {
                        let cloud = sample_surface(
                            &object.mesh,
                            r.objects.ground_truth_points,
                            derive_seed_path(r.seed, &[GROUND_TRUTH_STREAM, id]),
                        );
                        let (family, parts, attempt, source) = match &object.origin {
                            ObjectOrigin::Procedural {
                                family,
                                parts,
                                attempt,
                            } => (
                                family.to_string(),
                                parts.iter().map(|f| f.to_string()).collect(),
                                *attempt,
                                String::new(),
                            ),
                            ObjectOrigin::File { path } => {
                                (String::new(), Vec::new(), 0, path.display().to_string())
                            }
                        };
                        ObjectData::Made {
                            info: ObjectInfo {
                                object_id: id,
                                split,
                                description: object.describe(),
                                family,
                                part_families: parts,
                                attempt,
                                source_file: source,
                                vertex_count: object.mesh.vertex_count() as u32,
                                triangle_count: object.mesh.triangle_count() as u32,
                                surface_area_m2: object.mesh.surface_area(),
                                volume_m3: object.mesh.signed_volume(),
                                ground_truth_points: cloud.len() as u32,
                                skipped_reason: String::new(),
                            },
                            mesh: object.mesh,
                            cloud,
                        }
                    }
                    Err(e) => {
                        ctx.progress.println(&format!("skipping object {id}: {e}"));
                        ObjectData::Skipped(ObjectInfo {
                            object_id: id,
                            split,
                            skipped_reason: e.to_string(),
                            ..Default::default()
                        })
                    }
                };
                Ok(data)
            },
            |id, data| {
                let t = object_time_ns(id);
                match data {
                    ObjectData::Made { info, mesh, cloud } => {
                        file.write(topic::OBJECT_INFO, t, &info)?;
                        let entity = format!("object_{id}");
                        let rgba = object_color(r.seed, id);
                        let scene = mesh_scene(
                            &mesh,
                            &entity,
                            frame::OBJECT,
                            color(rgba[0] as f64, rgba[1] as f64, rgba[2] as f64, 1.0),
                            t,
                        );
                        file.write(topic::OBJECT_MESH, t, &scene)?;
                        file.write(
                            topic::GROUND_TRUTH,
                            t,
                            &point_cloud(&cloud, frame::OBJECT, t),
                        )?;
                    }
                    ObjectData::Skipped(info) => {
                        skipped.push(SkippedObject {
                            id,
                            reason: info.skipped_reason.clone(),
                        });
                        file.write(topic::OBJECT_INFO, t, &info)?;
                    }
                }
                ctx.progress.inc(1);
                Ok(())
            },
        )?;
        Ok(skipped)
    })
}

/// The meshes of shard `index`, read from its (complete) objects shard.
fn shard_meshes(ctx: &Job, index: u64) -> Result<BTreeMap<u64, TriMesh>> {
    let path = ctx.out.join(shard_file(Stage::Objects, index));
    match check_complete(&ctx.out, Stage::Objects, index, &ctx.plan.recipe_hash)? {
        Completeness::Complete => {}
        _ => bail!(
            "{}: the objects stage of shard {index} is missing or incomplete; run --stage objects first",
            path.display()
        ),
    }
    let shard = ShardReader::open(&path)?;
    let (a, b) = shard_objects(index, ctx.plan.objects_per_shard, ctx.plan.objects);
    let mut meshes = BTreeMap::new();
    for id in a..b {
        let t = object_time_ns(id);
        let info: ObjectInfo = shard.decode(topic::OBJECT_INFO, t)?;
        if !info.skipped_reason.is_empty() {
            continue;
        }
        let scene: SceneUpdate = shard.decode(topic::OBJECT_MESH, t)?;
        let mesh = mesh_of_scene(&scene)
            .map_err(|p| anyhow::anyhow!("{}: mesh of object {id}: {p}", path.display()))?;
        meshes.insert(id, mesh);
    }
    Ok(meshes)
}

fn renderer<'j>(ctx: &'j Job) -> &'j (DepthRenderer, String) {
    ctx.renderer
        .as_ref()
        .expect("the renderer is made for vision and grasps")
}

fn make_vision_shard(ctx: &Job, index: u64) -> Result<ShardEntry> {
    let meshes = shard_meshes(ctx, index)?;
    let (a, b) = shard_objects(index, ctx.plan.objects_per_shard, ctx.plan.objects);
    let (depth, name) = renderer(ctx);
    let setup = VisionSetup::default();
    let seed = ctx.recipe.recipe.seed;
    // OpenGL camera (−z forward, +y up) → optical frame (+z forward, +y down).
    let optical = Isometry3::from_parts(
        Default::default(),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f32::consts::PI),
    );
    write_shard(ctx, Stage::Vision, index, Some(name.clone()), |file| {
        in_batches(
            a,
            b,
            |id| {
                Ok(meshes
                    .get(&id)
                    .map(|mesh| depth.vision(mesh, &setup, object_color(seed, id))))
            },
            |id, image| {
                ctx.progress.inc(1);
                let Some(image) = image else { return Ok(()) };
                let t = object_time_ns(id);
                let c = &setup.camera;
                file.write(
                    topic::VISION_IMAGE,
                    t,
                    &rgb8_image(
                        &image.rgb,
                        image.width as u32,
                        image.height as u32,
                        frame::VISION_CAMERA,
                        t,
                    ),
                )?;
                file.write(
                    topic::VISION_CAMERA,
                    t,
                    &CameraModel {
                        object_id: id,
                        fov_y_degrees: c.fov_y_degrees as f64,
                        width: c.width as u32,
                        height: c.height as u32,
                        near: c.near as f64,
                        far: c.far as f64,
                        camera_to_object: Some(Pose::from_isometry(&setup.pose)),
                        object_color: object_color(seed, id).to_vec(),
                        ambient: setup.ambient,
                        lights_xyzi: setup
                            .lights
                            .iter()
                            .flat_map(|(p, i)| [p[0], p[1], p[2], *i])
                            .collect(),
                    },
                )?;
                let optical_frame = format!("{}_optical", frame::VISION_CAMERA);
                file.write(
                    topic::VISION_CALIBRATION,
                    t,
                    &camera_calibration(
                        c.fov_y_degrees as f64,
                        c.width as u32,
                        c.height as u32,
                        &optical_frame,
                        t,
                    ),
                )?;
                file.write(
                    topic::TF,
                    t,
                    &FrameTransforms {
                        transforms: vec![
                            frame_transform(frame::OBJECT, frame::VISION_CAMERA, &setup.pose, t),
                            frame_transform(frame::VISION_CAMERA, &optical_frame, &optical, t),
                        ],
                    },
                )?;
                Ok(())
            },
        )?;
        Ok(Vec::new())
    })
}

/// The outcome value of a finger.
fn outcome(o: FingerOutcome) -> Outcome {
    match o {
        FingerOutcome::Touch => Outcome::Touch,
        FingerOutcome::NoTouch => Outcome::NoTouch,
        FingerOutcome::NoIntersection => Outcome::NoIntersection,
    }
}

fn make_grasps_shard(ctx: &Job, index: u64) -> Result<ShardEntry> {
    let meshes = shard_meshes(ctx, index)?;
    let (a, b) = shard_objects(index, ctx.plan.objects_per_shard, ctx.plan.objects);
    let (depth, name) = renderer(ctx);
    let hand = ctx.hand.as_ref().expect("the hand is loaded for grasps");
    let settings = &ctx.recipe.recipe.grasps;
    let actions = paper_actions();
    write_shard(ctx, Stage::Grasps, index, Some(name.clone()), |file| {
        let t0 = object_time_ns(a);
        file.write(
            topic::NO_CONTACT_IMAGE,
            t0,
            &rgb8_image(&no_contact_image(121, 121), 121, 121, frame::OBJECT, t0),
        )?;
        let mut skipped = Vec::new();
        in_batches(
            a,
            b,
            |id| {
                let Some(mesh) = meshes.get(&id) else {
                    return Ok(None);
                };
                Ok(Some(grasp_object(
                    hand, depth, mesh, id, settings, &actions,
                )))
            },
            |id, grasps| {
                ctx.progress.inc(1);
                let (records, readings) = match grasps {
                    None => return Ok(()),
                    Some(Ok(grasps)) => grasps,
                    Some(Err(reason)) => {
                        ctx.progress.println(&format!(
                            "skipping object {id} in the grasps stage: {reason}"
                        ));
                        skipped.push(SkippedObject { id, reason });
                        return Ok(());
                    }
                };
                for (record, touches) in records.iter().zip(&readings) {
                    let t = action_time_ns(id, record.action);
                    let fingers = (0..4)
                        .map(|f| FingerTouch {
                            finger: f as u32,
                            finger_name: activetouch_shards::layout::FINGERS[f].into(),
                            outcome: outcome(record.fingers[f]) as i32,
                            physics_contact: record.physics_contact[f],
                            contact_pixels: touches[f].depth.contact_pixels() as u32,
                            sensor_to_object: Some(Pose::from_isometry(&record.sensor_poses[f])),
                        })
                        .collect();
                    let (hit_point, hit_normal) = match &record.placement {
                        Some(p) => (
                            p.hit_point.coords.iter().map(|&v| v as f64).collect(),
                            p.hit_normal.iter().map(|&v| v as f64).collect(),
                        ),
                        None => (Vec::new(), Vec::new()),
                    };
                    file.write(
                        topic::GRASP_OUTCOME,
                        t,
                        &GraspOutcome {
                            object_id: id,
                            action: record.action as u32,
                            placed: record.placement.is_some(),
                            hit_point,
                            hit_normal,
                            hand_to_object: Some(Pose::from_isometry(&record.base_pose)),
                            backoff_m: record.backoff as f64,
                            joint_angles: record.joint_angles.clone(),
                            fingers,
                        },
                    )?;
                    let mut transforms = vec![frame_transform(
                        frame::OBJECT,
                        frame::HAND,
                        &record.base_pose,
                        t,
                    )];
                    for f in 0..4 {
                        transforms.push(frame_transform(
                            frame::OBJECT,
                            &frame::sensor(f),
                            &record.sensor_poses[f],
                            t,
                        ));
                    }
                    file.write(topic::TF, t, &FrameTransforms { transforms })?;
                    // Touches only: a finger without contact has the
                    // constant no-contact image and no points, which the
                    // reader supplies from the outcome; a touch stores its
                    // depth code, from which the reader derives its image
                    // and points (FORMAT.md).
                    for (f, touch) in touches.iter().enumerate() {
                        if !touch.touch() {
                            continue;
                        }
                        file.write(
                            &topic::touch_depth(f),
                            t,
                            &depth_png_image(&touch.depth, &frame::sensor(f), t),
                        )?;
                    }
                }
                Ok(())
            },
        )?;
        Ok(skipped)
    })
}

/// One object's 50 grasps and their touch readings, or why the object
/// cannot be grasped (a mesh the physics cannot take, or a panic inside
/// the simulator or renderer): the grasps stage then skips that object,
/// as the objects stage skips a mesh it cannot make, instead of stopping
/// the whole run.
pub fn grasp_object(
    hand: &HandModel,
    depth: &DepthRenderer,
    mesh: &TriMesh,
    id: u64,
    settings: &GraspSettings,
    actions: &[Action],
) -> std::result::Result<(Vec<GraspRecord>, Vec<[TouchReading; 4]>), String> {
    let source = MeshSource::generated(format!("object {id}"));
    let run = || -> std::result::Result<_, String> {
        let mut world =
            GraspWorld::new(hand, mesh, &source, settings).map_err(|e| e.to_string())?;
        let mut records: Vec<_> = actions.iter().map(|a| world.grasp(a)).collect();
        let readings = sense_grasps(depth, mesh, &mut records);
        Ok((records, readings))
    };
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(run)) {
        Ok(result) => result,
        Err(panic) => {
            let what = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "a panic".into());
            Err(format!("the simulation panicked: {what}"))
        }
    }
}

/// What [`merge_manifest`] does with a stage that has some of its shards
/// but not all.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IncompleteStages {
    /// Fail, listing the missing shards (`gen-dataset manifest`: the user
    /// says every worker is done).
    Refuse,
    /// Leave the stage out of the manifest with a note on stderr: a stage
    /// that finished its own shards merges what is complete, so a later
    /// stage interrupted half way (or still running on other workers) does
    /// not stop an earlier one. The stage joins the manifest when it
    /// finishes.
    LeaveOut,
}

/// Merges the sidecars of `dir` into `manifest.json`. A stage with some of
/// its shards but not all is refused (the missing shards are listed) or
/// left out, as `incomplete` says.
pub fn merge_manifest(dir: &Path, incomplete: IncompleteStages) -> Result<PathBuf> {
    let plan = Plan::load(dir)?;
    let mut stages: BTreeMap<String, Vec<ShardEntry>> = BTreeMap::new();
    let mut missing = Vec::new();
    for stage in Stage::ALL {
        let mut entries = Vec::new();
        let mut absent = Vec::new();
        for index in 0..plan.num_shards {
            let sidecar = dir.join(sidecar_file(stage, index));
            if sidecar.exists() {
                let entry = load_sidecar(&sidecar)?;
                if entry.recipe_hash != plan.recipe_hash {
                    bail!(
                        "{}: made from recipe hash {}, the dataset's is {}",
                        sidecar.display(),
                        entry.recipe_hash,
                        plan.recipe_hash
                    );
                }
                entries.push(entry);
            } else {
                absent.push(index);
            }
        }
        if entries.is_empty() {
            continue;
        }
        if !absent.is_empty() {
            missing.push(format!("{}: shards {absent:?}", stage.name()));
            if incomplete == IncompleteStages::LeaveOut {
                continue;
            }
        }
        stages.insert(stage.name().into(), entries);
    }
    if !missing.is_empty() && incomplete == IncompleteStages::LeaveOut {
        eprintln!(
            "manifest: left out, not every shard made yet: {}; each joins the manifest when its stage finishes",
            missing.join("; ")
        );
    } else if !missing.is_empty() {
        bail!(
            "{}: not every shard is made yet ({}); rerun the missing workers, then `gen-dataset manifest`",
            dir.display(),
            missing.join("; ")
        );
    }
    // An object skipped by any stage (objects: no mesh; grasps: no
    // grasps) is in no split; the first stage's reason is kept.
    let mut first_reason: BTreeMap<u64, SkippedObject> = BTreeMap::new();
    for stage in Stage::ALL {
        for entry in stages.get(stage.name()).into_iter().flatten() {
            for s in &entry.skipped {
                first_reason.entry(s.id).or_insert_with(|| s.clone());
            }
        }
    }
    let skipped: Vec<SkippedObject> = first_reason.into_values().collect();
    let skipped_ids: Vec<u64> = skipped.iter().map(|s| s.id).collect();
    if stages.contains_key(Stage::Objects.name()) && skipped_ids.len() as u64 == plan.objects {
        let reasons: Vec<String> = skipped
            .iter()
            .take(3)
            .map(|s| format!("object {}: {}", s.id, s.reason))
            .collect();
        bail!(
            "{}: no usable object: all {} were skipped ({}{}); fix the meshes or the recipe",
            dir.display(),
            plan.objects,
            reasons.join("; "),
            if skipped.len() > 3 { "; …" } else { "" }
        );
    }
    // Every worker is done: temporary files of killed ones can go (not
    // while a stage left out may still have workers writing).
    if missing.is_empty() {
        remove_stale_tmp_files(dir)?;
    }
    let mut manifest = Manifest::new(
        plan.format_version,
        &plan.recipe_name,
        &plan.recipe_hash,
        &plan.recipe,
        plan.seed,
        plan.objects,
        plan.objects_per_shard,
        split_lists(&plan.splits, &skipped_ids),
    );
    manifest.skipped = skipped;
    for entry in stages.into_values().flatten() {
        manifest.add_shard(entry);
    }
    Ok(manifest.save(dir)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A mesh the physics cannot take (here none at all: no vertices, no
    /// hull) gives the grasps stage a reason to skip the object with, not
    /// an error that stops the run or a panic.
    #[test]
    fn an_object_the_physics_cannot_take_is_skipped_with_a_reason() {
        let flat = TriMesh {
            positions: Vec::new(),
            triangles: Vec::new(),
        };
        let hand = HandModel::allegro_right().unwrap();
        let Err(reason) = grasp_object(
            &hand,
            &DepthRenderer::RayCast,
            &flat,
            7,
            &GraspSettings::default(),
            &paper_actions(),
        ) else {
            panic!("an empty mesh cannot be grasped");
        };
        assert!(reason.contains("object 7"), "{reason}");
    }
}
