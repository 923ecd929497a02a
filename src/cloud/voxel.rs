//! Voxel-grid downsampling with integer voxel keys, indexed by a dense, preallocated column table.
//!
//! Input: points in the levelled frame (metres). Output: one point per occupied voxel, the
//! centroid of the points in it, plus the voxel's integer coordinates and a way to visit the
//! voxels of a vertical column (for the neighbour search of the outlier filter).
//!
//! Index: the levelled frame's horizontal plane (x, z) is cut into voxel-sized columns over
//! `+-extent_m` (the farthest point the fit range allows); each column holds a singly linked list
//! of its voxels (one per 0.2 m layer that has points) sorted by descending layer, floor first, so
//! a search for layers `iy-1..=iy+1` stops as soon as it passes them. A lookup is one direct
//! array read plus a walk of that short list, with no hashing and no probing. This replaced an
//! open-addressing hash (Fibonacci hashing, 1 MiB table): measured on the synthetic rooms the hash
//! spent most of its time in cache misses, both here and in the outlier filter's 26-74 lookups per
//! voxel. The table (u32 per column, about 1 MiB at 3 cm and a 5 m fit range) is cleared per frame
//! only where it was written. Consecutive points that fall into the same voxel (neighbouring
//! pixels) skip the lookup altogether.

use glam::Vec3;

use super::deproject::{Points, VoxelKeys};

const NONE: u32 = u32::MAX;

/// `x.floor() as i32` without a libm call (baseline x86-64 has no SSE4.1 `roundss`).
#[inline(always)]
pub fn floor_i32(x: f32) -> i32 {
    let i = x as i32;
    i - (x < i as f32) as i32
}

/// The bit of layer `iy` in a column's layer mask: `iy + 16` clamped to `0..=31` (layers
/// outside share the end bits, so a mask test may pass spuriously but never fails wrongly).
#[inline(always)]
pub fn layer_bit(iy: i32) -> u32 {
    (iy + 16).clamp(0, 31) as u32
}

/// The layer-mask bits of layers `lo..=hi` (`lo <= hi`).
#[inline(always)]
pub fn layer_range_mask(lo: i32, hi: i32) -> u32 {
    let (a, b) = (layer_bit(lo), layer_bit(hi));
    (u32::MAX >> (31 - b)) & (u32::MAX << a)
}

/// A voxel grid with room for a fixed number of points, reused frame after frame.
#[derive(Debug, Clone)]
pub struct VoxelGrid {
    inv_size: Vec3,
    /// Columns along x and z; column (cx, cz) covers ix = cx - half, iz = cz - half.
    cols: i32,
    half: i32,
    /// Per column: (first voxel, layer mask). The mask has bit [`layer_bit`]`(iy)` set for each
    /// occupied layer (a pre-check that lets the outlier search skip columns without a voxel in
    /// the layers it wants); both in one 8-byte entry, so one cache line serves both reads.
    table: Vec<[u32; 2]>,
    next: Vec<u32>,
    voxel_col: Vec<u32>,
    sum_x: Vec<f32>,
    sum_y: Vec<f32>,
    sum_z: Vec<f32>,
    count: Vec<u32>,
    max_voxels: usize,
    /// Per sampled image column: the last voxel seen there (`iz`, `iy`, `ix`, index).
    row_cache: Vec<(i32, i32, i32, u32)>,
    /// Integer coordinates of each voxel.
    pub ix: Vec<i32>,
    /// See `ix`.
    pub iy: Vec<i32>,
    /// See `ix`.
    pub iz: Vec<i32>,
    /// Centroid of each voxel, metres, levelled frame.
    pub centroids: Points,
    /// Centroid, layer and column successor of each voxel packed together (the outlier search
    /// reads one 20-byte record per visited voxel instead of five arrays).
    pub nodes: Vec<VoxelNode>,
}

/// One voxel as the neighbour search reads it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VoxelNode {
    /// Centroid (x, y, z), metres, levelled frame (equals `centroids`).
    pub pos: [f32; 3],
    /// Layer (integer y coordinate).
    pub iy: i32,
    /// The next voxel of the same column (higher up), or `u32::MAX`.
    pub next: u32,
}

impl VoxelGrid {
    /// A grid for up to `max_points` points per frame with voxel `size` (x, y, z) metres, for
    /// points within `extent_m` of the origin horizontally (farther points are dropped), from
    /// images with up to `max_cols` sampled columns.
    pub fn new(max_points: usize, size: Vec3, extent_m: f32, max_cols: usize) -> Self {
        let n = max_points.max(1);
        let half = (extent_m / size.x.min(size.z)).ceil().clamp(1.0, 8192.0) as i32;
        let cols = 2 * half + 1;
        Self {
            inv_size: Vec3::ONE / size,
            cols,
            half,
            table: vec![[NONE, 0]; cols as usize * cols as usize],
            next: Vec::with_capacity(n),
            voxel_col: Vec::with_capacity(n),
            sum_x: Vec::with_capacity(n),
            sum_y: Vec::with_capacity(n),
            sum_z: Vec::with_capacity(n),
            count: Vec::with_capacity(n),
            max_voxels: n,
            row_cache: vec![(i32::MIN, 0, 0, 0); max_cols.max(1)],
            ix: Vec::with_capacity(n),
            iy: Vec::with_capacity(n),
            iz: Vec::with_capacity(n),
            centroids: Points::with_capacity(n),
            nodes: Vec::with_capacity(n),
        }
    }

