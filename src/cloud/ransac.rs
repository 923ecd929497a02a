//! RANSAC floor-plane search with plausibility rules, the lowest-plane rule and the prior.
//!
//! Input: candidate points (voxel centroids after outlier removal) in the levelled frame, where the
//! floor normal should point along `up = (0, -1, 0)`. Output: the best plausible plane
//! `n . p + d = 0` (normal up, `d` = camera height) and what was rejected on the way.
//!
//! Rules, in the order they are applied to each hypothesis:
//! 1. the normal is within `max_tilt_deg` of up (walls, ramps steeper than that, never the floor);
//! 2. `d` (camera height) lies in `[min_height_m, max_height_m]`;
//! 3. with a prior, the normal moves at most `prior_max_angle_deg` and `d` at most
//!    `prior_max_jump_m` from the previous frame's plane;
//! 4. the lowest-plane rule: when more than `max_below_fraction` of all candidates lie more than
//!    `below_margin_m` below the plane, it is a table top or a seat with the floor visible below
//!    it. It is rejected and the next round searches only among the points below it.
//!
//! Hypotheses are scored on a fixed random subset of the seeds (preemptive scoring, the count of
//! points within `threshold_m`), so one hypothesis costs `eval_points` multiply-adds whatever the
//! cloud size; rule 4 is checked only for hypotheses that beat the best so far.

use glam::Vec3;

use super::deproject::Points;
use super::plane::Plane;
use crate::util::rng::Rng;

/// The levelled up axis (y points down along gravity).
pub const UP: Vec3 = Vec3::new(0.0, -1.0, 0.0);

/// Parameters of one search.
#[derive(Debug, Clone, Copy)]
pub struct RansacParams {
    /// Hypotheses per round.
    pub iterations: u32,
    /// Hypotheses per round when the prior still fits.
    pub prior_iterations: u32,
    /// Rounds of the lowest-plane search.
    pub max_rounds: u32,
    /// Inlier distance, metres.
    pub threshold_m: f32,
    /// Size of the scoring subsets.
    pub eval_points: usize,
    /// Fraction of candidates (lowest first) that seed the search.
    pub seed_fraction: f32,
    /// Rule 1, degrees.
    pub max_tilt_deg: f32,
    /// Rule 2, metres.
    pub min_height_m: f32,
    /// Rule 2, metres.
    pub max_height_m: f32,
    /// Rule 3, degrees.
    pub prior_max_angle_deg: f32,
    /// Rule 3, metres.
    pub prior_max_jump_m: f32,
    /// Rule 4, metres.
    pub below_margin_m: f32,
    /// Rule 4, fraction of all candidates (at least `min_inliers` points).
    pub max_below_fraction: f32,
    /// Minimum inliers among all candidates for a plane to count.
    pub min_inliers: usize,
}

/// What a search found and rejected.
#[derive(Debug, Clone, Copy, Default)]
pub struct RansacOutcome {
    /// The best plausible plane, if any.
    pub plane: Option<Plane>,
    /// Hypotheses rejected by rule 3.
    pub jump_rejections: u32,
    /// Planes rejected by rule 4 (each starts a new round).
    pub higher_rejections: u32,
    /// Hypotheses drawn in total.
    pub hypotheses: u32,
    /// Seeds in the first round.
    pub seeds: usize,
}

/// Buffers of the search, sized once.
#[derive(Debug, Clone)]
pub struct PlaneSearch {
    heights: Vec<u32>,
    seeds: Vec<u32>,
    next_seeds: Vec<u32>,
    eval: Points,
}

enum Verdict {
    Ok,
    Implausible,
    Jump,
}

impl PlaneSearch {
    /// Buffers for up to `max_points` candidates and `eval_points`-point scoring subsets.
    pub fn new(max_points: usize, eval_points: usize) -> Self {
        Self {
            heights: Vec::with_capacity(max_points),
            seeds: Vec::with_capacity(max_points),
            next_seeds: Vec::with_capacity(max_points),
            eval: Points::with_capacity(eval_points),
        }
    }

