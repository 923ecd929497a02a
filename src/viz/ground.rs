//! Overlays of the ground-plane stage for people to inspect (tiny-skia): the color image with
//! ground tinted blue and obstacles red (no-depth pixels darkened), next to the obstacle grid
//! (unknown grey, free white, occupied dark red, 1 m grid lines, the robot as a triangle pointing
//! forward = up in the panel). Plumbing, not hot path: allocates freely.

use std::path::Path;

use tiny_skia::{
    Color, FillRule, FilterQuality, Paint, PathBuilder, Pixmap, PixmapPaint, Stroke, Transform,
};

use crate::cloud::{Label, OccupancyGrid};
use crate::ingest::RgbImage;

/// Errors of the overlay drawing.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    /// Image and labels disagree, or a size is zero.
    #[error("overlay: {0}")]
    Size(String),
    /// Writing the PNG failed.
    #[error("{path}: cannot write PNG: {message}")]
    Write {
        /// The file.
        path: std::path::PathBuf,
        /// The encoder's or OS message.
        message: String,
    },
}

const BLUE: [f32; 3] = [30.0, 110.0, 255.0];
const RED: [f32; 3] = [255.0, 40.0, 30.0];

/// The color image with labels blended in: ground blue, obstacle red, no depth darkened.
pub fn label_overlay(color: &RgbImage, labels: &[u8]) -> Result<Pixmap, VizError> {
    let n = color.width as usize * color.height as usize;
    if labels.len() != n || color.data.len() != 3 * n {
        return Err(VizError::Size(format!(
            "{} labels for a {}x{} image",
            labels.len(),
            color.width,
            color.height
        )));
    }
    let mut pm = Pixmap::new(color.width, color.height)
        .ok_or_else(|| VizError::Size("empty image".into()))?;
    let alpha = 0.45f32;
    for ((px, c), &l) in pm
        .data_mut()
        .chunks_exact_mut(4)
        .zip(color.data.chunks_exact(3))
        .zip(labels)
    {
        let rgb = [c[0] as f32, c[1] as f32, c[2] as f32];
        let out = match l {
            x if x == Label::Ground as u8 => blend(rgb, BLUE, alpha),
            x if x == Label::Obstacle as u8 => blend(rgb, RED, alpha),
            _ => [rgb[0] * 0.35, rgb[1] * 0.35, rgb[2] * 0.35],
        };
        px[0] = out[0] as u8;
        px[1] = out[1] as u8;
        px[2] = out[2] as u8;
        px[3] = 255;
    }
    Ok(pm)
}

