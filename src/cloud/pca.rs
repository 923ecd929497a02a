//! PCA refinement of a plane: the normal becomes the eigenvector of the inliers' 3x3 covariance with
//! the smallest eigenvalue (faer's self-adjoint eigendecomposition, sequential, into preallocated
//! storage), the offset passes through the inliers' centroid.
//!
//! Input: candidate points (levelled frame, metres) and a starting plane. Output: the refined plane
//! (normal oriented like the start) and its inlier count.

use faer::diag::Diag;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::evd::{self_adjoint_evd, self_adjoint_evd_scratch, ComputeEigenvectors};
use faer::{Mat, Par};
use glam::{DVec3, Vec3};

use super::deproject::Points;
use super::plane::Plane;

/// Preallocated storage of the 3x3 eigendecomposition.
pub struct PcaRefiner {
    cov: Mat<f64>,
    eigvecs: Mat<f64>,
    eigvals: Diag<f64>,
    scratch: MemBuffer,
}

impl std::fmt::Debug for PcaRefiner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PcaRefiner").finish_non_exhaustive()
    }
}

impl Default for PcaRefiner {
    fn default() -> Self {
        Self::new()
    }
}

impl PcaRefiner {
    /// Allocate the matrices and the eigensolver's scratch space.
    pub fn new() -> Self {
        let req = self_adjoint_evd_scratch::<f64>(
            3,
            ComputeEigenvectors::Yes,
            Par::Seq,
            Default::default(),
        );
        Self {
            cov: Mat::zeros(3, 3),
            eigvecs: Mat::zeros(3, 3),
            eigvals: Diag::zeros(3),
            scratch: MemBuffer::new(req),
        }
    }

    /// Refine `start` on the points of `pts` within `threshold_m` of it, `rounds` times (each round
    /// re-selects inliers with the refined plane). Returns the plane and the last inlier count;
    /// `None` when fewer than 3 inliers remain or the eigensolver fails.
    pub fn refine(
        &mut self,
        pts: &Points,
        start: Plane,
        threshold_m: f32,
        rounds: u32,
    ) -> Option<(Plane, usize)> {
        self.refine_band(pts, start, Band::fixed(threshold_m), rounds)
    }

    /// Like [`PcaRefiner::refine`] with an inlier band that widens with the range (depth noise of
    /// structured-light and stereo cameras grows with its square).
    pub fn refine_band(
        &mut self,
        pts: &Points,
        start: Plane,
        band: Band,
        rounds: u32,
    ) -> Option<(Plane, usize)> {
        let mut plane = start;
        let mut count = 0usize;
        // A fixed band keeps the two-pass sums (the voxel-centroid refinement's results are
        // pinned); a widening or weighted band takes one pass of shifted raw moments.
        let fixed = band.per_m2 == 0.0 && !band.robust;
        for _ in 0..rounds.max(1) {
            let (n, mean, c) = if fixed {
                let (n, mean) = inlier_mean(pts, &plane, band);
                (n, mean, inlier_covariance(pts, &plane, band, mean))
            } else {
                band_moments(pts, &plane, band)
            };
            if n < 3 {
                return None;
            }
            for (r, row) in c.iter().enumerate() {
                for (k, &v) in row.iter().enumerate() {
                    self.cov[(r, k)] = v;
                }
            }
            let stack = MemStack::new(&mut self.scratch);
            self_adjoint_evd(
                self.cov.as_ref(),
                self.eigvals.as_mut(),
                Some(self.eigvecs.as_mut()),
                Par::Seq,
                stack,
                Default::default(),
            )
            .ok()?;
            // Eigenvalues come sorted in nondecreasing order: column 0 is the normal.
            let mut normal = DVec3::new(
                self.eigvecs[(0, 0)],
                self.eigvecs[(1, 0)],
                self.eigvecs[(2, 0)],
            )
            .normalize_or_zero();
            if normal.dot(start.normal.as_dvec3()) < 0.0 {
                normal = -normal;
            }
            if normal == DVec3::ZERO || !normal.is_finite() {
                return None;
            }
            plane = Plane {
                normal: normal.as_vec3(),
                d: -normal.dot(mean) as f32,
            };
            count = n;
        }
        Some((plane, count))
    }
}

/// The Cauchy scale is the band divided by this.
const CAUCHY_PER_BAND: f32 = 1.5;

/// Inlier band of the refinement: a point at range `r` (distance from the frame's origin, the
/// camera) is an inlier within `base_m + per_m2 * r^2` of the plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Band {
    /// Half-width at zero range, metres.
    pub base_m: f32,
    /// Growth per square metre of range, metres.
    pub per_m2: f32,
    /// Cauchy weights `1 / (1 + (h / s)^2)` with the scale `s` two thirds of the band at the
    /// point's range (iteratively reweighted least squares): points near the plane count fully,
    /// low things inside the band (a rug's edge, a flat object, the foot of a wall) less, so
    /// they tilt the plane less than in a plain least-squares fit.
    pub robust: bool,
}

impl Band {
    /// A band of one width at every range.
    pub fn fixed(threshold_m: f32) -> Self {
        Self {
            base_m: threshold_m,
            per_m2: 0.0,
            robust: false,
        }
    }

    /// Half-width of the band at the point (x, y, z), metres.
    #[inline]
    pub fn half_width(&self, x: f32, y: f32, z: f32) -> f32 {
        self.base_m + self.per_m2 * (x * x + y * y + z * z)
    }

