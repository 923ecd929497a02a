//! Deprojection of a depth image to points in the levelled camera frame, at a pixel stride.
//!
//! Input: u16 depth (metres = value * scale), pinhole intrinsics, the rotation
//! `levelled_from_camera` (from the IMU's gravity direction). Output: structure-of-arrays points in
//! the levelled frame (x right, y along gravity = down, z forward), metres, only for pixels with a
//! measurement inside the fit range.

use glam::{Mat3, Vec3};

use crate::ingest::Intrinsics;

/// Points as structure of arrays (vectorises better than `Vec<Vec3>`).
#[derive(Debug, Clone, Default)]
pub struct Points {
    /// x coordinates, metres.
    pub x: Vec<f32>,
    /// y coordinates, metres.
    pub y: Vec<f32>,
    /// z coordinates, metres.
    pub z: Vec<f32>,
    /// Sampled image column of each point (`u / stride`), filled by [`deproject_levelled`] so
    /// that the voxel grid can reuse the voxel of the point one sampled row above; empty when
    /// the points do not come from an image.
    pub col: Vec<u16>,
}

impl Points {
    /// Empty, with room for `n` points.
    pub fn with_capacity(n: usize) -> Self {
        Self {
            x: Vec::with_capacity(n),
            y: Vec::with_capacity(n),
            z: Vec::with_capacity(n),
            col: Vec::with_capacity(n),
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// No points.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Remove every point, keeping the allocation.
    pub fn clear(&mut self) {
        self.x.clear();
        self.y.clear();
        self.z.clear();
        self.col.clear();
    }

    /// Append a point (callers size the capacity in `new`, so this does not allocate).
    #[inline]
    pub fn push(&mut self, p: Vec3) {
        self.x.push(p.x);
        self.y.push(p.y);
        self.z.push(p.z);
    }

    /// Point `i`.
    #[inline]
    pub fn get(&self, i: usize) -> Vec3 {
        Vec3::new(self.x[i], self.y[i], self.z[i])
    }
}

/// Per-column `(u - cx) / fx` and per-row `(v - cy) / fy` tables of one camera.
#[derive(Debug, Clone, Default)]
pub struct RayTables {
    /// `(u - cx) / fx` for every column u.
    pub xn: Vec<f32>,
    /// `(v - cy) / fy` for every row v.
    pub yn: Vec<f32>,
}

impl RayTables {
    /// Tables for `k` (allocates; call in `new`).
    pub fn new(k: &Intrinsics) -> Self {
        Self {
            xn: (0..k.width).map(|u| (u as f32 - k.cx) / k.fx).collect(),
            yn: (0..k.height).map(|v| (v as f32 - k.cy) / k.fy).collect(),
        }
    }
}

/// Range limits and sampling of [`deproject_levelled`].
#[derive(Debug, Clone, Copy)]
pub struct DeprojectParams {
    /// Take every `stride`-th pixel in x and y.
    pub stride: usize,
    /// Metres per depth unit.
    pub scale_m: f32,
    /// Keep points with `min_z_m <= z <= max_z_m` (camera z, metres).
    pub min_z_m: f32,
    /// See `min_z_m`.
    pub max_z_m: f32,
}

/// Deproject every `stride`-th pixel of `depth` (row-major, `rays.xn.len()` wide) with a valid
/// depth into `out`, rotated by `levelled_from_camera`. Returns the number of pixels with any
/// depth (before the range cut) among the sampled ones.
pub fn deproject_levelled(
    depth: &[u16],
    rays: &RayTables,
    params: DeprojectParams,
    levelled_from_camera: Mat3,
    out: &mut Points,
) -> usize {
    out.clear();
    let w = rays.xn.len();
    let stride = params.stride.max(1);
    let (c0, c1, c2) = (
        levelled_from_camera.x_axis,
        levelled_from_camera.y_axis,
        levelled_from_camera.z_axis,
    );
    // Integer bounds on the raw value avoid a float compare per pixel.
    let lo = (params.min_z_m / params.scale_m).ceil().max(1.0) as u32;
    let hi = (params.max_z_m / params.scale_m)
        .floor()
        .min(u16::MAX as f32) as u32;
    let mut any = 0usize;
    for (v, &yn) in rays.yn.iter().enumerate().step_by(stride) {
        let row = &depth[v * w..(v + 1) * w];
        let base = yn * c1 + c2;
        for u in (0..w).step_by(stride) {
            let raw = row[u] as u32;
            any += (raw != 0) as usize;
            if raw < lo || raw > hi {
                continue;
            }
            let z = raw as f32 * params.scale_m;
            let ray = rays.xn[u] * c0 + base;
            out.push(z * ray);
            out.col.push((u / stride).min(u16::MAX as usize) as u16);
        }
    }
    any
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn level_camera_deprojects_pinhole() {
        let k = Intrinsics {
            fx: 100.0,
            fy: 100.0,
            cx: 2.0,
            cy: 1.0,
            width: 4,
            height: 3,
        };
        let rays = RayTables::new(&k);
        let mut depth = vec![0u16; 12];
        depth[2 * 4 + 3] = 2000; // (u=3, v=2), 2 m
        let mut pts = Points::with_capacity(12);
        let p = DeprojectParams {
            stride: 1,
            scale_m: 0.001,
            min_z_m: 0.1,
            max_z_m: 5.0,
        };
        let n = deproject_levelled(&depth, &rays, p, Mat3::IDENTITY, &mut pts);
        assert_eq!((n, pts.len()), (1, 1));
        let q = pts.get(0);
        assert!((q - Vec3::new(0.02, 0.02, 2.0)).length() < 1e-6, "{q}");
    }
}
