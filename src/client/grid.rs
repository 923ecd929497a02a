//! Geometry queries on a bird's-eye grid for planners: cell centres in the levelled robot frame,
//! the nearest occupied cell ahead, and whether a straight corridor ahead is free.
//!
//! Frame (see `GridHeader`): levelled robot frame, x forward, y left, metres. Cell `(col, row)` has
//! its centre at `origin + R(yaw) * ((col + 0.5) * res, (row + 0.5) * res)`. Queries use cell
//! centres: a cell belongs to a region when its centre does.

use crate::publish::layout::{CELL_FREE, CELL_UNKNOWN};
use crate::publish::payload::GridHeader;

/// A grid borrowed together with its geometry.
#[derive(Debug, Clone, Copy)]
pub struct GridMap<'a> {
    header: &'a GridHeader,
    cells: &'a [i8],
}

/// What a corridor query found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corridor {
    /// Cells whose centre lies in the corridor.
    pub cells: usize,
    /// Of those, occupied (any value other than free or unknown counts as occupied).
    pub occupied: usize,
    /// Of those, unknown.
    pub unknown: usize,
    /// Forward distance (x) of the nearest occupied cell centre in the corridor, metres.
    pub blocked_at_m: Option<f32>,
}

impl Corridor {
    /// Fraction of corridor cells that are unknown (1 when the corridor lies outside the grid).
    pub fn unknown_fraction(&self) -> f32 {
        if self.cells == 0 {
            1.0
        } else {
            self.unknown as f32 / self.cells as f32
        }
    }

    /// Free: nothing occupied and at least `min_observed` of the cells observed.
    pub fn is_free(&self, min_observed: f32) -> bool {
        self.occupied == 0 && 1.0 - self.unknown_fraction() >= min_observed
    }
}

fn occupied(v: i8) -> bool {
    v != CELL_FREE && v != CELL_UNKNOWN
}

impl<'a> GridMap<'a> {
    /// Pair a header with its cells (`cells.len()` should be `width * height`; extra or missing
    /// cells are ignored).
    pub fn new(header: &'a GridHeader, cells: &'a [i8]) -> Self {
        Self { header, cells }
    }

    /// Centre of cell `(col, row)` in the levelled robot frame, metres.
    pub fn cell_center(&self, col: u32, row: u32) -> (f32, f32) {
        let h = self.header;
        let gx = (col as f32 + 0.5) * h.resolution_m;
        let gy = (row as f32 + 0.5) * h.resolution_m;
        let (s, c) = h.origin_yaw_rad.sin_cos();
        (
            h.origin_x_m + c * gx - s * gy,
            h.origin_y_m + s * gx + c * gy,
        )
    }

    /// The cell containing robot-frame point `(x, y)`, if inside the grid.
    pub fn cell_at(&self, x: f32, y: f32) -> Option<(u32, u32)> {
        let h = self.header;
        let (dx, dy) = (x - h.origin_x_m, y - h.origin_y_m);
        let (s, c) = h.origin_yaw_rad.sin_cos();
        let gx = (c * dx + s * dy) / h.resolution_m;
        let gy = (-s * dx + c * dy) / h.resolution_m;
        if !(gx >= 0.0 && gy >= 0.0) {
            return None;
        }
        let (col, row) = (gx as u32, gy as u32);
        (col < h.width && row < h.height).then_some((col, row))
    }

    /// Value of cell `(col, row)` (`CELL_UNKNOWN` outside).
    pub fn value(&self, col: u32, row: u32) -> i8 {
        if col >= self.header.width || row >= self.header.height {
            return CELL_UNKNOWN;
        }
        let i = row as usize * self.header.width as usize + col as usize;
        self.cells.get(i).copied().unwrap_or(CELL_UNKNOWN)
    }

    fn for_each_cell(&self, mut f: impl FnMut(f32, f32, i8)) {
        let w = self.header.width as usize;
        for (i, &v) in self
            .cells
            .iter()
            .enumerate()
            .take(w * self.header.height as usize)
        {
            let (x, y) = self.cell_center((i % w) as u32, (i / w) as u32);
            f(x, y, v);
        }
    }

