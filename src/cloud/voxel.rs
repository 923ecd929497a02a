//! Voxel-grid downsampling with integer voxel keys in a flat, preallocated open-addressing hash.
//!
//! Input: points in the levelled frame (metres). Output: one point per occupied voxel, the
//! centroid of the points in it, plus the voxel's integer coordinates for neighbour lookups.
//!
//! The hash puts the x index in the low part of the slot number (`slot = mix(iy, iz) + ix`), so the
//! voxels of one x-row sit in neighbouring slots: a neighbour search over `ix-1..=ix+1` touches one
//! or two cache lines. Table size is a power of two at least twice the point capacity (load <= 0.5
//! even when every point has its own voxel); it is cleared per frame only where it was written.

use glam::Vec3;

use super::deproject::Points;

const EMPTY: u64 = u64::MAX;
/// Coordinates are stored with this offset in 20-bit fields (+-524288 voxels per axis).
const OFFSET: i32 = 1 << 19;
const FIELD_MASK: u64 = (1 << 20) - 1;
const KEY_BITS: u32 = 60;
const KEY_MASK: u64 = (1 << KEY_BITS) - 1;

#[inline]
fn pack(ix: i32, iy: i32, iz: i32) -> u64 {
    let f = |v: i32| ((v.wrapping_add(OFFSET)) as u32 as u64) & FIELD_MASK;
    f(ix) | (f(iy) << 20) | (f(iz) << 40)
}

/// A voxel grid with room for a fixed number of points, reused frame after frame.
#[derive(Debug, Clone)]
pub struct VoxelGrid {
    inv_size: Vec3,
    mask: usize,
    /// Slot -> packed voxel key (`EMPTY` marks a free slot); the voxel index is in `slot_voxel`.
    slot_key: Vec<u64>,
    slot_voxel: Vec<u32>,
    voxel_slot: Vec<u32>,
    sum_x: Vec<f32>,
    sum_y: Vec<f32>,
    sum_z: Vec<f32>,
    count: Vec<u32>,
    /// Integer coordinates of each voxel.
    pub ix: Vec<i32>,
    /// See `ix`.
    pub iy: Vec<i32>,
    /// See `ix`.
    pub iz: Vec<i32>,
    /// Centroid of each voxel, metres, levelled frame.
    pub centroids: Points,
}

impl VoxelGrid {
    /// A grid for up to `max_points` points per frame with voxel `size` (x, y, z) metres.
    pub fn new(max_points: usize, size: Vec3) -> Self {
        let slots = (2 * max_points.max(512)).next_power_of_two();
        let n = max_points.max(1);
        Self {
            inv_size: Vec3::ONE / size,
            mask: slots - 1,
            slot_key: vec![EMPTY; slots],
            slot_voxel: vec![0; slots],
            voxel_slot: Vec::with_capacity(n),
            sum_x: Vec::with_capacity(n),
            sum_y: Vec::with_capacity(n),
            sum_z: Vec::with_capacity(n),
            count: Vec::with_capacity(n),
            ix: Vec::with_capacity(n),
            iy: Vec::with_capacity(n),
            iz: Vec::with_capacity(n),
            centroids: Points::with_capacity(n),
        }
    }

    #[inline]
    fn home(&self, ix: i32, iy: i32, iz: i32) -> usize {
        let h = (iy as u32 as u64)
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .wrapping_add((iz as u32 as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F));
        ((h >> 32) as usize).wrapping_add(ix as usize) & self.mask
    }

    /// Index of the voxel at integer coordinates, if occupied.
    #[inline]
    pub fn lookup(&self, ix: i32, iy: i32, iz: i32) -> Option<usize> {
        let key = pack(ix, iy, iz);
        let mut s = self.home(ix, iy, iz);
        loop {
            let k = self.slot_key[s];
            if k == key {
                return Some(self.slot_voxel[s] as usize);
            }
            if k == EMPTY {
                return None;
            }
            s = (s + 1) & self.mask;
        }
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
        for &s in &self.voxel_slot {
            self.slot_key[s as usize] = EMPTY;
        }
        self.voxel_slot.clear();
        self.sum_x.clear();
        self.sum_y.clear();
        self.sum_z.clear();
        self.count.clear();
        self.ix.clear();
        self.iy.clear();
        self.iz.clear();
        self.centroids.clear();
    }

    /// Bin `pts` (at most the `max_points` given to `new`; extra points are ignored) and compute
    /// the centroids.
    pub fn build(&mut self, pts: &Points) {
        self.clear();
        let cap = self.count.capacity();
        let n = pts.len().min(cap);
        let mut last_key = EMPTY;
        let mut last_voxel = 0usize;
        for i in 0..n {
            let (x, y, z) = (pts.x[i], pts.y[i], pts.z[i]);
            let ix = (x * self.inv_size.x).floor() as i32;
            let iy = (y * self.inv_size.y).floor() as i32;
            let iz = (z * self.inv_size.z).floor() as i32;
            let key = pack(ix, iy, iz);
            // Neighbouring pixels mostly fall into the same voxel: skip the hash for runs.
            if key != last_key {
                last_voxel = self.find_or_insert(key, ix, iy, iz);
                last_key = key;
            }
            self.sum_x[last_voxel] += x;
            self.sum_y[last_voxel] += y;
            self.sum_z[last_voxel] += z;
            self.count[last_voxel] += 1;
        }
        for v in 0..self.count.len() {
            let inv = 1.0 / self.count[v] as f32;
            self.centroids.push(Vec3::new(
                self.sum_x[v] * inv,
                self.sum_y[v] * inv,
                self.sum_z[v] * inv,
            ));
        }
    }

    #[inline]
    fn find_or_insert(&mut self, key: u64, ix: i32, iy: i32, iz: i32) -> usize {
        debug_assert!(key & !KEY_MASK == 0);
        let mut s = self.home(ix, iy, iz);
        loop {
            let k = self.slot_key[s];
            if k == key {
                return self.slot_voxel[s] as usize;
            }
            if k == EMPTY {
                let v = self.count.len();
                self.slot_key[s] = key;
                self.slot_voxel[s] = v as u32;
                self.voxel_slot.push(s as u32);
                self.sum_x.push(0.0);
                self.sum_y.push(0.0);
                self.sum_z.push(0.0);
                self.count.push(0);
                self.ix.push(ix);
                self.iy.push(iy);
                self.iz.push(iz);
                return v;
            }
            s = (s + 1) & self.mask;
        }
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
        let mut g = VoxelGrid::new(8, Vec3::new(0.03, 0.2, 0.03));
        g.build(&pts);
        assert_eq!(g.len(), 2);
        let v = g.lookup(0, 0, 33).expect("occupied");
        assert_eq!(g.points_in(v), 3);
        let c = g.centroids.get(v);
        assert!(
            (c - Vec3::new(0.0137, 0.0833, 1.012)).length() < 1e-3,
            "{c}"
        );
        assert!(g.lookup(5, 0, 33).is_none());
        // Rebuilding clears the old keys.
        pts.clear();
        pts.push(Vec3::new(1.0, 1.0, 1.0));
        g.build(&pts);
        assert_eq!(g.len(), 1);
        assert!(g.lookup(0, 0, 33).is_none());
    }
}