    /// Search `cands` for the floor. `prior` is the previous frame's plane in this levelled frame.
    pub fn search(
        &mut self,
        cands: &Points,
        params: &RansacParams,
        prior: Option<Plane>,
        rng: &mut Rng,
    ) -> RansacOutcome {
        let mut out = RansacOutcome::default();
        let n = cands.len();
        if n < 3 {
            return out;
        }
        let m = params.eval_points.min(self.eval.x.capacity()).max(1);
        self.select_seeds(cands, params.seed_fraction);
        out.seeds = self.seeds.len();
        // Rule 4 counts on all candidates (it runs only for hypotheses that beat the best so far,
        // a handful per frame): a surface as small as a minimal floor patch below a plane is enough
        // to reject it.
        let max_below =
            ((params.max_below_fraction * n as f32) as u32).max(params.min_inliers as u32);

        let plausible = |p: &Plane| -> Verdict {
            if !p.is_valid()
                || p.angle_to_deg(UP) > params.max_tilt_deg
                || p.d < params.min_height_m
                || p.d > params.max_height_m
            {
                return Verdict::Implausible;
            }
            if let Some(q) = prior {
                if p.angle_to_deg(q.normal) > params.prior_max_angle_deg
                    || (p.d - q.d).abs() > params.prior_max_jump_m
                {
                    return Verdict::Jump;
                }
            }
            Verdict::Ok
        };

        for _round in 0..params.max_rounds.max(1) {
            let s = self.seeds.len();
            if s < 3 {
                break;
            }
            self.eval.clear();
            if s <= m {
                for &i in &self.seeds {
                    self.eval.push(cands.get(i as usize));
                }
            } else {
                for _ in 0..m {
                    let i = self.seeds[rng.below(s)] as usize;
                    self.eval.push(cands.get(i));
                }
            }
            // Scale the inlier minimum from all candidates to the scoring subset.
            let min_score = ((params.min_inliers as f32) * (self.eval.len() as f32 / n as f32))
                .floor()
                .max(3.0) as u32;
            let mut best: Option<(Plane, u32)> = None;
            let mut worst_higher: Option<(Plane, u32)> = None;
            let mut iters = params.iterations;
            if let Some(q) = prior {
                if matches!(plausible(&q), Verdict::Ok) {
                    let score = score(&self.eval, &q, params.threshold_m);
                    let below = count_below(cands, &q, params.below_margin_m);
                    if below <= max_below && score >= min_score {
                        best = Some((q, score));
                        if score as f32 >= 0.3 * self.eval.len() as f32 {
                            iters = params.prior_iterations;
                        }
                    }
                }
            }
            for _ in 0..iters {
                out.hypotheses += 1;
                let a = cands.get(self.seeds[rng.below(s)] as usize);
                let b = cands.get(self.seeds[rng.below(s)] as usize);
                let c = cands.get(self.seeds[rng.below(s)] as usize);
                let Some(p) = Plane::from_points(a, b, c, UP) else {
                    continue;
                };
                match plausible(&p) {
                    Verdict::Implausible => continue,
                    Verdict::Jump => {
                        out.jump_rejections += 1;
                        continue;
                    }
                    Verdict::Ok => {}
                }
                let sc = score(&self.eval, &p, params.threshold_m);
                if sc < min_score || best.is_some_and(|(_, b)| sc <= b) {
                    continue;
                }
                let below = count_below(cands, &p, params.below_margin_m);
                if below > max_below {
                    if worst_higher.is_none_or(|(_, b)| sc > b) {
                        worst_higher = Some((p, sc));
                    }
                    continue;
                }
                best = Some((p, sc));
            }
            if let Some((p, _)) = best {
                out.plane = Some(p);
                return out;
            }
            // Lowest-plane rule: look again among the points below the rejected plane.
            let Some((h, _)) = worst_higher else {
                break;
            };
            out.higher_rejections += 1;
            self.next_seeds.clear();
            let cut = -0.5 * params.below_margin_m;
            for &i in &self.seeds {
                if h.height(cands.get(i as usize)) < cut {
                    self.next_seeds.push(i);
                }
            }
            std::mem::swap(&mut self.seeds, &mut self.next_seeds);
        }
        out
    }

    /// Seeds: the lowest `fraction` of the candidates by height (largest levelled y). A
    /// selection ([`super::select::kth_smallest`], linear time) rather than a full sort: only
    /// the split matters.
    fn select_seeds(&mut self, cands: &Points, fraction: f32) {
        let n = cands.len();
        let k = ((n as f32 * fraction).ceil() as usize).clamp(1, n) - 1;
        let cut_y = super::select::kth_smallest(cands.y.iter().map(|&y| -y), k, &mut self.heights)
            .map_or(f32::INFINITY, |h| -h);
        self.seeds.clear();
        for (i, &y) in cands.y.iter().enumerate() {
            if y >= cut_y {
                self.seeds.push(i as u32);
            }
        }
    }
}

/// Points of `pts` within `thr` of `p`.
#[inline]
pub fn score(pts: &Points, p: &Plane, thr: f32) -> u32 {
    let Vec3 { x: a, y: b, z: c } = p.normal;
    let d = p.d;
    let mut n = 0u32;
    for ((&x, &y), &z) in pts.x.iter().zip(&pts.y).zip(&pts.z) {
        n += ((a * x + b * y + c * z + d).abs() < thr) as u32;
    }
    n
}

/// Points of `pts` more than `margin` below `p`.
#[inline]
pub fn count_below(pts: &Points, p: &Plane, margin: f32) -> u32 {
    let Vec3 { x: a, y: b, z: c } = p.normal;
    let d = p.d;
    let mut n = 0u32;
    for ((&x, &y), &z) in pts.x.iter().zip(&pts.y).zip(&pts.z) {
        n += (a * x + b * y + c * z + d < -margin) as u32;
    }
    n
}
