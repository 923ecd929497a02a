//! The 2D obstacle grid in the robot's floor frame (nav_msgs/OccupancyGrid semantics: -1 unknown,
//! 0 free, 100 occupied), optionally fused over frames with log-odds.
//!
//! Frame: origin on the floor below the camera; x forward (the camera's optical axis projected onto
//! the floor plane), y left, z up along the plane normal. Built from the fitted plane, so it is
//! level even when the camera tilts and no IMU is present. Cell layout: see
//! [`super::config::GridConfig`]; `data[row * width + col]`, row along y, col along x.
//!
//! Input: depth, ray tables, labels, the plane in the camera frame. Per sampled pixel: obstacle
//! points with height in `[obstacle_min_height_m, robot_height_m]` are hits, ground points are
//! floor observations. The per-pixel geometry is the kernel [`CloudKernels::grid_codes_u16`]
//! (one counter index per pixel, a spare counter for pixels that count nowhere); the counting
//! stays scalar.

use glam::Vec3;

use super::config::GridConfig;
use super::deproject::RayTables;
use super::plane::Plane;
use crate::kernels::cloud::{CloudKernels, GridCodeParams};
use crate::kernels::KernelError;

/// Unknown cell.
pub const UNKNOWN: i8 = -1;
/// Free cell.
pub const FREE: i8 = 0;
/// Occupied cell.
pub const OCCUPIED: i8 = 100;

/// An occupancy grid with the buffers of its per-frame update.
#[derive(Debug, Clone)]
pub struct OccupancyGrid {
    /// Cells along x (forward).
    pub width: u32,
    /// Cells along y (left).
    pub height: u32,
    /// Cell side, metres.
    pub resolution_m: f32,
    /// Position of cell (0, 0)'s outer corner in the robot floor frame, metres (x, y).
    pub origin_m: [f32; 2],
    /// Cell values, row-major: -1 unknown, 0 free, 100 occupied.
    pub data: Vec<i8>,
    /// Per frame: floor observations per cell, then hits per cell, then one spare counter.
    counts: Vec<u16>,
    log_odds: Vec<f32>,
    seen: Vec<bool>,
    /// `update_grid` leaves `data` alone; the owner writes the cells where it wants them with
    /// [`OccupancyGrid::cells_into`] (the service: straight into shared memory).
    external_cells: bool,
}

impl OccupancyGrid {
    /// An all-unknown grid as configured.
    pub fn new(cfg: &GridConfig) -> Self {
        let (w, h) = (cfg.width_cells(), cfg.height_cells());
        let n = w as usize * h as usize;
        Self {
            width: w,
            height: h,
            resolution_m: cfg.resolution_m,
            origin_m: [
                -(w as f32) * cfg.resolution_m * 0.5,
                -(h as f32) * cfg.resolution_m * 0.5,
            ],
            data: vec![UNKNOWN; n],
            counts: vec![0; 2 * n + 1],
            log_odds: vec![0.0; n],
            seen: vec![false; n],
            external_cells: false,
        }
    }

    /// Forget every observation (all cells unknown).
    pub fn reset(&mut self) {
        if !self.external_cells {
            self.data.fill(UNKNOWN);
        }
        self.counts.fill(0);
        self.log_odds.fill(0.0);
        self.seen.fill(false);
    }

    /// With `on`, [`update_grid`] and [`reset`](Self::reset) stop writing [`data`](Self::data)
    /// (it keeps its last content); [`cells_into`](Self::cells_into) renders the cells instead,
    /// into a buffer the caller owns (the service's shared-memory loan: no copy of the map).
    pub fn set_external_cells(&mut self, on: bool) {
        self.external_cells = on;
    }

    /// The cells of the current state (what `update_grid` writes into `data`), into `dst`
    /// (`width * height` cells, same layout). Does not change the state.
    pub fn cells_into(&self, cfg: &GridConfig, dst: &mut [i8]) {
        let min_hits = cfg.min_hits.min(u16::MAX as u32) as u16;
        if cfg.fusion {
            for ((o, &l), &seen) in dst.iter_mut().zip(&self.log_odds).zip(&self.seen) {
                *o = fused_cell(seen, l, cfg);
            }
        } else {
            let n = self.data.len();
            let (floor, rest) = self.counts.split_at(n);
            for ((o, &h), &f) in dst.iter_mut().zip(&rest[..n]).zip(floor) {
                *o = frame_cell(h, f, min_hits);
            }
        }
    }
}

/// A cell from this frame's counts alone.
#[inline]
fn frame_cell(hits: u16, floor: u16, min_hits: u16) -> i8 {
    if hits >= min_hits {
        OCCUPIED
    } else if floor > 0 {
        FREE
    } else {
        UNKNOWN
    }
}

/// A cell from its fused log-odds.
#[inline]
fn fused_cell(seen: bool, l: f32, cfg: &GridConfig) -> i8 {
    if !seen {
        UNKNOWN
    } else if l > cfg.occupied_threshold {
        OCCUPIED
    } else if l < cfg.free_threshold {
        FREE
    } else {
        UNKNOWN
    }
}