    /// Index of column (ix, iz) in the column table, `None` outside it. Column (ix + dx, iz + dz)
    /// is at `index + dz * columns() + dx` when both are inside.
    #[inline]
    pub fn column(&self, ix: i32, iz: i32) -> Option<usize> {
        let (cx, cz) = (ix + self.half, iz + self.half);
        if cx < 0 || cz < 0 || cx >= self.cols || cz >= self.cols {
            return None;
        }
        Some((cz * self.cols + cx) as usize)
    }

    /// First voxel of column (ix, iz), or `u32::MAX`; continue with [`VoxelGrid::next_in_column`].
    /// A column's voxels come in descending `iy` (lowest layer, the floor, first).
    #[inline]
    pub fn column_head(&self, ix: i32, iz: i32) -> u32 {
        self.column(ix, iz).map_or(NONE, |c| self.table[c][0])
    }

    /// Columns per row of the column table (along x), and rows (along z).
    pub fn columns(&self) -> i32 {
        self.cols
    }

    /// The column table: per column (first voxel or `u32::MAX`, layer mask).
    pub fn table(&self) -> &[[u32; 2]] {
        &self.table
    }

    /// Occupied layers of column (ix, iz) as [`layer_bit`] bits; 0 outside the table.
    #[inline]
    pub fn column_layers(&self, ix: i32, iz: i32) -> u32 {
        self.column(ix, iz).map_or(0, |c| self.table[c][1])
    }

    /// The voxel after `v` in its column, or `u32::MAX`.
    #[inline]
    pub fn next_in_column(&self, v: u32) -> u32 {
        self.next[v as usize]
    }

    /// Index of the voxel at integer coordinates, if occupied.
    #[inline]
    pub fn lookup(&self, ix: i32, iy: i32, iz: i32) -> Option<usize> {
        let mut v = self.column_head(ix, iz);
        while v != NONE {
            let vy = self.iy[v as usize];
            if vy <= iy {
                return (vy == iy).then_some(v as usize);
            }
            v = self.next[v as usize];
        }
        None
    }

    /// Number of occupied voxels after [`VoxelGrid::build`].
    pub fn len(&self) -> usize {
        self.count.len()
    }

    /// No voxel occupied.
    pub fn is_empty(&self) -> bool {
        self.count.is_empty()
    }

    fn clear(&mut self) {
        for &c in &self.voxel_col {
            self.table[c as usize] = [NONE, 0];
        }
        self.next.clear();
        self.voxel_col.clear();
        self.sum_x.clear();
        self.sum_y.clear();
        self.sum_z.clear();
        self.count.clear();
        self.ix.clear();
        self.iy.clear();
        self.iz.clear();
        self.centroids.clear();
        self.nodes.clear();
    }

    /// `1 / voxel size` per axis (the factors of the voxel keys, see [`VoxelGrid::build_keyed`]).
    pub fn inv_size(&self) -> Vec3 {
        self.inv_size
    }

    /// Bin `pts` and compute the centroids. Points outside the column table, or beyond the
    /// voxel capacity, are dropped.
    pub fn build(&mut self, pts: &Points) {
        let inv = self.inv_size;
        self.build_with(pts, pts.len(), |_, x, y, z| {
            (
                floor_i32(x * inv.x),
                floor_i32(y * inv.y),
                floor_i32(z * inv.z),
            )
        });
    }

    /// [`VoxelGrid::build`] with the voxel keys already computed (by
    /// [`super::deproject::deproject_keyed`] with this grid's [`VoxelGrid::inv_size`]); the
    /// same voxels for every point within the column table. `keys` must have one entry per
    /// point: points without one are dropped.
    pub fn build_keyed(&mut self, pts: &Points, keys: &VoxelKeys) {
        let n = keys.len().min(pts.len());
        let (kx, ky, kz) = (&keys.ix[..n], &keys.iy[..n], &keys.iz[..n]);
        self.build_with(pts, n, |i, _, _, _| (kx[i], ky[i], kz[i]));
    }

