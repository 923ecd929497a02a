//! The bird's-eye traversability grid: the fused classes of one frame projected onto the floor
//! plane, in the same levelled robot frame and cell layout as the obstacle grid
//! (`cloud::grid`: origin on the floor below the camera, x forward = the optical axis projected on
//! the floor, y left; `data[row * width + col]`, row along y), so a planner can overlay the two.
//!
//! Per sampled pixel (every `stride_px`-th, as the obstacle grid): drivable pixels observe free
//! floor; texture-obstacle pixels (on the floor plane, so projected where they lie) and geometric
//! obstacle pixels between `obstacle_min_height_m` and `robot_height_m` above the floor are hits.
//! A cell is occupied (100) with at least `min_hits` hits, else free (0) when floor was seen, else
//! unknown (-1): nav_msgs/OccupancyGrid values. One frame, no fusion over time. Without a plane
//! every cell is unknown. Buffers are sized in `new`; `project` allocates nothing.

use crate::cloud::deproject::RayTables;
use crate::cloud::grid::floor_axes;
use crate::cloud::{GridConfig, OccupancyGrid, Plane};
use crate::ingest::Intrinsics;
use crate::publish::layout::{
    CELL_FREE, CELL_OCCUPIED, CELL_UNKNOWN, CLASS_DRIVABLE, CLASS_GEOMETRIC_OBSTACLE,
    CLASS_TEXTURE_OBSTACLE,
};
use crate::publish::GridGeometry;

/// Projects class images onto the floor grid.
#[derive(Debug, Clone)]
pub struct BirdsEye {
    rays: RayTables,
    geometry: GridGeometry,
    stride: usize,
    min_hits: u16,
    min_height_m: f32,
    max_height_m: f32,
    hits: Vec<u16>,
    floor: Vec<u16>,
}

/// The obstacle grid's geometry as a published [`GridGeometry`].
pub fn grid_geometry(grid: &OccupancyGrid) -> GridGeometry {
    GridGeometry {
        width: grid.width,
        height: grid.height,
        resolution_m: grid.resolution_m,
        origin_x_m: grid.origin_m[0],
        origin_y_m: grid.origin_m[1],
        origin_yaw_rad: 0.0,
    }
}

impl BirdsEye {
    /// Buffers for camera `k` and the grid `cfg` (the obstacle grid's configuration).
    pub fn new(k: &Intrinsics, cfg: &GridConfig) -> Self {
        let geometry = grid_geometry(&OccupancyGrid::new(cfg));
        let n = geometry.width as usize * geometry.height as usize;
        Self {
            rays: RayTables::new(k),
            geometry,
            stride: cfg.stride_px.max(1) as usize,
            min_hits: cfg.min_hits.clamp(1, u16::MAX as u32) as u16,
            min_height_m: cfg.obstacle_min_height_m,
            max_height_m: cfg.robot_height_m,
            hits: vec![0; n],
            floor: vec![0; n],
        }
    }

    /// The grid geometry (equal to the obstacle grid's).
    pub fn geometry(&self) -> &GridGeometry {
        &self.geometry
    }

    /// Cells of the grid.
    pub fn cells(&self) -> usize {
        self.hits.len()
    }

