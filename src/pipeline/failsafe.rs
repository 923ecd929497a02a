//! Fusion that fails safe: per frame, whether the network's verdict is published or the ground
//! plane's drivable map (geometry only) replaces it (`[network.fail_safe]`,
//! [`FailSafeConfig`]).
//!
//! The network only ever takes drivable floor away. When it vetoes most of the floor straight in
//! front of the robot (the bottom-centre front region) or its output is degenerate (almost every
//! ground pixel near 0), a wall of texture obstacles would be published; instead that frame gets
//! the geometry-only classes and the status flags say why:
//!
//! | condition | flags | published classes |
//! |---|---|---|
//! | front veto (> `max_front_veto_fraction` of the front ground pixels vetoed) | `FLAG_NETWORK_VETO_FRONT`, `FLAG_GEOMETRY_FALLBACK` | geometry only |
//! | degenerate low (> `degenerate_fraction` of the ground pixels below `degenerate_low`) | `FLAG_NETWORK_DEGENERATE`, `FLAG_GEOMETRY_FALLBACK` | geometry only |
//! | degenerate high (> `degenerate_fraction` above `degenerate_high`) | `FLAG_NETWORK_DEGENERATE` | the network's (already all but geometry) |
//! | fewer than `min_ground_px` ground pixels (front region / image) | that test: none | the network's |
//!
//! Inputs: the counts [`ProbUpsampler::fuse_counted`] takes in its fusion pass (camera pixels, the
//! upsampled probabilities the classes are made from), so the decision costs no second pass over
//! the probability map. Output: a [`Verdict`] (flags); on a fallback the caller's class buffer is
//! rewritten by [`fuse_geometry_only`]. Nothing here allocates after [`FailSafe::new`].

use super::fusion::{fuse_geometry_only, CountSpec, GroundCounts, ProbUpsampler};
use crate::nn::FailSafeConfig;
use crate::publish::layout::{
    FLAG_GEOMETRY_FALLBACK, FLAG_NETWORK_DEGENERATE, FLAG_NETWORK_VETO_FRONT,
};

/// What the fail-safe decided for one frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Verdict {
    /// More than `max_front_veto_fraction` of the front region's ground pixels were vetoed.
    pub veto_front: bool,
    /// More than `degenerate_fraction` of the ground pixels were below `degenerate_low`.
    pub degenerate_low: bool,
    /// More than `degenerate_fraction` of the ground pixels were above `degenerate_high`.
    pub degenerate_high: bool,
}

impl Verdict {
    /// Whether this frame publishes the geometry-only map (front veto or all-low output; an
    /// all-high output keeps the network's map, see the module table).
    pub fn fallback(&self) -> bool {
        self.veto_front || self.degenerate_low
    }

    /// The `layout::FLAG_*` bits of this verdict.
    pub fn flags(&self) -> u32 {
        let mut f = 0;
        if self.veto_front {
            f |= FLAG_NETWORK_VETO_FRONT;
        }
        if self.degenerate_low || self.degenerate_high {
            f |= FLAG_NETWORK_DEGENERATE;
        }
        if self.fallback() {
            f |= FLAG_GEOMETRY_FALLBACK;
        }
        f
    }
}

/// `count > fraction * total`, exact for any u32 counts (f64 holds them and their product's
/// rounding cannot flip a strict comparison of integers by a whole pixel).
fn more_than(count: u32, fraction: f32, total: u32) -> bool {
    count as f64 > fraction as f64 * total as f64
}

/// The decision on one frame's counts (pure; `cfg` is assumed validated). Disabled: nothing.
pub fn decide(cfg: &FailSafeConfig, c: &GroundCounts) -> Verdict {
    if !cfg.enabled {
        return Verdict::default();
    }
    let front = c.front_ground >= cfg.min_ground_px;
    let image = c.ground >= cfg.min_ground_px;
    Verdict {
        veto_front: front && more_than(c.front_vetoed, cfg.max_front_veto_fraction, c.front_ground),
        degenerate_low: image && more_than(c.low, cfg.degenerate_fraction, c.ground),
        degenerate_high: image && more_than(c.high, cfg.degenerate_fraction, c.ground),
    }
}

/// The front region of a `width x height` camera image: the bottom `front_rows_fraction` of the
/// rows, the middle `front_cols_fraction` of the columns (each at least one pixel), with the
/// degenerate levels, as the fusion pass counts them.
pub fn count_spec(cfg: &FailSafeConfig, width: u32, height: u32) -> CountSpec {
    let (w, h) = (width as usize, height as usize);
    let span =
        |n: usize, fraction: f32| ((n as f32 * fraction).round() as usize).clamp(1, n.max(1));
    let cols = span(w, cfg.front_cols_fraction);
    let rows = span(h, cfg.front_rows_fraction);
    let x0 = (w - cols.min(w)) / 2;
    CountSpec {
        x0,
        x1: (x0 + cols).min(w),
        y0: h - rows.min(h),
        y1: h,
        low: cfg.degenerate_low,
        high: cfg.degenerate_high,
    }
}