impl OccupancyGrid {
    /// The cell holding floor-frame point (x forward, y left), if inside.
    #[inline]
    pub fn cell_of(&self, x: f32, y: f32) -> Option<usize> {
        let inv = 1.0 / self.resolution_m;
        let c = ((x - self.origin_m[0]) * inv).floor();
        let r = ((y - self.origin_m[1]) * inv).floor();
        if c >= 0.0 && r >= 0.0 && c < self.width as f32 && r < self.height as f32 {
            Some(r as usize * self.width as usize + c as usize)
        } else {
            None
        }
    }

    /// Value at floor-frame point (x forward, y left); `UNKNOWN` outside.
    pub fn value_at(&self, x: f32, y: f32) -> i8 {
        self.cell_of(x, y).map_or(UNKNOWN, |i| self.data[i])
    }

    /// Number of cells with each value: (unknown, free, occupied).
    pub fn census(&self) -> (usize, usize, usize) {
        let mut c = (0, 0, 0);
        for &v in &self.data {
            match v {
                FREE => c.1 += 1,
                OCCUPIED => c.2 += 1,
                _ => c.0 += 1,
            }
        }
        c
    }
}

/// The floor frame's axes in camera coordinates for `plane` (camera frame): forward, left, up.
pub fn floor_axes(plane: &Plane) -> (Vec3, Vec3, Vec3) {
    let up = plane.normal;
    let mut fwd = Vec3::Z - Vec3::Z.dot(up) * up;
    if fwd.length_squared() < 1e-6 {
        // Camera looking straight down: use its "up in the image" (-y) as forward.
        fwd = -Vec3::Y - (-Vec3::Y).dot(up) * up;
    }
    let fwd = fwd.normalize();
    let left = up.cross(fwd);
    (fwd, left, up)
}

/// Inputs of one grid update.
pub struct GridInput<'a> {
    /// Depth image, row-major.
    pub depth: &'a [u16],
    /// Metres per depth unit.
    pub scale_m: f32,
    /// Ray tables of the depth camera.
    pub rays: &'a RayTables,
    /// Labels from the classification.
    pub labels: &'a [u8],
    /// The floor plane in the camera frame.
    pub plane: &'a Plane,
}

/// Row buffers of [`update_grid`], sized for one camera width and grid stride.
#[derive(Debug, Clone)]
pub struct GridScratch {
    stride: usize,
    raw: Vec<u16>,
    labels: Vec<u8>,
    /// Per sampled column: forward, left and up terms `axis.x * xn`.
    tab: [Vec<f32>; 3],
    codes: Vec<u32>,
}

impl GridScratch {
    /// Buffers for images `width` pixels wide sampled every `stride` pixels (allocates).
    pub fn new(width: usize, stride: u32) -> Self {
        let stride = stride.max(1) as usize;
        let n = width.div_ceil(stride);
        Self {
            stride,
            raw: Vec::with_capacity(n),
            labels: Vec::with_capacity(n),
            tab: [
                Vec::with_capacity(n),
                Vec::with_capacity(n),
                Vec::with_capacity(n),
            ],
            codes: vec![0; n],
        }
    }
}

