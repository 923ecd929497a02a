//! An offline floor fit to judge the ground stage by, and a virtual re-pitch of real frames.
//!
//! [`reference_fit`]: RANSAC over every second pixel of the frame (not the stage's voxels and
//! seeds), 4,000 hypotheses, a depth-dependent inlier band (Kinect-like noise grows with the
//! square of the range), then an SVD (PCA) refinement on the band's points repeated until the
//! set stops changing, in f64. The hint only says *which* plane is the floor (normal within
//! 15 degrees of it, camera above it); it does not enter the fit.
//!
//! [`repitch`]: the same real points seen by a camera pitched further down by an angle (rotation
//! about the camera's x axis), re-projected with a z-buffer: a real, steeply pitched frame
//! whose plane is the original's rotated.

#![allow(dead_code)]

use glam::{DVec3, Mat3, Vec3};
use mosts::cloud::Plane;
use mosts::ingest::{Frame, Intrinsics};
use mosts::util::rng::Rng;

/// Inlier band of the offline fit at range `z` metres.
pub fn band_m(z: f64) -> f64 {
    0.012 + 0.003 * z * z
}

fn points(frame: &Frame, stride: usize) -> Vec<DVec3> {
    let k = frame.intrinsics;
    let (w, h) = (k.width as usize, k.height as usize);
    let mut out = Vec::with_capacity(w * h / (stride * stride));
    for v in (0..h).step_by(stride) {
        for u in (0..w).step_by(stride) {
            let raw = frame.depth.data[v * w + u];
            if raw == 0 {
                continue;
            }
            let z = raw as f64 * frame.depth.scale_m as f64;
            if !(0.2..=5.0).contains(&z) {
                continue;
            }
            out.push(DVec3::new(
                (u as f64 - k.cx as f64) / k.fx as f64 * z,
                (v as f64 - k.cy as f64) / k.fy as f64 * z,
                z,
            ));
        }
    }
    out
}

/// Smallest-eigenvalue eigenvector of a symmetric 3x3 matrix (cyclic Jacobi).
fn smallest_eigenvector(mut a: [[f64; 3]; 3]) -> DVec3 {
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _ in 0..50 {
        let off = a[0][1].abs() + a[0][2].abs() + a[1][2].abs();
        if off < 1e-18 {
            break;
        }
        for (p, q) in [(0usize, 1usize), (0, 2), (1, 2)] {
            if a[p][q].abs() < 1e-30 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            // signum(0.0) is 1.0: a zero theta rotates by 45 degrees, as it must.
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            for row in a.iter_mut() {
                let (akp, akq) = (row[p], row[q]);
                row[p] = c * akp - s * akq;
                row[q] = s * akp + c * akq;
            }
            let (rp, rq) = (a[p], a[q]);
            for k in 0..3 {
                a[p][k] = c * rp[k] - s * rq[k];
                a[q][k] = s * rp[k] + c * rq[k];
            }
            for row in v.iter_mut() {
                let (vkp, vkq) = (row[p], row[q]);
                row[p] = c * vkp - s * vkq;
                row[q] = s * vkp + c * vkq;
            }
        }
    }
    let i = (0..3)
        .min_by(|&x, &y| a[x][x].total_cmp(&a[y][y]))
        .unwrap_or(0);
    DVec3::new(v[0][i], v[1][i], v[2][i])
}

/// (normal, d) oriented so that the camera (origin) is above: d > 0.
fn oriented(n: DVec3, d: f64) -> (DVec3, f64) {
    if d < 0.0 {
        (-n, -d)
    } else {
        (n, d)
    }
}

fn in_band(p: &DVec3, n: DVec3, d: f64) -> bool {
    (n.dot(*p) + d).abs() <= band_m(p.z)
}

/// The offline floor plane of `frame` (normal up, `d` the camera height); `hint` picks the floor
/// among the planes (see the module docs). `None` when nothing near the hint holds 500 points.
pub fn reference_fit(frame: &Frame, hint: Vec3) -> Option<Plane> {
    let pts = points(frame, 2);
    if pts.len() < 500 {
        return None;
    }
    let hint = hint.as_dvec3().normalize();
    let cos_max = 15f64.to_radians().cos();
    let mut rng = Rng::new(0x0FF1);
    let mut best: Option<(usize, DVec3, f64)> = None;
    for _ in 0..4000 {
        let a = pts[rng.below(pts.len())];
        let b = pts[rng.below(pts.len())];
        let c = pts[rng.below(pts.len())];
        let n = (b - a).cross(c - a);
        if n.length() < 1e-9 {
            continue;
        }
        let (n, d) = oriented(n.normalize(), -n.normalize().dot(a));
        if n.dot(hint) < cos_max {
            continue;
        }
        // Score on a fixed subsample: the count only ranks hypotheses.
        let score = pts.iter().step_by(7).filter(|p| in_band(p, n, d)).count();
        if best.is_none_or(|(s, _, _)| score > s) {
            best = Some((score, n, d));
        }
    }
    let (_, mut n, mut d) = best?;
    let mut last = 0usize;
    for _ in 0..20 {
        let inl: Vec<DVec3> = pts.iter().copied().filter(|p| in_band(p, n, d)).collect();
        if inl.len() < 500 {
            return None;
        }
        let m = inl.iter().copied().sum::<DVec3>() / inl.len() as f64;
        let mut c = [[0.0f64; 3]; 3];
        for p in &inl {
            let q = *p - m;
            let q = [q.x, q.y, q.z];
            for (i, row) in c.iter_mut().enumerate() {
                for (j, cell) in row.iter_mut().enumerate() {
                    *cell += q[i] * q[j];
                }
            }
        }
        let e = smallest_eigenvector(c).normalize();
        let (e, de) = oriented(e, -e.dot(m));
        n = if e.dot(hint) < 0.0 { -e } else { e };
        d = if e.dot(hint) < 0.0 { -de } else { de };
        if inl.len() == last {
            break;
        }
        last = inl.len();
    }
    Some(Plane {
        normal: n.as_vec3(),
        d: d as f32,
    })
}

