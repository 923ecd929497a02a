//! Pictures of the published traversability for people (`mosts demo`): the colour image with the
//! classes of the traversability image tinted (drivable green, texture obstacle orange, geometric
//! obstacle red, unknown darkened), and that overlay with the traversability grid beside it
//! ([`super::ground::grid_panel`], as tall as the image). Inputs are what a planner receives:
//! class bytes `layout::CLASS_*` per camera pixel and grid cells. Plumbing: allocates freely.

use std::path::Path;

use super::ground::{grid_panel, VizError};
use crate::cloud::OccupancyGrid;
use crate::ingest::RgbImage;
use crate::publish::layout;

/// Tint colours of the classes, indexed by `layout::CLASS_*` (unknown is darkened instead).
pub const CLASS_RGB: [[f32; 3]; 4] = [
    [0.0, 0.0, 0.0],
    [40.0, 200.0, 60.0],
    [255.0, 170.0, 0.0],
    [230.0, 30.0, 30.0],
];

/// How much of the tint a classified pixel gets.
const TINT: f32 = 0.45;
/// Brightness left to an unknown (no depth) pixel.
const UNKNOWN_BRIGHTNESS: f32 = 0.35;

/// The colour image with `classes` (one `layout::CLASS_*` byte per pixel) tinted.
pub fn class_overlay(color: &RgbImage, classes: &[u8]) -> Result<image::RgbImage, VizError> {
    let n = color.width as usize * color.height as usize;
    if classes.len() != n || color.data.len() != 3 * n || n == 0 {
        return Err(VizError::Size(format!(
            "{} classes for a {}x{} image",
            classes.len(),
            color.width,
            color.height
        )));
    }
    let mut img = image::RgbImage::new(color.width, color.height);
    for ((px, c), &k) in img
        .pixels_mut()
        .zip(color.data.chunks_exact(3))
        .zip(classes)
    {
        let rgb = [c[0] as f32, c[1] as f32, c[2] as f32];
        let out = if k == layout::CLASS_UNKNOWN {
            rgb.map(|v| v * UNKNOWN_BRIGHTNESS)
        } else {
            let t = CLASS_RGB[(k as usize).min(3)];
            [0, 1, 2].map(|i| rgb[i] + (t[i] - rgb[i]) * TINT)
        };
        px.0 = out.map(|v| v as u8);
    }
    Ok(img)
}

/// The class overlay with the grid panel (as tall as the image) to its right.
pub fn frame_overlay(
    color: &RgbImage,
    classes: &[u8],
    grid: &OccupancyGrid,
) -> Result<image::RgbImage, VizError> {
    let left = class_overlay(color, classes)?;
    let panel = grid_panel(grid, color.height)?;
    let (lw, h) = left.dimensions();
    let mut out = image::RgbImage::new(lw + panel.width(), h.max(panel.height()));
    image::imageops::replace(&mut out, &left, 0, 0);
    // The panel is opaque, so tiny-skia's premultiplied RGBA is plain RGBA here.
    for (y, row) in panel
        .data()
        .chunks_exact(4 * panel.width() as usize)
        .enumerate()
    {
        for (x, p) in row.chunks_exact(4).enumerate() {
            out.put_pixel(lw + x as u32, y as u32, image::Rgb([p[0], p[1], p[2]]));
        }
    }
    Ok(out)
}

/// The share of pixels classed drivable.
pub fn drivable_fraction(classes: &[u8]) -> f32 {
    if classes.is_empty() {
        return 0.0;
    }
    let n = classes
        .iter()
        .filter(|&&c| c == layout::CLASS_DRIVABLE)
        .count();
    n as f32 / classes.len() as f32
}

/// Write an RGB image as a PNG with fast compression (one per frame: encoding speed matters more
/// than size), creating parent folders.
pub fn save_rgb_png(img: &image::RgbImage, path: &Path) -> Result<(), VizError> {
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    use image::ImageEncoder;
    let err = |message: String| VizError::Write {
        path: path.to_path_buf(),
        message,
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| err(e.to_string()))?;
    }
    let file = std::fs::File::create(path).map_err(|e| err(e.to_string()))?;
    let enc = PngEncoder::new_with_quality(
        std::io::BufWriter::new(file),
        CompressionType::Fast,
        FilterType::Sub,
    );
    enc.write_image(
        img.as_raw(),
        img.width(),
        img.height(),
        image::ExtendedColorType::Rgb8,
    )
    .map_err(|e| err(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cloud::GridConfig;

    #[test]
    fn classes_are_tinted_and_the_grid_sits_beside() {
        let mut c = RgbImage::new(4, 2);
        c.data.fill(100);
        let classes = [
            layout::CLASS_DRIVABLE,
            layout::CLASS_TEXTURE_OBSTACLE,
            layout::CLASS_GEOMETRIC_OBSTACLE,
            layout::CLASS_UNKNOWN,
            1,
            1,
            1,
            1,
        ];
        let img = class_overlay(&c, &classes).expect("overlay");
        let px = |x, y| img.get_pixel(x, y).0;
        assert!(px(0, 0)[1] > px(0, 0)[0], "drivable is green");
        assert!(px(1, 0)[0] > px(1, 0)[2], "texture obstacle is orange");
        assert!(px(2, 0)[0] > px(2, 0)[1], "geometric obstacle is red");
        assert!(px(3, 0)[0] < 100, "unknown is darkened");
        assert!(class_overlay(&c, &classes[..3]).is_err());
        assert_eq!(drivable_fraction(&classes), 5.0 / 8.0);
        let g = OccupancyGrid::new(&GridConfig::default());
        let o = frame_overlay(&c, &classes, &g).expect("frame");
        // grid_panel draws at least 16 px.
        assert_eq!(o.dimensions(), (4 + 16, 16));
    }
}