/// Update `grid` from one frame with the kernels `k`. With `cfg.fusion` off the grid holds this
/// frame alone. The pixel stride is the one `scratch` was made for (`cfg.stride_px` at `new`).
pub fn update_grid(
    k: &CloudKernels,
    grid: &mut OccupancyGrid,
    cfg: &GridConfig,
    input: &GridInput<'_>,
    scratch: &mut GridScratch,
) -> Result<(), KernelError> {
    let s = scratch;
    let n = grid.data.len();
    grid.counts.fill(0);
    let (fwd, left, up) = floor_axes(input.plane);
    let w = input.rays.xn.len();
    let stride = s.stride;
    for (t, axis) in s.tab.iter_mut().zip([fwd, left, up]) {
        t.clear();
        t.extend(input.rays.xn.iter().step_by(stride).map(|&xn| axis.x * xn));
    }
    let mut p = GridCodeParams {
        scale_m: input.scale_m,
        row: [0.0; 3],
        origin: grid.origin_m,
        inv_res: 1.0 / grid.resolution_m,
        d: input.plane.d,
        min_height_m: cfg.obstacle_min_height_m,
        max_height_m: cfg.robot_height_m,
        width: grid.width,
        height: grid.height,
        hit_offset: n as u32,
        trash: 2 * n as u32,
    };
    for (v, &yn) in input.rays.yn.iter().enumerate().step_by(stride) {
        p.row = [fwd.y * yn + fwd.z, left.y * yn + left.z, up.y * yn + up.z];
        s.raw.clear();
        s.raw
            .extend(input.depth[v * w..(v + 1) * w].iter().step_by(stride));
        s.labels.clear();
        s.labels
            .extend(input.labels[v * w..(v + 1) * w].iter().step_by(stride));
        let m = s.raw.len();
        let tab = [&s.tab[0][..], &s.tab[1][..], &s.tab[2][..]];
        k.grid_codes_u16(&s.raw, &s.labels, tab, p, &mut s.codes[..m])?;
        for &c in &s.codes[..m] {
            if let Some(cnt) = grid.counts.get_mut(c as usize) {
                *cnt = cnt.saturating_add(1);
            }
        }
    }
    let (floor, rest) = grid.counts.split_at(n);
    let hits = &rest[..n];
    let min_hits = cfg.min_hits.min(u16::MAX as u32) as u16;
    if !cfg.fusion {
        if !grid.external_cells {
            for ((o, &h), &f) in grid.data.iter_mut().zip(hits).zip(floor) {
                *o = frame_cell(h, f, min_hits);
            }
        }
        return Ok(());
    }
    for i in 0..grid.data.len() {
        let hit = hits[i] >= min_hits;
        let seen_floor = floor[i] > 0;
        if hit || seen_floor {
            let delta = if hit {
                cfg.log_odds_hit
            } else {
                cfg.log_odds_miss
            };
            grid.log_odds[i] = (grid.log_odds[i] + delta).clamp(cfg.log_odds_min, cfg.log_odds_max);
            grid.seen[i] = true;
        }
        if !grid.external_cells {
            grid.data[i] = fused_cell(grid.seen[i], grid.log_odds[i], cfg);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axes_are_right_handed_and_level() {
        let p = Plane {
            normal: Vec3::new(0.0, -0.9, -0.2).normalize(),
            d: 0.5,
        };
        let (f, l, u) = floor_axes(&p);
        assert!(f.dot(u).abs() < 1e-6 && l.dot(u).abs() < 1e-6);
        assert!((f.cross(l) - u).length() < 1e-5);
        assert!(f.z > 0.9); // forward is roughly the optical axis
        assert!(l.x < -0.9); // left is the camera's -x
    }

    #[test]
    fn external_cells_equal_the_grid_data() {
        // A level camera 0.5 m above the floor looking forward, a floor with a box on it.
        let (w, h) = (64usize, 48usize);
        let k = crate::ingest::Intrinsics {
            fx: 40.0,
            fy: 40.0,
            cx: 32.0,
            cy: 24.0,
            width: w as u32,
            height: h as u32,
        };
        let rays = RayTables::new(&k);
        let mut depth = vec![0u16; w * h];
        use crate::cloud::segment::Label;
        let mut labels = vec![Label::NoDepth as u8; w * h];
        for v in 14..h {
            for u in 0..w {
                let i = v * w + u;
                if v >= 30 {
                    // Floor: z = d / yn for a level camera.
                    let yn = (v as f32 + 0.5 - 24.0) / 40.0;
                    depth[i] = (500.0 / yn) as u16;
                    labels[i] = Label::Ground as u8;
                } else if (20..30).contains(&u) {
                    // A box face 2.5 m ahead, up to 0.5 m above the floor.
                    depth[i] = 2500;
                    labels[i] = Label::Obstacle as u8;
                }
            }
        }
        let plane = Plane {
            normal: Vec3::new(0.0, -1.0, 0.0),
            d: 0.5,
        };
        let input = GridInput {
            depth: &depth,
            scale_m: 0.001,
            rays: &rays,
            labels: &labels,
            plane: &plane,
        };
        for (isa, fusion) in crate::kernels::Isa::ALL
            .into_iter()
            .flat_map(|isa| [(isa, false), (isa, true)])
        {
            let Some(k) = crate::kernels::cloud::for_isa(isa) else {
                continue;
            };
            let cfg = GridConfig {
                fusion,
                stride_px: 1,
                ..GridConfig::default()
            };
            let mut inner = OccupancyGrid::new(&cfg);
            let mut outer = OccupancyGrid::new(&cfg);
            outer.set_external_cells(true);
            let mut cells = vec![0i8; outer.data.len()];
            let mut scratch = GridScratch::new(w, cfg.stride_px);
            for _ in 0..3 {
                update_grid(k, &mut inner, &cfg, &input, &mut scratch).expect("grid");
                update_grid(k, &mut outer, &cfg, &input, &mut scratch).expect("grid");
                outer.cells_into(&cfg, &mut cells);
                assert_eq!(cells, inner.data, "fusion {fusion}");
            }
            let (_, free, occupied) = inner.census();
            assert!(
                free > 0 && occupied > 0,
                "fusion {fusion}: {free} {occupied}"
            );
            assert!(outer.data.iter().all(|&c| c == UNKNOWN), "data left alone");
            inner.reset();
            outer.reset();
            outer.cells_into(&cfg, &mut cells);
            assert_eq!(cells, inner.data, "fusion {fusion}, after reset");
        }
    }

    #[test]
    fn robot_is_at_the_centre() {
        let g = OccupancyGrid::new(&GridConfig::default());
        assert_eq!((g.width, g.height), (200, 200));
        assert_eq!(g.cell_of(0.01, 0.01), Some(100 * 200 + 100));
        assert_eq!(g.cell_of(5.01, 0.0), None);
    }
}