/// The fail-safe of one camera size: configuration and front region, built with the fusion
/// tables.
#[derive(Debug, Clone)]
pub struct FailSafe {
    cfg: FailSafeConfig,
    spec: CountSpec,
}

impl FailSafe {
    /// For camera images of `width x height` pixels.
    pub fn new(cfg: &FailSafeConfig, width: u32, height: u32) -> Self {
        Self {
            cfg: cfg.clone(),
            spec: count_spec(cfg, width, height),
        }
    }

    /// The front region and levels counted.
    pub fn spec(&self) -> &CountSpec {
        &self.spec
    }

    /// The configuration.
    pub fn config(&self) -> &FailSafeConfig {
        &self.cfg
    }

    /// Fuse `labels` with `prob` into `classes` as [`ProbUpsampler::fuse`] does, decide, and on
    /// a fallback overwrite `classes` with the geometry-only map. Returns the verdict and the
    /// counts it was made from (all zero when disabled: the plain fusion runs).
    pub fn fuse(
        &self,
        up: &mut ProbUpsampler,
        labels: &[u8],
        prob: &[f32],
        threshold: f32,
        classes: &mut [u8],
    ) -> (Verdict, GroundCounts) {
        if !self.cfg.enabled {
            up.fuse(labels, prob, threshold, classes);
            return (Verdict::default(), GroundCounts::default());
        }
        let counts = up.fuse_counted(labels, prob, threshold, &self.spec, classes);
        let verdict = decide(&self.cfg, &counts);
        if verdict.fallback() {
            fuse_geometry_only(labels, classes);
        }
        (verdict, counts)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cloud::Label;
    use crate::publish::layout::{CLASS_DRIVABLE, CLASS_TEXTURE_OBSTACLE};

    fn counts(
        ground: u32,
        low: u32,
        high: u32,
        front_ground: u32,
        front_vetoed: u32,
    ) -> GroundCounts {
        GroundCounts {
            ground,
            low,
            high,
            front_ground,
            front_vetoed,
        }
    }

    #[test]
    fn front_veto_falls_back() {
        let cfg = FailSafeConfig::default();
        // 61 % of 5000 front ground pixels vetoed, the rest of the image unremarkable.
        let v = decide(&cfg, &counts(20_000, 3_000, 5_000, 5_000, 3_050));
        assert_eq!(
            v,
            Verdict {
                veto_front: true,
                ..Verdict::default()
            }
        );
        assert!(v.fallback());
        assert_eq!(v.flags(), FLAG_NETWORK_VETO_FRONT | FLAG_GEOMETRY_FALLBACK);
        // Exactly 60 % is not more than 60 %.
        let v = decide(&cfg, &counts(20_000, 3_000, 5_000, 5_000, 3_000));
        assert_eq!(v, Verdict::default());
        assert_eq!(v.flags(), 0);
    }

    #[test]
    fn degenerate_low_falls_back_and_degenerate_high_is_only_flagged() {
        let cfg = FailSafeConfig::default();
        let v = decide(&cfg, &counts(10_000, 9_900, 0, 2_000, 2_000));
        assert!(v.degenerate_low && v.veto_front && !v.degenerate_high);
        assert_eq!(
            v.flags(),
            FLAG_NETWORK_VETO_FRONT | FLAG_NETWORK_DEGENERATE | FLAG_GEOMETRY_FALLBACK
        );
        // All low with too few front ground pixels for the veto test: degenerate alone.
        let v = decide(&cfg, &counts(10_000, 9_900, 0, 10, 10));
        assert_eq!(
            v,
            Verdict {
                degenerate_low: true,
                ..Verdict::default()
            }
        );
        assert_eq!(v.flags(), FLAG_NETWORK_DEGENERATE | FLAG_GEOMETRY_FALLBACK);
        // All high: flagged, the network's map stands.
        let v = decide(&cfg, &counts(10_000, 0, 9_900, 2_000, 0));
        assert!(v.degenerate_high && !v.fallback());
        assert_eq!(v.flags(), FLAG_NETWORK_DEGENERATE);
        // 98 % exactly is not more than 98 %.
        assert_eq!(
            decide(&cfg, &counts(10_000, 9_800, 0, 2_000, 0)),
            Verdict::default()
        );
    }

    #[test]
    fn too_few_ground_pixels_decide_nothing() {
        let cfg = FailSafeConfig::default();
        let n = cfg.min_ground_px - 1;
        assert_eq!(decide(&cfg, &counts(n, n, 0, n, n)), Verdict::default());
        assert_eq!(decide(&cfg, &counts(n, 0, n, n, 0)), Verdict::default());
        assert_eq!(decide(&cfg, &counts(0, 0, 0, 0, 0)), Verdict::default());
        // At the minimum the tests apply.
        let m = cfg.min_ground_px;
        assert!(decide(&cfg, &counts(m, m, 0, m, m)).fallback());
    }

    #[test]
    fn disabled_decides_nothing_and_fuses_plainly() {
        let cfg = FailSafeConfig {
            enabled: false,
            ..FailSafeConfig::default()
        };
        assert_eq!(
            decide(&cfg, &counts(10_000, 10_000, 0, 5_000, 5_000)),
            Verdict::default()
        );
        let (w, h) = (64u32, 48u32);
        let labels = vec![Label::Ground as u8; (w * h) as usize];
        let prob = vec![0.0f32; 16 * 16];
        let mut up = ProbUpsampler::new(w, h, 16);
        let mut classes = vec![0u8; labels.len()];
        let (v, c) = FailSafe::new(&cfg, w, h).fuse(&mut up, &labels, &prob, 0.1, &mut classes);
        assert_eq!((v, c), (Verdict::default(), GroundCounts::default()));
        assert!(classes.iter().all(|&c| c == CLASS_TEXTURE_OBSTACLE));
    }

    #[test]
    fn an_all_vetoed_floor_is_published_as_geometry_and_a_good_one_is_kept() {
        let (w, h, n) = (160u32, 120u32, 32u32);
        let cfg = FailSafeConfig {
            min_ground_px: 100,
            ..FailSafeConfig::default()
        };
        let fs = FailSafe::new(&cfg, w, h);
        // Top half obstacle, bottom half ground.
        let labels: Vec<u8> = (0..w * h)
            .map(|i| {
                if i / w < h / 2 {
                    Label::Obstacle as u8
                } else {
                    Label::Ground as u8
                }
            })
            .collect();
        let mut up = ProbUpsampler::new(w, h, n);
        let mut classes = vec![0u8; labels.len()];
        let mut geometry = vec![0u8; labels.len()];
        fuse_geometry_only(&labels, &mut geometry);
        // 0.05: under the threshold (vetoed) but not degenerate: the front test alone.
        let (v, c) = fs.fuse(
            &mut up,
            &labels,
            &vec![0.05; (n * n) as usize],
            0.1,
            &mut classes,
        );
        assert!(v.veto_front && !v.degenerate_low, "{v:?} {c:?}");
        assert_eq!(c.front_ground, c.front_vetoed);
        assert_eq!(classes, geometry);
        // A confident network with a small obstacle (a sock) in front: kept as it is.
        let mut prob = vec![0.99f32; (n * n) as usize];
        prob[(n * (n - 2) + n / 2) as usize] = 0.0;
        let (v, c) = fs.fuse(&mut up, &labels, &prob, 0.1, &mut classes);
        assert!(v.degenerate_high && !v.fallback(), "{v:?} {c:?}");
        assert!(classes.contains(&CLASS_TEXTURE_OBSTACLE));
        assert!(classes.contains(&CLASS_DRIVABLE));
        assert_ne!(classes, geometry);
    }

    #[test]
    fn front_region_is_the_bottom_centre_box() {
        let cfg = FailSafeConfig::default();
        let s = count_spec(&cfg, 640, 480);
        assert_eq!((s.x0, s.x1, s.y0, s.y1), (160, 480, 360, 480));
        let s = count_spec(&cfg, 848, 480);
        assert_eq!((s.x0, s.x1, s.y0, s.y1), (212, 636, 360, 480));
        let whole = FailSafeConfig {
            front_rows_fraction: 1.0,
            front_cols_fraction: 1.0,
            ..cfg.clone()
        };
        let s = count_spec(&whole, 5, 3);
        assert_eq!((s.x0, s.x1, s.y0, s.y1), (0, 5, 0, 3));
        // Tiny images keep a box of at least one pixel.
        let tiny = FailSafeConfig {
            front_rows_fraction: 0.01,
            front_cols_fraction: 0.01,
            ..cfg
        };
        let s = count_spec(&tiny, 3, 2);
        assert_eq!((s.x1 - s.x0, s.y1 - s.y0), (1, 1));
        assert_eq!((s.y0, s.y1), (1, 2));
    }
}
