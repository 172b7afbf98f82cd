//! The objects stage: each object's metadata, mesh and ground-truth cloud.

use std::collections::BTreeMap;

use activetouch_geometry::TriMesh;
use activetouch_geometry::rng::derive_seed_path;
use activetouch_geometry::sample::sample_surface;
use activetouch_objects::ObjectOrigin;
use activetouch_shards::ShardReader;
use activetouch_shards::foxglove_convert::{color, mesh_of_scene, mesh_scene, point_cloud};
use activetouch_shards::layout::{Stage, frame, object_time_ns, shard_file, topic};
use activetouch_shards::manifest::{ShardEntry, SkippedObject};
use activetouch_shards::schema::ObjectInfo;
use anyhow::{Result, bail};
use foxglove::messages::SceneUpdate;

use activetouch_rendering::vision::object_color;

use super::{Job, in_batches, write_shard};
use activetouch_shards::shard_files::{Completeness, check_complete};

/// One object's objects-stage data, or why it was skipped.
enum ObjectData {
    Made {
        info: ObjectInfo,
        mesh: TriMesh,
        cloud: Vec<[f32; 3]>,
    },
    Skipped(ObjectInfo),
}

pub(super) fn make_objects_shard(ctx: &Job, index: u64) -> Result<ShardEntry> {
    let (a, b) = ctx.plan.identity.shard_range(index);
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
                            derive_seed_path(
                                r.seed,
                                &[activetouch_geometry::rng::streams::GROUND_TRUTH, id],
                            ),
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
pub(super) fn shard_meshes(ctx: &Job, index: u64) -> Result<BTreeMap<u64, TriMesh>> {
    let path = ctx.out.join(shard_file(Stage::Objects, index));
    match check_complete(
        &ctx.out,
        Stage::Objects,
        index,
        &ctx.plan.identity.recipe_hash,
    )? {
        Completeness::Complete => {}
        _ => bail!(
            "{}: the objects stage of shard {index} is missing or incomplete; run --stage objects first",
            path.display()
        ),
    }
    let shard = ShardReader::open(&path)?;
    let (a, b) = ctx.plan.identity.shard_range(index);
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
