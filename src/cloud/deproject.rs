//! Deprojection of a depth image to points in the levelled camera frame, at a pixel stride.
//!
//! Input: u16 depth (metres = value * scale), pinhole intrinsics, the rotation
//! `levelled_from_camera` (from the IMU's gravity direction). Output: structure-of-arrays points in
//! the levelled frame (x right, y along gravity = down, z forward), metres, only for pixels with a
//! measurement inside the fit range. [`deproject_keyed`] also gives each point its integer voxel
//! coordinates (the row loop is the kernel [`CloudKernels::deproject_keys_u16`]), so the voxel
//! grid does no float-to-int conversion of its own.

use glam::{Mat3, Vec3};

use crate::ingest::Intrinsics;
use crate::kernels::cloud::{CloudKernels, DeprojectRowOut, DeprojectRowParams};
use crate::kernels::KernelError;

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

/// Integer voxel coordinates of points (`floor(coordinate / voxel size)` per axis), one entry per
/// point of the [`Points`] they were made with.
#[derive(Debug, Clone, Default)]
pub struct VoxelKeys {
    /// Along x.
    pub ix: Vec<i32>,
    /// Along y.
    pub iy: Vec<i32>,
    /// Along z.
    pub iz: Vec<i32>,
}

impl VoxelKeys {
    /// Empty, with room for `n` points.
    pub fn with_capacity(n: usize) -> Self {
        Self {
            ix: Vec::with_capacity(n),
            iy: Vec::with_capacity(n),
            iz: Vec::with_capacity(n),
        }
    }

    /// Number of keys.
    pub fn len(&self) -> usize {
        self.ix.len()
    }

    /// No keys.
    pub fn is_empty(&self) -> bool {
        self.ix.is_empty()
    }

    fn clear(&mut self) {
        self.ix.clear();
        self.iy.clear();
        self.iz.clear();
    }
}

/// Row buffers of [`deproject_keyed`], sized for one camera and stride.
#[derive(Debug, Clone)]
pub struct DeprojectScratch {
    stride: usize,
    /// `xn` of the sampled columns.
    xn: Vec<f32>,
    raw: Vec<u16>,
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
    ix: Vec<i32>,
    iy: Vec<i32>,
    iz: Vec<i32>,
    col: Vec<u32>,
}

impl DeprojectScratch {
    /// Buffers for the camera of `rays` sampled every `stride` pixels (allocates; call in `new`).
    pub fn new(rays: &RayTables, stride: usize) -> Self {
        let stride = stride.max(1);
        let xn: Vec<f32> = rays.xn.iter().step_by(stride).copied().collect();
        // The kernel stores 8 lanes at a time: 8 spare entries let it run to the row's end.
        let n = xn.len() + 8;
        Self {
            stride,
            raw: Vec::with_capacity(xn.len()),
            xn,
            x: vec![0.0; n],
            y: vec![0.0; n],
            z: vec![0.0; n],
            ix: vec![0; n],
            iy: vec![0; n],
            iz: vec![0; n],
            col: vec![0; n],
        }
    }
}

