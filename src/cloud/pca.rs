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
        let mut plane = start;
        let mut count = 0usize;
        for _ in 0..rounds.max(1) {
            let (n, mean) = inlier_mean(pts, &plane, threshold_m);
            if n < 3 {
                return None;
            }
            let c = inlier_covariance(pts, &plane, threshold_m, mean);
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

fn inlier_mean(pts: &Points, plane: &Plane, thr: f32) -> (usize, DVec3) {
    let Vec3 { x: a, y: b, z: c } = plane.normal;
    let d = plane.d;
    let (mut n, mut sx, mut sy, mut sz) = (0usize, 0.0f64, 0.0f64, 0.0f64);
    for i in 0..pts.len() {
        let (x, y, z) = (pts.x[i], pts.y[i], pts.z[i]);
        if (a * x + b * y + c * z + d).abs() < thr {
            n += 1;
            sx += x as f64;
            sy += y as f64;
            sz += z as f64;
        }
    }
    let inv = 1.0 / n.max(1) as f64;
    (n, DVec3::new(sx * inv, sy * inv, sz * inv))
}

fn inlier_covariance(pts: &Points, plane: &Plane, thr: f32, mean: DVec3) -> [[f64; 3]; 3] {
    let Vec3 { x: a, y: b, z: c } = plane.normal;
    let d = plane.d;
    let mut s = [0.0f64; 6];
    for i in 0..pts.len() {
        let (x, y, z) = (pts.x[i], pts.y[i], pts.z[i]);
        if (a * x + b * y + c * z + d).abs() < thr {
            let (dx, dy, dz) = (x as f64 - mean.x, y as f64 - mean.y, z as f64 - mean.z);
            s[0] += dx * dx;
            s[1] += dx * dy;
            s[2] += dx * dz;
            s[3] += dy * dy;
            s[4] += dy * dz;
            s[5] += dz * dz;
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
