//! Radius outlier removal on voxel centroids by a voxel-hash neighbour count.
//!
//! A voxel survives when at least `min_neighbors` other voxel centroids lie within `radius_m`. The
//! search visits every voxel cell that can hold a point within the radius (nearest cells first,
//! stopping at `min_neighbors`), so it is exact for the radius. It removes isolated returns (reflections, flying pixels at depth edges) and
//! thins vertical structures further: a wall voxel has neighbours along the wall only, a floor
//! voxel all around.

use super::deproject::Points;
use super::voxel::{layer_range_mask, VoxelGrid};

/// Neighbour-count parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OutlierParams {
    /// Neighbour radius, metres.
    pub radius_m: f32,
    /// Minimum neighbours to survive.
    pub min_neighbors: u32,
    /// Voxel size (x, y, z), metres.
    pub voxel_m: [f32; 3],
}

/// The radius outlier filter with its neighbour column offsets (sorted nearest first, so a dense
/// floor voxel reaches `min_neighbors` after a couple of columns and stops).
#[derive(Debug, Clone)]
pub struct OutlierFilter {
    params: OutlierParams,
    /// Horizontal (dx, dz) column offsets, the own column first.
    offsets: Vec<[i32; 2]>,
    /// Layers within reach vertically.
    reach_y: i32,
    /// Per voxel: a neighbour already found it (the relation is symmetric), one frame's worth.
    found: Vec<bool>,
}

impl OutlierFilter {
    /// Precompute the column offsets within reach of the radius; room for `max_voxels` voxels
    /// per frame without allocating (more are still handled, allocating once).
    pub fn with_capacity(params: OutlierParams, max_voxels: usize) -> Self {
        let mut f = Self::new(params);
        f.found.reserve(max_voxels);
        f
    }

    /// Precompute the column offsets within reach of the radius.
    pub fn new(params: OutlierParams) -> Self {
        let reach = |s: f32| (params.radius_m / s).ceil().clamp(0.0, 8.0) as i32;
        let (rx, rz) = (reach(params.voxel_m[0]), reach(params.voxel_m[2]));
        let v = params.voxel_m;
        // Squared distance from a cell to the nearest point of a cell at this offset.
        let gap = |o: &[i32; 2]| {
            let d = |a: i32, s: f32| ((a.abs() - 1).max(0) as f32 * s).powi(2);
            d(o[0], v[0]) + d(o[1], v[2])
        };
        let mut offsets = Vec::new();
        for dz in -rz..=rz {
            for dx in -rx..=rx {
                offsets.push([dx, dz]);
            }
        }
        let r2 = params.radius_m * params.radius_m;
        offsets.retain(|o| gap(o) <= r2);
        offsets.sort_by(|a, b| {
            gap(a)
                .total_cmp(&gap(b))
                .then((a[0].abs() + a[1].abs()).cmp(&(b[0].abs() + b[1].abs())))
        });
        Self {
            params,
            offsets,
            reach_y: reach(params.voxel_m[1]),
            found: Vec::new(),
        }
    }

    /// Write the centroids of the surviving voxels of `grid` into `out`.
    pub fn run(&mut self, grid: &VoxelGrid, out: &mut Points) {
        self.run_below(grid, f32::NEG_INFINITY, out);
    }

    /// Like [`OutlierFilter::run`] for the voxels whose centroid has levelled `y >= min_y` only
    /// (at or below a height cut; y points down); the others are neither tested nor written.
    ///
    /// Two shortcuts, both exact: a column is walked only when its layer mask
    /// ([`VoxelGrid::column_layers`]) has a voxel within vertical reach; and a voxel that an
    /// earlier voxel found as its neighbour is known to have one (the relation is symmetric:
    /// same radius, mirrored offsets, same squared distance), so with `min_neighbors == 1` it
    /// survives without a search.
    pub fn run_below(&mut self, grid: &VoxelGrid, min_y: f32, out: &mut Points) {
        out.clear();
        let c = &grid.centroids;
        let need = self.params.min_neighbors;
        if need == 0 {
            for v in 0..grid.len() {
                if c.y[v] >= min_y {
                    out.push(c.get(v));
                }
            }
            return;
        }
        let mark = need == 1;
        self.found.clear();
        if mark {
            self.found.resize(grid.len(), false);
        }
        let r2 = self.params.radius_m * self.params.radius_m;
        let reach = self.reach_y;
        for v in 0..grid.len() {
            if c.y[v] < min_y {
                continue;
            }
            let p = c.get(v);
            if mark && self.found[v] {
                out.push(p);
                continue;
            }
            let (ix, iy, iz) = (grid.ix[v], grid.iy[v], grid.iz[v]);
            let want = layer_range_mask(iy - reach, iy + reach);
            // Points in the same voxel as `p` do not count: they are one centroid.
            let mut n = 0u32;
            'cols: for o in &self.offsets {
                let (cx, cz) = (ix + o[0], iz + o[1]);
                if grid.column_layers(cx, cz) & want == 0 {
                    continue;
                }
                let mut w = grid.column_head(cx, cz);
                while w != u32::MAX {
                    let wi = w as usize;
                    let dy = grid.iy[wi] - iy;
                    if dy < -reach {
                        break; // sorted by descending layer: the rest is higher up
                    }
                    if wi != v && dy <= reach && (c.get(wi) - p).length_squared() <= r2 {
                        n += 1;
                        if mark {
                            self.found[wi] = true;
                        }
                        if n >= need {
                            break 'cols;
                        }
                    }
                    w = grid.next_in_column(w);
                }
            }
            if n >= need {
                out.push(p);
            }
        }
    }
}

/// One-shot form of [`OutlierFilter::run`] (allocates the offsets; tests and tools).
pub fn remove_outliers(grid: &VoxelGrid, params: OutlierParams, out: &mut Points) {
    OutlierFilter::new(params).run(grid, out);
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    #[test]
    fn isolated_voxel_removed_floor_kept() {
        let size = Vec3::new(0.03, 0.2, 0.03);
        let mut pts = Points::with_capacity(1000);
        for i in 0..10 {
            for j in 0..10 {
                pts.push(Vec3::new(
                    i as f32 * 0.03 + 0.015,
                    1.0,
                    1.0 + j as f32 * 0.03 + 0.015,
                ));
            }
        }
        pts.push(Vec3::new(2.0, 0.0, 3.0)); // a lone reflection
        let mut g = VoxelGrid::new(1000, size, 5.0, 1);
        g.build(&pts);
        let mut out = Points::with_capacity(1000);
        let params = OutlierParams {
            radius_m: 0.05,
            min_neighbors: 3,
            voxel_m: [0.03, 0.2, 0.03],
        };
        remove_outliers(&g, params, &mut out);
        assert_eq!(out.len(), 100);
        assert!(out.y.iter().all(|&y| (y - 1.0).abs() < 1e-6));
    }
}