    #[inline(always)]
    fn build_with<F>(&mut self, pts: &Points, n: usize, key: F)
    where
        F: Fn(usize, f32, f32, f32) -> (i32, i32, i32),
    {
        self.clear();
        self.row_cache.fill((i32::MIN, 0, 0, 0));
        let use_cache = pts.col.len() == pts.len();
        let mut last = (i32::MIN, 0, 0);
        let mut last_voxel = 0usize;
        let (xs, ys, zs) = (&pts.x[..n], &pts.y[..n], &pts.z[..n]);
        for (i, ((&x, &y), &z)) in xs.iter().zip(ys).zip(zs).enumerate() {
            let (ix, iy, iz) = key(i, x, y, z);
            // Neighbouring pixels mostly fall into the same voxel as the previous point or as the
            // point one sampled row above: skip the lookup for those.
            if (ix, iy, iz) != last {
                let slot = if use_cache {
                    (pts.col[i] as usize).min(self.row_cache.len() - 1)
                } else {
                    0
                };
                let c = self.row_cache[slot];
                if use_cache && (c.0, c.1, c.2) == (iz, iy, ix) {
                    last_voxel = c.3 as usize;
                } else {
                    match self.find_or_insert(ix, iy, iz) {
                        Some(v) => last_voxel = v,
                        None => continue,
                    }
                }
                last = (ix, iy, iz);
            }
            if use_cache {
                let slot = (pts.col[i] as usize).min(self.row_cache.len() - 1);
                self.row_cache[slot] = (iz, iy, ix, last_voxel as u32);
            }
            self.sum_x[last_voxel] += x;
            self.sum_y[last_voxel] += y;
            self.sum_z[last_voxel] += z;
            self.count[last_voxel] += 1;
        }
        for v in 0..self.count.len() {
            let inv = 1.0 / self.count[v] as f32;
            let c = Vec3::new(
                self.sum_x[v] * inv,
                self.sum_y[v] * inv,
                self.sum_z[v] * inv,
            );
            self.centroids.push(c);
            self.nodes.push(VoxelNode {
                pos: c.to_array(),
                iy: self.iy[v],
                next: self.next[v],
            });
        }
    }

    #[inline]
    fn find_or_insert(&mut self, ix: i32, iy: i32, iz: i32) -> Option<usize> {
        let col = self.column(ix, iz)?;
        // Columns are kept sorted by descending iy (the floor, largest y, first).
        let mut prev = NONE;
        let mut v = self.table[col][0];
        while v != NONE {
            let vy = self.iy[v as usize];
            if vy == iy {
                return Some(v as usize);
            }
            if vy < iy {
                break;
            }
            prev = v;
            v = self.next[v as usize];
        }
        let n = self.count.len();
        if n >= self.max_voxels {
            return None;
        }
        self.next.push(v);
        if prev == NONE {
            self.table[col][0] = n as u32;
        } else {
            self.next[prev as usize] = n as u32;
        }
        self.voxel_col.push(col as u32);
        self.table[col][1] |= 1 << layer_bit(iy);
        self.sum_x.push(0.0);
        self.sum_y.push(0.0);
        self.sum_z.push(0.0);
        self.count.push(0);
        self.ix.push(ix);
        self.iy.push(iy);
        self.iz.push(iz);
        Some(n)
    }

    /// Points that fell into voxel `v`.
    pub fn points_in(&self, v: usize) -> u32 {
        self.count[v]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centroids_and_lookup() {
        let mut pts = Points::with_capacity(8);
        pts.push(Vec3::new(0.01, 0.05, 1.01));
        pts.push(Vec3::new(0.02, 0.15, 1.015));
        pts.push(Vec3::new(-0.01, 0.05, 1.01));
        pts.push(Vec3::new(0.011, 0.05, 1.011));
        pts.push(Vec3::new(0.011, 0.25, 1.011)); // same column, next layer
        pts.push(Vec3::new(99.0, 0.0, 0.0)); // beyond the extent: dropped
        let mut g = VoxelGrid::new(8, Vec3::new(0.03, 0.2, 0.03), 5.0, 1);
        g.build(&pts);
        assert_eq!(g.len(), 3);
        let v = g.lookup(0, 0, 33).expect("occupied");
        assert_eq!(g.points_in(v), 3);
        let c = g.centroids.get(v);
        assert!(
            (c - Vec3::new(0.0137, 0.0833, 1.012)).length() < 1e-3,
            "{c}"
        );
        assert!(g.lookup(0, 1, 33).is_some());
        assert!(g.lookup(5, 0, 33).is_none());
        // Rebuilding clears the old voxels.
        pts.clear();
        pts.push(Vec3::new(1.0, 1.0, 1.0));
        g.build(&pts);
        assert_eq!(g.len(), 1);
        assert!(g.lookup(0, 0, 33).is_none());
    }

    #[test]
    fn layer_masks_cover_their_layers() {
        for lo in -40..40 {
            for hi in lo..lo + 4 {
                let m = layer_range_mask(lo, hi);
                for iy in lo..=hi {
                    assert_ne!(m & (1 << layer_bit(iy)), 0, "{lo} {hi} {iy}");
                }
            }
        }
        assert_eq!(layer_range_mask(-1, 1), 0b111 << 15);
    }

    #[test]
    fn fast_floor_matches_floor() {
        for x in [-2.5f32, -1.0, -0.3, 0.0, 0.3, 1.0, 2.9999, 1e6, -1e6] {
            assert_eq!(floor_i32(x), x.floor() as i32, "{x}");
        }
    }
}