/// [`deproject_levelled`] with the kernels `k`, also writing each point's voxel keys
/// (`floor(p * inv_voxel)` per axis) into `keys`. Same points, in the same order. The stride is
/// the one `scratch` was made for (`params.stride` is not used). Returns the number of sampled
/// pixels with any depth.
#[allow(clippy::too_many_arguments)]
pub fn deproject_keyed(
    k: &CloudKernels,
    depth: &[u16],
    rays: &RayTables,
    params: DeprojectParams,
    levelled_from_camera: Mat3,
    inv_voxel: Vec3,
    scratch: &mut DeprojectScratch,
    out: &mut Points,
    keys: &mut VoxelKeys,
) -> Result<usize, KernelError> {
    out.clear();
    keys.clear();
    let w = rays.xn.len();
    let s = scratch;
    let (c0, c1, c2) = (
        levelled_from_camera.x_axis,
        levelled_from_camera.y_axis,
        levelled_from_camera.z_axis,
    );
    let lo = (params.min_z_m / params.scale_m).ceil().max(1.0) as u32;
    let hi = (params.max_z_m / params.scale_m)
        .floor()
        .min(u16::MAX as f32) as u32;
    let mut any = 0usize;
    for (v, &yn) in rays.yn.iter().enumerate().step_by(s.stride) {
        let row = &depth[v * w..(v + 1) * w];
        s.raw.clear();
        s.raw.extend(row.iter().step_by(s.stride));
        any += s.raw.iter().filter(|&&r| r != 0).count();
        let base = yn * c1 + c2;
        let p = DeprojectRowParams {
            scale_m: params.scale_m,
            lo,
            hi,
            c0: c0.to_array(),
            base: base.to_array(),
            inv_voxel: inv_voxel.to_array(),
        };
        let mut o = DeprojectRowOut {
            x: &mut s.x,
            y: &mut s.y,
            z: &mut s.z,
            ix: &mut s.ix,
            iy: &mut s.iy,
            iz: &mut s.iz,
            col: &mut s.col,
        };
        let n = k.deproject_keys_u16(&s.raw, &s.xn, p, &mut o)?;
        out.x.extend_from_slice(&s.x[..n]);
        out.y.extend_from_slice(&s.y[..n]);
        out.z.extend_from_slice(&s.z[..n]);
        out.col
            .extend(s.col[..n].iter().map(|&c| c.min(u16::MAX as u32) as u16));
        keys.ix.extend_from_slice(&s.ix[..n]);
        keys.iy.extend_from_slice(&s.iy[..n]);
        keys.iz.extend_from_slice(&s.iz[..n]);
    }
    Ok(any)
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

    #[test]
    fn keyed_matches_plain_deprojection() {
        let k = Intrinsics {
            fx: 50.0,
            fy: 50.0,
            cx: 20.5,
            cy: 10.0,
            width: 43,
            height: 21,
        };
        let rays = RayTables::new(&k);
        let mut rng = crate::util::rng::Rng::new(5);
        let depth: Vec<u16> = (0..43 * 21)
            .map(|_| {
                if rng.below(6) == 0 {
                    0
                } else {
                    rng.below(7000) as u16
                }
            })
            .collect();
        let lev = Mat3::from_rotation_x(0.3) * Mat3::from_rotation_z(-0.2);
        let inv = Vec3::ONE / Vec3::new(0.03, 0.2, 0.03);
        for stride in [1usize, 3, 4] {
            let p = DeprojectParams {
                stride,
                scale_m: 0.001,
                min_z_m: 0.2,
                max_z_m: 5.0,
            };
            let mut want = Points::with_capacity(depth.len());
            let n_want = deproject_levelled(&depth, &rays, p, lev, &mut want);
            for isa in crate::kernels::Isa::ALL {
                let Some(ks) = crate::kernels::cloud::for_isa(isa) else {
                    continue;
                };
                let mut s = DeprojectScratch::new(&rays, stride);
                let mut got = Points::with_capacity(depth.len());
                let mut keys = VoxelKeys::with_capacity(depth.len());
                let n =
                    deproject_keyed(ks, &depth, &rays, p, lev, inv, &mut s, &mut got, &mut keys)
                        .expect("sizes");
                assert_eq!(n, n_want);
                assert_eq!((&got.x, &got.y, &got.z), (&want.x, &want.y, &want.z));
                assert_eq!(got.col, want.col);
                for i in 0..got.len() {
                    let q = got.get(i) * inv;
                    let f = |t: f32| t.floor() as i32;
                    assert_eq!(
                        (keys.ix[i], keys.iy[i], keys.iz[i]),
                        (f(q.x), f(q.y), f(q.z))
                    );
                }
            }
        }
    }
}
