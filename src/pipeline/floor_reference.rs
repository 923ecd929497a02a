//! A reference texture taken the way a robot takes one: a square of floor cut from a frame where
//! the ground-plane stage labels every pixel of it ground, in front of the robot (bottom centre of
//! the image: the floor just ahead). Joins the ground stage's labels with the network's reference
//! input, hence here in `pipeline`.
//!
//! Search: squares from half the image's shorter side down to [`MIN_SIDE_PX`]; for each side, from
//! the bottom row upwards (closest floor first) and from the centre column outwards; the first
//! square whose pixels are at least [`MIN_GROUND_FRACTION`] ground wins. A summed-area table makes
//! each test O(1). Plumbing (once per run), allocates.

use crate::cloud::Label;
use crate::ingest::RgbImage;

/// The smallest square worth using as a reference, pixels.
pub const MIN_SIDE_PX: u32 = 48;
/// Share of a square's pixels that must be ground.
pub const MIN_GROUND_FRACTION: f32 = 0.98;
/// Search step of sides and positions, pixels.
const STEP_PX: u32 = 4;

/// Where the crop was taken: top-left corner and side, pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FloorCrop {
    /// Left column.
    pub x: u32,
    /// Top row.
    pub y: u32,
    /// Side.
    pub side: u32,
}

/// Find the floor square in front of the robot in `labels` (one [`Label`] byte per pixel of a
/// `width` x `height` image); `None` when no square of [`MIN_SIDE_PX`] is floor.
pub fn find_floor_crop(labels: &[u8], width: u32, height: u32) -> Option<FloorCrop> {
    let (w, h) = (width as usize, height as usize);
    if labels.len() != w * h || w == 0 || h == 0 {
        return None;
    }
    // sat[(y) * (w + 1) + x] = ground pixels in rows < y, columns < x.
    let mut sat = vec![0u32; (w + 1) * (h + 1)];
    for y in 0..h {
        let mut row = 0u32;
        for x in 0..w {
            row += u32::from(labels[y * w + x] == Label::Ground as u8);
            sat[(y + 1) * (w + 1) + x + 1] = sat[y * (w + 1) + x + 1] + row;
        }
    }
    let ground = |x: usize, y: usize, s: usize| {
        sat[(y + s) * (w + 1) + x + s] + sat[y * (w + 1) + x]
            - sat[y * (w + 1) + x + s]
            - sat[(y + s) * (w + 1) + x]
    };
    let max_side = width.min(height) / 2;
    let mut side = max_side - max_side % STEP_PX;
    while side >= MIN_SIDE_PX {
        let s = side as usize;
        let need = (MIN_GROUND_FRACTION * (s * s) as f32).ceil() as u32;
        let centre = (w - s) / 2;
        let mut y = h - s;
        loop {
            // Centre first, then alternately right and left, up to the image border.
            let mut dx = 0usize;
            loop {
                let right = centre + dx;
                let left = centre.checked_sub(dx);
                if right + s <= w && ground(right, y, s) >= need {
                    return Some(FloorCrop {
                        x: right as u32,
                        y: y as u32,
                        side,
                    });
                }
                if let Some(l) = left.filter(|_| dx > 0) {
                    if ground(l, y, s) >= need {
                        return Some(FloorCrop {
                            x: l as u32,
                            y: y as u32,
                            side,
                        });
                    }
                }
                if right + s > w && left.is_none() {
                    break;
                }
                dx += STEP_PX as usize;
            }
            // Only the lower half of the image is "in front of the robot".
            if y < h / 2 + STEP_PX as usize {
                break;
            }
            y -= STEP_PX as usize;
        }
        side -= STEP_PX;
    }
    None
}

/// Cut `crop` out of `color`.
pub fn cut(color: &RgbImage, crop: FloorCrop) -> Option<image::RgbImage> {
    let img = image::RgbImage::from_raw(color.width, color.height, color.data.clone())?;
    let fits = crop.x + crop.side <= color.width && crop.y + crop.side <= color.height;
    fits.then(|| image::imageops::crop_imm(&img, crop.x, crop.y, crop.side, crop.side).to_image())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_largest_closest_central_floor_square_wins() {
        let (w, h) = (160u32, 120u32);
        let g = Label::Ground as u8;
        let o = Label::Obstacle as u8;
        // Floor in the lower 60 rows, but an obstacle post in the middle of the bottom rows.
        let mut labels = vec![o; (w * h) as usize];
        for y in 60..h {
            for x in 0..w {
                let post = (76..84).contains(&x) && y >= 70;
                labels[(y * w + x) as usize] = if post { o } else { g };
            }
        }
        let c = find_floor_crop(&labels, w, h).expect("crop");
        assert_eq!(c.side, 60, "{c:?}");
        // 60 px square at the bottom, the first position right of the centre that keeps the
        // post (50 rows x 8 columns) out of it beyond the 2 % allowed: clear of it at x = 86.
        assert_eq!((c.x, c.y + c.side), (86, h), "{c:?}");
        for y in c.y..c.y + c.side {
            for x in c.x..c.x + c.side {
                assert_eq!(labels[(y * w + x) as usize], g);
            }
        }
        let mut color = RgbImage::new(w, h);
        color.data.fill(7);
        let img = cut(&color, c).expect("cut");
        assert_eq!(img.dimensions(), (60, 60));
        // No floor at all: no crop.
        assert_eq!(find_floor_crop(&vec![o; (w * h) as usize], w, h), None);
        assert_eq!(find_floor_crop(&labels[..10], w, h), None);
    }
}