fn blend(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

/// The grid as a square panel of `side_px`: forward is up, left is left; cells shaded (unknown
/// grey, free white, occupied dark red), 1 m lines, the robot as a triangle at its origin cell.
pub fn grid_panel(grid: &OccupancyGrid, side_px: u32) -> Result<Pixmap, VizError> {
    let (gw, gh) = (grid.width, grid.height);
    // Panel row = forward (x) decreasing upwards, panel column = left (y) decreasing rightwards.
    let mut cells = Pixmap::new(gh, gw).ok_or_else(|| VizError::Size("empty grid".into()))?;
    {
        let data = cells.data_mut();
        for col in 0..gw {
            for row in 0..gh {
                let v = grid.data[(row * gw + col) as usize];
                let rgb = match v {
                    0 => [250, 250, 250],
                    100 => [150, 20, 20],
                    _ => [120, 120, 120],
                };
                let (px, py) = (gh - 1 - row, gw - 1 - col);
                let i = 4 * (py * gh + px) as usize;
                data[i..i + 4].copy_from_slice(&[rgb[0], rgb[1], rgb[2], 255]);
            }
        }
    }
    let side = side_px.max(16);
    let mut panel = Pixmap::new(side, side).ok_or_else(|| VizError::Size("empty panel".into()))?;
    panel.fill(Color::from_rgba8(40, 40, 40, 255));
    let scale = side as f32 / gw.max(gh) as f32;
    let paint = PixmapPaint {
        quality: FilterQuality::Nearest,
        ..PixmapPaint::default()
    };
    panel.draw_pixmap(
        0,
        0,
        cells.as_ref(),
        &paint,
        Transform::from_scale(scale, scale),
        None,
    );
    // 1 m lines.
    let mut line = Paint::default();
    line.set_color_rgba8(60, 160, 255, 110);
    let stroke = Stroke {
        width: 1.0,
        ..Stroke::default()
    };
    let cells_per_m = 1.0 / grid.resolution_m;
    let m_to_px = |m_from_origin: f32| m_from_origin * cells_per_m * scale;
    let span_x = gw as f32 * grid.resolution_m;
    let span_y = gh as f32 * grid.resolution_m;
    let mut pb = PathBuilder::new();
    let mut k = 0.0f32;
    while k <= span_x + 1e-3 {
        let y = m_to_px(span_x - k);
        pb.move_to(0.0, y);
        pb.line_to(gh as f32 * scale, y);
        k += 1.0;
    }
    let mut k = 0.0f32;
    while k <= span_y + 1e-3 {
        let x = m_to_px(k);
        pb.move_to(x, 0.0);
        pb.line_to(x, gw as f32 * scale);
        k += 1.0;
    }
    if let Some(p) = pb.finish() {
        panel.stroke_path(&p, &line, &stroke, Transform::identity(), None);
    }
    // The robot at the floor-frame origin, pointing forward (up).
    let ox = m_to_px(gh as f32 * grid.resolution_m + grid.origin_m[1]);
    let oy = m_to_px(gw as f32 * grid.resolution_m + grid.origin_m[0]);
    let r = (side as f32 / 40.0).max(4.0);
    let mut pb = PathBuilder::new();
    pb.move_to(ox, oy - 1.6 * r);
    pb.line_to(ox - r, oy + r);
    pb.line_to(ox + r, oy + r);
    pb.close();
    if let Some(p) = pb.finish() {
        let mut fill = Paint::default();
        fill.set_color_rgba8(30, 110, 255, 255);
        fill.anti_alias = true;
        panel.fill_path(&p, &fill, FillRule::Winding, Transform::identity(), None);
    }
    Ok(panel)
}

/// The label overlay with the grid panel (as tall as the image) to its right.
pub fn ground_overlay(
    color: &RgbImage,
    labels: &[u8],
    grid: &OccupancyGrid,
) -> Result<Pixmap, VizError> {
    let left = label_overlay(color, labels)?;
    let panel = grid_panel(grid, color.height)?;
    let mut out = Pixmap::new(
        left.width() + panel.width(),
        left.height().max(panel.height()),
    )
    .ok_or_else(|| VizError::Size("empty overlay".into()))?;
    out.fill(Color::BLACK);
    let paint = PixmapPaint::default();
    out.draw_pixmap(0, 0, left.as_ref(), &paint, Transform::identity(), None);
    out.draw_pixmap(
        left.width() as i32,
        0,
        panel.as_ref(),
        &paint,
        Transform::identity(),
        None,
    );
    Ok(out)
}

/// Write `pm` as a PNG, creating parent folders.
pub fn save_png(pm: &Pixmap, path: &Path) -> Result<(), VizError> {
    let err = |message: String| VizError::Write {
        path: path.to_path_buf(),
        message,
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| err(e.to_string()))?;
    }
    pm.save_png(path).map_err(|e| err(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cloud::GridConfig;

    #[test]
    fn overlay_colors_and_sizes() {
        let mut c = RgbImage::new(4, 2);
        c.data.fill(100);
        let labels = [1u8, 2, 0, 1, 1, 1, 2, 0];
        let pm = label_overlay(&c, &labels).expect("overlay");
        let d = pm.data();
        assert!(d[2] > d[0], "ground is blue");
        assert!(d[4] > d[6], "obstacle is red");
        assert!(label_overlay(&c, &labels[..3]).is_err());
        let g = OccupancyGrid::new(&GridConfig::default());
        let o = ground_overlay(&c, &labels, &g).expect("overlay");
        assert_eq!((o.width(), o.height()), (4 + 16, 16));
    }
}
