//! Synthetic outputs with known content, for running planners and tests before (or without) the
//! real pipeline: `mosts fake-publisher` publishes them frame after frame.
//!
//! Scene of frame `seq` (levelled robot frame, x forward, y left, metres): a 200 x 200 grid at
//! 5 cm with the robot at the middle of its left edge; cells with `x < 0.3` are unknown (the
//! camera's blind zone); a 10 cm x 20 cm box with its near edge at [`box_near_x_m`] straddles the
//! centre line in both grids; the traversability grid also has a small texture obstacle ("sock") at
//! x in [1.5, 1.6), y in [0.2, 0.3). The traversability image is 848 x 480: rows below the middle
//! drivable, above geometric obstacle, with a texture obstacle block.

use super::layout::{
    CELL_FREE, CELL_OCCUPIED, CELL_UNKNOWN, CLASS_DRIVABLE, CLASS_GEOMETRIC_OBSTACLE,
    CLASS_TEXTURE_OBSTACLE,
};
use super::publisher::GridGeometry;

/// Grid geometry of the fake scene.
pub const GRID: GridGeometry = GridGeometry {
    width: 200,
    height: 200,
    resolution_m: 0.05,
    origin_x_m: 0.0,
    origin_y_m: -5.0,
    origin_yaw_rad: 0.0,
};

/// Traversability image size of the fake scene.
pub const IMAGE: (u32, u32) = (848, 480);
/// Probability map size of the fake scene.
pub const PROB: (u32, u32) = (256, 256);

/// Near edge of the box in frame `seq`: 0.5 m + 0.1 m * (seq mod 10).
pub fn box_near_x_m(seq: u64) -> f32 {
    0.5 + 0.1 * (seq % 10) as f32
}

fn col_of(x: f32) -> usize {
    (x / GRID.resolution_m).round() as usize
}

fn row_of(y: f32) -> usize {
    ((y - GRID.origin_y_m) / GRID.resolution_m).round() as usize
}

fn fill_rect(cells: &mut [i8], x0: f32, x1: f32, y0: f32, y1: f32, v: i8) {
    let w = GRID.width as usize;
    for row in row_of(y0)..row_of(y1) {
        for col in col_of(x0)..col_of(x1) {
            if let Some(c) = cells.get_mut(row * w + col) {
                *c = v;
            }
        }
    }
}

/// Fill a grid of [`GRID`] size for frame `seq`; `traversability` adds the texture obstacle.
pub fn fill_grid(cells: &mut [i8], seq: u64, traversability: bool) {
    let w = GRID.width as usize;
    for (i, c) in cells.iter_mut().enumerate() {
        let x = ((i % w) as f32 + 0.5) * GRID.resolution_m;
        *c = if x < 0.3 { CELL_UNKNOWN } else { CELL_FREE };
    }
    let bx = box_near_x_m(seq);
    fill_rect(cells, bx, bx + 0.1, -0.1, 0.1, CELL_OCCUPIED);
    if traversability {
        fill_rect(cells, 1.5, 1.6, 0.2, 0.3, CELL_OCCUPIED);
    }
}

/// Fill the class plane ([`IMAGE`]) and probability plane ([`PROB`]) for frame `seq`.
pub fn fill_image(classes: &mut [u8], prob: &mut [u8], seq: u64) {
    let (w, h) = (IMAGE.0 as usize, IMAGE.1 as usize);
    let block_x = (seq as usize * 8) % (w - 64);
    for (i, c) in classes.iter_mut().enumerate() {
        let (x, y) = (i % w, i / w);
        *c = if y < h / 2 {
            CLASS_GEOMETRIC_OBSTACLE
        } else if (block_x..block_x + 64).contains(&x) && (h * 3 / 4..h * 3 / 4 + 32).contains(&y) {
            CLASS_TEXTURE_OBSTACLE
        } else {
            CLASS_DRIVABLE
        };
    }
    for (i, p) in prob.iter_mut().enumerate() {
        *p = ((i / PROB.0 as usize) * 255 / (PROB.1 as usize - 1)) as u8;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_lands_where_documented() {
        let mut cells = vec![0i8; 200 * 200];
        fill_grid(&mut cells, 3, false);
        // seq 3: box x in [0.8, 0.9) -> columns 16, 17; y in [-0.1, 0.1) -> rows 98..101.
        assert_eq!(cells[98 * 200 + 16], CELL_OCCUPIED);
        assert_eq!(cells[101 * 200 + 17], CELL_OCCUPIED);
        assert_eq!(cells[98 * 200 + 18], CELL_FREE);
        assert_eq!(cells[97 * 200 + 16], CELL_FREE);
        assert_eq!(cells[100 * 200 + 5], CELL_UNKNOWN);
        assert_eq!(cells.iter().filter(|&&c| c == CELL_OCCUPIED).count(), 8);
    }
}