    /// The inlier weight of a point at height `h` above the plane: 0 outside the band.
    #[inline]
    fn weight(&self, h: f32, x: f32, y: f32, z: f32) -> f64 {
        let half = self.half_width(x, y, z);
        if h.abs() >= half {
            0.0
        } else if self.robust {
            // 1 / (1 + (h / s)^2) with s = half / CAUCHY_PER_BAND, one division.
            let hh = half * half;
            let k = CAUCHY_PER_BAND * h;
            (hh / (hh + k * k)) as f64
        } else {
            1.0
        }
    }
}

fn inlier_mean(pts: &Points, plane: &Plane, band: Band) -> (usize, DVec3) {
    let Vec3 { x: a, y: b, z: c } = plane.normal;
    let d = plane.d;
    let (mut n, mut sw, mut sx, mut sy, mut sz) = (0usize, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for i in 0..pts.len() {
        let (x, y, z) = (pts.x[i], pts.y[i], pts.z[i]);
        let w = band.weight(a * x + b * y + c * z + d, x, y, z);
        if w > 0.0 {
            n += 1;
            sw += w;
            sx += w * x as f64;
            sy += w * y as f64;
            sz += w * z as f64;
        }
    }
    let inv = if sw > 0.0 { 1.0 / sw } else { 1.0 };
    (n, DVec3::new(sx * inv, sy * inv, sz * inv))
}

/// Inlier count, weighted mean and weighted scatter matrix in one pass: raw moments of the points
/// shifted to the plane's foot below the origin (so the sums stay small), in f64.
fn band_moments(pts: &Points, plane: &Plane, band: Band) -> (usize, DVec3, [[f64; 3]; 3]) {
    let Vec3 { x: a, y: b, z: c } = plane.normal;
    let d = plane.d;
    let o = -d * plane.normal;
    let mut n = 0usize;
    let mut sw = 0.0f64;
    let mut s1 = [0.0f64; 3];
    let mut s2 = [0.0f64; 6];
    for i in 0..pts.len() {
        let (x, y, z) = (pts.x[i], pts.y[i], pts.z[i]);
        let w = band.weight(a * x + b * y + c * z + d, x, y, z);
        if w > 0.0 {
            n += 1;
            let (dx, dy, dz) = ((x - o.x) as f64, (y - o.y) as f64, (z - o.z) as f64);
            sw += w;
            s1[0] += w * dx;
            s1[1] += w * dy;
            s1[2] += w * dz;
            s2[0] += w * dx * dx;
            s2[1] += w * dx * dy;
            s2[2] += w * dx * dz;
            s2[3] += w * dy * dy;
            s2[4] += w * dy * dz;
            s2[5] += w * dz * dz;
        }
    }
    if sw <= 0.0 {
        return (0, DVec3::ZERO, [[0.0; 3]; 3]);
    }
    let m = [s1[0] / sw, s1[1] / sw, s1[2] / sw];
    let cov = |k: usize, i: usize, j: usize| s2[k] - sw * m[i] * m[j];
    let c = [
        [cov(0, 0, 0), cov(1, 0, 1), cov(2, 0, 2)],
        [cov(1, 0, 1), cov(3, 1, 1), cov(4, 1, 2)],
        [cov(2, 0, 2), cov(4, 1, 2), cov(5, 2, 2)],
    ];
    let mean = DVec3::new(m[0] + o.x as f64, m[1] + o.y as f64, m[2] + o.z as f64);
    (n, mean, c)
}

fn inlier_covariance(pts: &Points, plane: &Plane, band: Band, mean: DVec3) -> [[f64; 3]; 3] {
    let Vec3 { x: a, y: b, z: c } = plane.normal;
    let d = plane.d;
    let mut s = [0.0f64; 6];
    for i in 0..pts.len() {
        let (x, y, z) = (pts.x[i], pts.y[i], pts.z[i]);
        let w = band.weight(a * x + b * y + c * z + d, x, y, z);
        if w > 0.0 {
            let (dx, dy, dz) = (x as f64 - mean.x, y as f64 - mean.y, z as f64 - mean.z);
            s[0] += w * dx * dx;
            s[1] += w * dx * dy;
            s[2] += w * dx * dz;
            s[3] += w * dy * dy;
            s[4] += w * dy * dz;
            s[5] += w * dz * dz;
        }
    }
    [[s[0], s[1], s[2]], [s[1], s[3], s[4]], [s[2], s[4], s[5]]]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::util::rng::Rng;

    #[test]
    fn refines_noisy_tilted_plane() {
        let truth_n = Vec3::new(0.1, -1.0, 0.2).normalize();
        let truth = Plane {
            normal: truth_n,
            d: 0.8,
        };
        let mut rng = Rng::new(3);
        let mut pts = Points::with_capacity(4000);
        // Basis of the plane.
        let t1 = truth_n.any_orthonormal_vector();
        let t2 = truth_n.cross(t1);
        let origin = -truth.d * truth_n;
        for _ in 0..3000 {
            let p = origin
                + rng.range_f32(-2.0, 2.0) * t1
                + rng.range_f32(-2.0, 2.0) * t2
                + 0.005 * rng.normal() * truth_n;
            pts.push(p);
        }
        let start = Plane {
            normal: Vec3::new(0.0, -1.0, 0.0),
            d: 0.8,
        };
        let mut r = PcaRefiner::new();
        let (p, n) = r.refine(&pts, start, 0.5, 3).expect("refined");
        assert!(n > 2900);
        assert!(p.angle_to_deg(truth_n) < 0.2, "{:?}", p);
        assert!((p.d - 0.8).abs() < 0.005);
    }
}
