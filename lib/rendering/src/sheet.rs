//! Contact sheets: many RGB images tiled in a grid, written as PNG, for a
//! person to look at what was generated.

use std::path::Path;

use crate::vision::RgbImage;

/// Tiles `images` (all the same size) in rows of `columns`, separated by
/// `gap` pixels of grey.
pub fn contact_sheet(images: &[RgbImage], columns: usize, gap: usize) -> RgbImage {
    assert!(!images.is_empty(), "a contact sheet needs images");
    let (w, h) = (images[0].width, images[0].height);
    let columns = columns.max(1).min(images.len());
    let rows = images.len().div_ceil(columns);
    let width = columns * w + (columns + 1) * gap;
    let height = rows * h + (rows + 1) * gap;
    let mut rgb = vec![64u8; width * height * 3];
    for (k, img) in images.iter().enumerate() {
        assert_eq!(
            (img.width, img.height),
            (w, h),
            "contact sheet images differ in size"
        );
        let (x0, y0) = (
            gap + (k % columns) * (w + gap),
            gap + (k / columns) * (h + gap),
        );
        for r in 0..h {
            let src = &img.rgb[r * w * 3..(r + 1) * w * 3];
            let at = ((y0 + r) * width + x0) * 3;
            rgb[at..at + w * 3].copy_from_slice(src);
        }
    }
    RgbImage { width, height, rgb }
}

/// Writes an RGB image as PNG.
pub fn write_png(path: &Path, image: &RgbImage) -> std::io::Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let file = std::io::BufWriter::new(std::fs::File::create(path)?);
    let mut encoder = png::Encoder::new(file, image.width as u32, image.height as u32);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().map_err(std::io::Error::other)?;
    writer
        .write_image_data(&image.rgb)
        .map_err(std::io::Error::other)?;
    writer.finish().map_err(std::io::Error::other)
}
