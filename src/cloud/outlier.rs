//! Radius outlier removal on voxel centroids by a voxel-hash neighbour count.
//!
//! A voxel survives when at least `min_neighbors` other voxel centroids lie within `radius_m`. The
//! search visits the voxels within `ceil(radius / voxel size)` cells on each axis, so it is exact
//! for the radius. It removes isolated returns (reflections, flying pixels at depth edges) and
//! thins vertical structures further: a wall voxel has neighbours along the wall only, a floor
//! voxel all around.

use super::deproject::Points;
use super::voxel::VoxelGrid;

/// Neighbour-count parameters.
#[derive(Debug, Clone, Copy)]
pub struct OutlierParams {
    /// Neighbour radius, metres.
    pub radius_m: f32,
    /// Minimum neighbours to survive.
    pub min_neighbors: u32,
    /// Voxel size (x, y, z), metres.
    pub voxel_m: [f32; 3],
}

/// Write the centroids of the surviving voxels of `grid` into `out`.
pub fn remove_outliers(grid: &VoxelGrid, params: OutlierParams, out: &mut Points) {
    out.clear();
    let c = &grid.centroids;
    if params.min_neighbors == 0 {
        for v in 0..grid.len() {
            out.push(c.get(v));
        }
        return;
    }
    let reach = |s: f32| (params.radius_m / s).ceil().max(0.0) as i32;
    let (rx, ry, rz) = (
        reach(params.voxel_m[0]),
        reach(params.voxel_m[1]),
        reach(params.voxel_m[2]),
    );
    let r2 = params.radius_m * params.radius_m;
    let need = params.min_neighbors;
    for v in 0..grid.len() {
        let p = c.get(v);
        let (ix, iy, iz) = (grid.ix[v], grid.iy[v], grid.iz[v]);
        // Points in the same voxel as `p` do not count as neighbours: they are one centroid.
        let mut n = 0u32;
        'search: for dy in -ry..=ry {
            for dz in -rz..=rz {
                for dx in -rx..=rx {
                    if dx == 0 && dy == 0 && dz == 0 {
                        continue;
                    }
                    if let Some(w) = grid.lookup(ix + dx, iy + dy, iz + dz) {
                        if (c.get(w) - p).length_squared() <= r2 {
                            n += 1;
                            if n >= need {
                                break 'search;
                            }
                        }
                    }
                }
            }
        }
        if n >= need {
            out.push(p);
        }
    }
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
        let mut g = VoxelGrid::new(1000, size);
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