    /// Project `classes` (camera pixels, `layout::CLASS_*`) with their `depth` (units of
    /// `scale_m`) onto the floor of `plane` (camera frame) into `out` (`cells()` values).
    pub fn project(
        &mut self,
        classes: &[u8],
        depth: &[u16],
        scale_m: f32,
        plane: Option<&Plane>,
        out: &mut [i8],
    ) {
        let Some(plane) = plane else {
            out.fill(CELL_UNKNOWN);
            return;
        };
        self.hits.fill(0);
        self.floor.fill(0);
        let (fwd, left, up) = floor_axes(plane);
        let w = self.rays.xn.len();
        let g = &self.geometry;
        let inv_res = 1.0 / g.resolution_m;
        let (ox, oy) = (g.origin_x_m, g.origin_y_m);
        let (gw, gh) = (g.width as i64, g.height as i64);
        let d = plane.d;
        for (v, &yn) in self.rays.yn.iter().enumerate().step_by(self.stride) {
            let (rf, rl, ru) = (fwd.y * yn + fwd.z, left.y * yn + left.z, up.y * yn + up.z);
            let drow = &depth[v * w..(v + 1) * w];
            let crow = &classes[v * w..(v + 1) * w];
            for ((&raw, &class), &xn) in drow
                .iter()
                .zip(crow)
                .zip(&self.rays.xn)
                .step_by(self.stride)
            {
                let occupied = match class {
                    CLASS_DRIVABLE => false,
                    CLASS_TEXTURE_OBSTACLE => true,
                    CLASS_GEOMETRIC_OBSTACLE => true,
                    _ => continue,
                };
                if raw == 0 {
                    continue;
                }
                let z = raw as f32 * scale_m;
                let c = ((z * (fwd.x * xn + rf) - ox) * inv_res).floor() as i64;
                let r = ((z * (left.x * xn + rl) - oy) * inv_res).floor() as i64;
                if c < 0 || r < 0 || c >= gw || r >= gh {
                    continue;
                }
                let cell = (r * gw + c) as usize;
                if !occupied {
                    self.floor[cell] = self.floor[cell].saturating_add(1);
                } else if class == CLASS_TEXTURE_OBSTACLE {
                    self.hits[cell] = self.hits[cell].saturating_add(1);
                } else {
                    let h = z * (up.x * xn + ru) + d;
                    if h >= self.min_height_m && h <= self.max_height_m {
                        self.hits[cell] = self.hits[cell].saturating_add(1);
                    }
                }
            }
        }
        for ((o, &h), &f) in out.iter_mut().zip(&self.hits).zip(&self.floor) {
            *o = if h >= self.min_hits {
                CELL_OCCUPIED
            } else if f > 0 {
                CELL_FREE
            } else {
                CELL_UNKNOWN
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    /// A level camera 0.5 m above the floor looking along the floor: a pixel below the horizon
    /// at depth z lies z ahead; its column gives the lateral offset.
    #[test]
    fn floor_pixels_land_where_they_lie() {
        let k = Intrinsics {
            width: 64,
            height: 48,
            fx: 40.0,
            fy: 40.0,
            cx: 32.0,
            cy: 24.0,
        };
        let cfg = GridConfig {
            stride_px: 1,
            min_hits: 1,
            ..GridConfig::default()
        };
        let mut be = BirdsEye::new(&k, &cfg);
        let plane = Plane {
            normal: Vec3::new(0.0, -1.0, 0.0),
            d: 0.5,
        };
        let n = (k.width * k.height) as usize;
        let mut classes = vec![0u8; n];
        let mut depth = vec![0u16; n];
        // Pixel (u=32, v=44): yn = 0.5, on the floor at z = 0.5 / 0.5 = 1 m ahead, x = 0.
        let (u, v) = (32usize, 44usize);
        classes[v * 64 + u] = CLASS_TEXTURE_OBSTACLE;
        depth[v * 64 + u] = 1000;
        // Pixel (u=12, v=44): xn = -0.5 -> 0.5 m to the left (y = +0.5).
        classes[v * 64 + 12] = CLASS_DRIVABLE;
        depth[v * 64 + 12] = 1000;
        let mut out = vec![0i8; be.cells()];
        be.project(&classes, &depth, 0.001, Some(&plane), &mut out);
        let grid = OccupancyGrid::new(&cfg);
        let at = |x: f32, y: f32| out[grid.cell_of(x, y).expect("inside")];
        assert_eq!(at(1.01, 0.01), CELL_OCCUPIED);
        assert_eq!(at(1.01, 0.51), CELL_FREE);
        assert_eq!(at(2.0, 0.0), CELL_UNKNOWN);
        be.project(&classes, &depth, 0.001, None, &mut out);
        assert!(out.iter().all(|&c| c == CELL_UNKNOWN));
    }
}
