//! Figures of what was learned, rendered with the dataset's own vision
//! renderer (ray casting, the vision camera and lights).

use std::path::Path;

use activetouch_rendering::raycast::RayCaster;
use activetouch_rendering::sheet::{contact_sheet, write_png};
use activetouch_rendering::vision::VisionSetup;
use activetouch_shards::Dataset;
use anyhow::{Context, Result};

/// Figure 2's layout: one row per query object, the object first, then its
/// nearest neighbours in latent space; each cell the object's ground-truth
/// mesh seen from the vision camera's direction (256 × 256).
pub fn latent_neighbours(dataset: &Dataset, rows: &[(u64, Vec<u64>)], path: &Path) -> Result<()> {
    let setup = VisionSetup::whole_object();
    let columns = rows.iter().map(|(_, n)| n.len() + 1).max().unwrap_or(1);
    let mut images = Vec::new();
    for (query, near) in rows {
        for (k, &id) in std::iter::once(query).chain(near.iter()).enumerate() {
            let mesh = dataset.object(id)?.mesh;
            // The query in orange, its neighbours in grey-blue.
            let color = if k == 0 {
                [0.95, 0.6, 0.25]
            } else {
                [0.6, 0.7, 0.85]
            };
            images.push(RayCaster::new(&mesh).vision(&setup, color));
        }
        while images.len() % columns != 0 {
            images.push(activetouch_rendering::vision::RgbImage {
                width: setup.camera.width,
                height: setup.camera.height,
                rgb: vec![0; setup.camera.width * setup.camera.height * 3],
            });
        }
    }
    if images.is_empty() {
        return Ok(());
    }
    write_png(path, &contact_sheet(&images, columns, 4))
        .with_context(|| format!("cannot write {}", path.display()))
}