    /// Euclidean distance from the robot origin to the nearest occupied cell centre ahead
    /// (`x > 0`), metres.
    pub fn nearest_occupied_ahead(&self) -> Option<f32> {
        let mut best: Option<f32> = None;
        self.for_each_cell(|x, y, v| {
            if x > 0.0 && occupied(v) {
                let d = (x * x + y * y).sqrt();
                best = Some(best.map_or(d, |b| b.min(d)));
            }
        });
        best
    }

    /// Cells of the corridor `0 <= x <= length_m`, `|y| <= width_m / 2` straight ahead.
    pub fn corridor(&self, length_m: f32, width_m: f32) -> Corridor {
        let half = width_m * 0.5;
        let mut out = Corridor {
            cells: 0,
            occupied: 0,
            unknown: 0,
            blocked_at_m: None,
        };
        self.for_each_cell(|x, y, v| {
            if (0.0..=length_m).contains(&x) && y.abs() <= half {
                out.cells += 1;
                if v == CELL_UNKNOWN {
                    out.unknown += 1;
                } else if occupied(v) {
                    out.occupied += 1;
                    out.blocked_at_m = Some(out.blocked_at_m.map_or(x, |b: f32| b.min(x)));
                }
            }
        });
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::publish::layout::CELL_OCCUPIED;

    fn header(w: u32, h: u32, res: f32, ox: f32, oy: f32, yaw: f32) -> GridHeader {
        GridHeader {
            width: w,
            height: h,
            resolution_m: res,
            origin_x_m: ox,
            origin_y_m: oy,
            origin_yaw_rad: yaw,
            ..GridHeader::default()
        }
    }

    #[test]
    fn centre_and_lookup_are_inverse() {
        let h = header(40, 30, 0.05, -0.5, -0.75, 0.3);
        let cells = vec![CELL_FREE; 40 * 30];
        let g = GridMap::new(&h, &cells);
        for (c, r) in [(0, 0), (39, 29), (17, 4)] {
            let (x, y) = g.cell_center(c, r);
            assert_eq!(g.cell_at(x, y), Some((c, r)));
        }
        assert_eq!(g.cell_at(-10.0, 0.0), None);
    }

    #[test]
    fn obstacle_in_corridor_blocks_and_sets_distance() {
        // 10 m x 10 m at 5 cm, robot at the middle of the left edge.
        let h = header(200, 200, 0.05, 0.0, -5.0, 0.0);
        let mut cells = vec![CELL_FREE; 200 * 200];
        // Box covering x in [0.80, 0.90), y in [-0.10, 0.10).
        for row in 98..102 {
            for col in 16..18 {
                cells[row * 200 + col] = CELL_OCCUPIED;
            }
        }
        let g = GridMap::new(&h, &cells);
        let d = g.nearest_occupied_ahead().expect("obstacle");
        let want = (0.825f32 * 0.825 + 0.025 * 0.025).sqrt();
        assert!((d - want).abs() < 1e-4, "{d} vs {want}");
        let c = g.corridor(1.0, 0.6);
        assert_eq!(c.occupied, 8);
        assert!(!c.is_free(0.5));
        assert!((c.blocked_at_m.expect("blocked") - 0.825).abs() < 1e-4);
        // Shorter corridor ends before the box.
        assert!(g.corridor(0.75, 0.6).is_free(0.5));
    }

    #[test]
    fn obstacle_beside_corridor_does_not_block() {
        let h = header(200, 200, 0.05, 0.0, -5.0, 0.0);
        let mut cells = vec![CELL_FREE; 200 * 200];
        // y in [0.35, 0.40): outside |y| <= 0.30.
        cells[107 * 200 + 10] = CELL_OCCUPIED;
        let g = GridMap::new(&h, &cells);
        assert!(g.corridor(1.0, 0.6).is_free(0.5));
        assert!(g.nearest_occupied_ahead().is_some());
    }

    #[test]
    fn unknown_corridor_is_not_free() {
        let h = header(200, 200, 0.05, 0.0, -5.0, 0.0);
        let cells = vec![CELL_UNKNOWN; 200 * 200];
        let g = GridMap::new(&h, &cells);
        let c = g.corridor(1.0, 0.6);
        assert_eq!(c.occupied, 0);
        assert!(!c.is_free(0.5));
        assert_eq!(c.cells, 20 * 12);
    }
}
