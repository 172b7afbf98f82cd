//! `gen-dataset preview`: pictures a person can check — a contact sheet of
//! 16 objects' vision images, and for one object a sheet of its 50
//! actions' middle-finger touch images (sensor depth → touch formula) and
//! the contact depth behind them.

use std::path::{Path, PathBuf};

use activetouch_geometry::MeshSource;
use activetouch_geometry::actions::paper_actions;
use activetouch_objects::ObjectCatalog;
use activetouch_rendering::renderer::DepthRenderer;
use activetouch_rendering::sheet::{contact_sheet, write_png};
use activetouch_rendering::touch::{MAX_DEPTH, SENSING_CAMERA, in_contact};
use activetouch_rendering::vision::{RgbImage, VisionSetup, object_color};
use activetouch_simulation::grasp::GraspWorld;
use activetouch_simulation::hand::MIDDLE_FINGER;
use anyhow::{Context, Result};

use crate::recipe::LoadedRecipe;
use crate::sensing::sense_grasps;

/// The two sheets written.
pub struct PreviewReport {
    pub vision_sheet: PathBuf,
    pub touch_sheet: PathBuf,
    /// The middle-finger sensors' contact depth, same layout.
    pub depth_sheet: PathBuf,
    pub renderer: &'static str,
    /// Middle-finger touches among the 50 actions.
    pub touches: usize,
    /// (agreeing, compared) sensor touch vs physics contact, every finger.
    pub sensor_physics_agreement: (usize, usize),
}

/// Writes `vision_sheet.png` (the first 16 objects) and
/// `touch_sheet_object_<id>.png` (object `id`'s 50 middle-finger touches) to `out`.
pub fn run(
    recipe: &LoadedRecipe,
    object: u64,
    out: &Path,
    allow_gpu: bool,
) -> Result<PreviewReport> {
    let r = &recipe.recipe;
    let catalog = ObjectCatalog::new(&r.objects, r.seed, recipe.dir())
        .with_context(|| format!("recipe {}", recipe.path.display()))?;
    let renderer = DepthRenderer::new(allow_gpu);
    let setup = VisionSetup::default();
    let count = catalog.len().min(16) as u64;
    let mut visions = Vec::new();
    for id in 0..count {
        let o = catalog.object(id)?;
        visions.push(renderer.vision(&o.mesh, &setup, object_color(r.seed, id)));
    }
    let vision_sheet = out.join("vision_sheet.png");
    write_png(&vision_sheet, &contact_sheet(&visions, 4, 4))
        .with_context(|| format!("cannot write {}", vision_sheet.display()))?;

    let o = catalog.object(object)?;
    let hand = r.hand.load(recipe.dir())?;
    let mut world = GraspWorld::new(
        &hand,
        &o.mesh,
        &MeshSource::generated(format!("object {object}")),
        &r.grasps,
    )?;
    let mut records: Vec<_> = paper_actions().iter().map(|a| world.grasp(a)).collect();
    let readings = sense_grasps(&renderer, &o.mesh, &mut records);
    let touches = readings.iter().filter(|t| t[MIDDLE_FINGER].touch()).count();
    // Sensor verdict against the physics contact, all fingers of placed grasps.
    let (mut agree, mut compared) = (0, 0);
    for (record, reading) in records.iter().zip(&readings) {
        if record.placement.is_some() {
            for (contact, sensed) in record.physics_contact.iter().zip(reading) {
                compared += 1;
                agree += usize::from(*contact == sensed.touch());
            }
        }
    }
    let images: Vec<RgbImage> = readings
        .into_iter()
        .map(|t| RgbImage {
            width: 121,
            height: 121,
            rgb: t[MIDDLE_FINGER].image(),
        })
        .collect();
    let touch_sheet = out.join(format!("touch_sheet_object_{object:05}.png"));
    write_png(&touch_sheet, &contact_sheet(&images, 10, 3))
        .with_context(|| format!("cannot write {}", touch_sheet.display()))?;
    // The same sensors' contact depth: the touch formula shades only
    // gradients, so a flat contact looks much like none; this shows where
    // the patch is (brighter = closer, black = no contact).
    let poses: Vec<_> = records
        .iter()
        .filter(|r| r.placement.is_some())
        .map(|r| r.sensor_poses[MIDDLE_FINGER])
        .collect();
    let mut depths = renderer
        .depths(&o.mesh, &SENSING_CAMERA, &poses)
        .into_iter();
    let depth_images: Vec<RgbImage> = records
        .iter()
        .map(|r| {
            let depth = r.placement.as_ref().and_then(|_| depths.next());
            let rgb = (0..121 * 121)
                .flat_map(|k| {
                    let d = depth.as_ref().map_or(0.0, |d| d.depth[k]);
                    let v = if in_contact(d, MAX_DEPTH) {
                        (64.0 + 191.0 * (MAX_DEPTH - d) / MAX_DEPTH) as u8
                    } else {
                        0
                    };
                    [v, v, v]
                })
                .collect();
            RgbImage {
                width: 121,
                height: 121,
                rgb,
            }
        })
        .collect();
    let depth_sheet = out.join(format!("touch_depth_sheet_object_{object:05}.png"));
    write_png(&depth_sheet, &contact_sheet(&depth_images, 10, 3))
        .with_context(|| format!("cannot write {}", depth_sheet.display()))?;
    Ok(PreviewReport {
        vision_sheet,
        touch_sheet,
        depth_sheet,
        renderer: renderer.name(),
        touches,
        sensor_physics_agreement: (agree, compared),
    })
}