/// The stage's classification rule (`ground.ground_threshold_m` + `_per_m` x depth) applied with
/// `plane`: 255 ground, 0 not.
pub fn ground_mask(frame: &Frame, plane: &Plane, threshold_m: f32, per_m: f32) -> Vec<u8> {
    let k = frame.intrinsics;
    let w = k.width as usize;
    frame
        .depth
        .data
        .iter()
        .enumerate()
        .map(|(i, &raw)| {
            if raw == 0 {
                return 0;
            }
            let z = raw as f32 * frame.depth.scale_m;
            let (u, v) = ((i % w) as f32, (i / w) as f32);
            let p = Vec3::new((u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z);
            if plane.height(p).abs() <= threshold_m + per_m * z {
                255
            } else {
                0
            }
        })
        .collect()
}

/// Intersection over union of two 0/255 masks.
pub fn iou(a: &[u8], b: &[u8]) -> f64 {
    let (mut i, mut u) = (0usize, 0usize);
    for (&x, &y) in a.iter().zip(b) {
        let (x, y) = (x > 0, y > 0);
        i += (x && y) as usize;
        u += (x || y) as usize;
    }
    if u == 0 {
        1.0
    } else {
        i as f64 / u as f64
    }
}

/// `new_from_old` of a camera pitched further down by `deg` (rotation about x).
pub fn repitch_rotation(deg: f32) -> Mat3 {
    let (s, c) = deg.to_radians().sin_cos();
    // Rows: the new axes in old coordinates; new z = (0, sin, cos) looks further down.
    Mat3::from_cols(
        Vec3::new(1.0, 0.0, 0.0),
        Vec3::new(0.0, c, s),
        Vec3::new(0.0, -s, c),
    )
}

/// The frame as a camera at the same place pitched `deg` further down would see it (same
/// intrinsics; each pixel splatted to 2x2 with a z-buffer; what the original did not see has no
/// depth). IMU samples are dropped.
pub fn repitch(frame: &Frame, deg: f32) -> Frame {
    let k: Intrinsics = frame.intrinsics;
    let (w, h) = (k.width as usize, k.height as usize);
    let r = repitch_rotation(deg);
    let mut out = frame.clone();
    out.imu.clear();
    let mut zbuf = vec![f32::INFINITY; w * h];
    out.depth.data.iter_mut().for_each(|d| *d = 0);
    out.color.data.iter_mut().for_each(|c| *c = 0);
    for v in 0..h {
        for u in 0..w {
            let raw = frame.depth.data[v * w + u];
            if raw == 0 {
                continue;
            }
            let z = raw as f32 * frame.depth.scale_m;
            let p = Vec3::new(
                (u as f32 - k.cx) / k.fx * z,
                (v as f32 - k.cy) / k.fy * z,
                z,
            );
            let q = r * p;
            if q.z <= 0.05 {
                continue;
            }
            let (nu, nv) = (k.fx * q.x / q.z + k.cx, k.fy * q.y / q.z + k.cy);
            let (iu, iv) = (nu.floor() as i64, nv.floor() as i64);
            let nraw = (q.z / frame.depth.scale_m).round();
            if !(1.0..=65535.0).contains(&nraw) {
                continue;
            }
            for (du, dv) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                let (x, y) = (iu + du, iv + dv);
                if x < 0 || y < 0 || x >= w as i64 || y >= h as i64 {
                    continue;
                }
                let j = y as usize * w + x as usize;
                if q.z < zbuf[j] {
                    zbuf[j] = q.z;
                    out.depth.data[j] = nraw as u16;
                    out.color.data[3 * j..3 * j + 3]
                        .copy_from_slice(&frame.color.data[3 * (v * w + u)..3 * (v * w + u) + 3]);
                }
            }
        }
    }
    out
}
