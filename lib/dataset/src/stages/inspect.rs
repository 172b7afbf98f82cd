//! `gen-dataset inspect DIR --object ID`: one object's records printed, and
//! its pictures and geometry written, all read back from the shards:
//! `object_N_vision.png`, `object_N_touches.png` (50 actions × 4 fingers),
//! `object_N_mesh.ply`, `object_N_ground_truth.ply` and
//! `object_N_touch_points.ply` (every touch's local points, object frame).

use activetouch_config::protocol::{ACTIONS, FINGER_COUNT};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use activetouch_geometry::io::ply;
use activetouch_rendering::sheet::{contact_sheet, write_png};
use activetouch_rendering::vision::RgbImage;
use activetouch_shards::layout::FINGERS;
use activetouch_shards::schema::Outcome;
use activetouch_shards::{Dataset, Stage};
use anyhow::{Context, Result};

/// What `inspect` printed and wrote.
pub struct InspectReport {
    pub text: String,
    pub files: Vec<PathBuf>,
}

fn outcome_letter(o: Outcome) -> char {
    match o {
        Outcome::Touch => 'T',
        Outcome::NoTouch => '.',
        Outcome::NoIntersection => 'x',
        Outcome::Unspecified => '?',
    }
}

/// Inspects object `id` of the dataset in `dir`, writing files to `out`.
pub fn run(dir: &Path, id: u64, out: &Path) -> Result<InspectReport> {
    let dataset = Dataset::open(dir)?;
    let m = dataset.manifest();
    if id >= m.identity.objects {
        anyhow::bail!(
            "{}: object {id} does not exist (the dataset has objects 0..{})",
            dir.display(),
            m.identity.objects
        );
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut text = String::new();
    let mut files = Vec::new();
    let info = dataset.object_info(id)?;
    writeln!(
        text,
        "object {id}: {} (split {})",
        info.description, info.split
    )?;
    if !info.skipped_reason.is_empty() {
        writeln!(
            text,
            "  skipped when the dataset was made: {}",
            info.skipped_reason
        )?;
        return Ok(InspectReport { text, files });
    }
    let object = dataset.object(id)?;
    writeln!(
        text,
        "  mesh: {} vertices, {} triangles, area {:.4} m², volume {:.5} m³; ground truth: {} points",
        info.vertex_count,
        info.triangle_count,
        info.surface_area_m2,
        info.volume_m3,
        object.ground_truth.len()
    )?;
    let name = |suffix: &str| out.join(format!("object_{id:05}_{suffix}"));
    let mesh_file = name("mesh.ply");
    ply::write_mesh(&mesh_file, &object.mesh)?;
    let gt_file = name("ground_truth.ply");
    ply::write_points(&gt_file, &object.ground_truth)?;
    files.extend([mesh_file, gt_file]);

    if m.stages.contains_key(Stage::Vision.name()) {
        let vision = dataset.vision(id)?;
        let c = &vision.camera;
        let pose = c.camera_to_object.unwrap_or_default();
        writeln!(
            text,
            "  vision: {}×{} image, camera {:.0}° at ({:.3}, {:.3}, {:.3}) m, colour {:?}",
            vision.width, vision.height, c.fov_y_degrees, pose.px, pose.py, pose.pz, c.object_color
        )?;
        let file = name("vision.png");
        write_png(
            &file,
            &RgbImage {
                width: vision.width as usize,
                height: vision.height as usize,
                rgb: vision.rgb,
            },
        )
        .with_context(|| format!("cannot write {}", file.display()))?;
        files.push(file);
    }

    if m.stages.contains_key(Stage::Grasps.name()) {
        writeln!(
            text,
            "  grasps (T touch, . no touch, x no intersection; index middle ring thumb):"
        )?;
        let mut images = Vec::new();
        let mut points = Vec::new();
        let mut touches = [0usize; FINGER_COUNT];
        for action in 0..ACTIONS {
            let g = dataset.grasp(id, action)?;
            let mut row = String::new();
            for (f, count) in touches.iter_mut().enumerate() {
                let t = dataset.touch(id, action, f)?;
                row.push(outcome_letter(t.outcome));
                if t.outcome == Outcome::Touch {
                    *count += 1;
                }
                points.extend_from_slice(&t.local_points);
                images.push(RgbImage {
                    width: 121,
                    height: 121,
                    rgb: t.image,
                });
            }
            let pixels: Vec<u32> = g.fingers.iter().map(|f| f.contact_pixels).collect();
            writeln!(
                text,
                "    action {action:2}: {row}  contact pixels {pixels:?}  backoff {:.1} mm",
                g.backoff_m * 1e3
            )?;
        }
        for (f, n) in touches.iter().enumerate() {
            writeln!(text, "  {}: {n} of 50 actions touch", FINGERS[f])?;
        }
        let sheet = name("touches.png");
        write_png(&sheet, &contact_sheet(&images, 20, 2))
            .with_context(|| format!("cannot write {}", sheet.display()))?;
        files.push(sheet);
        if !points.is_empty() {
            let file = name("touch_points.ply");
            ply::write_points(&file, &points)?;
            files.push(file);
        }
    }
    Ok(InspectReport { text, files })
}
