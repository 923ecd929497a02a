//! `GroundStage`: the whole ground-plane pipeline for one frame, allocation-free after `new`.
//!
//! Input: a [`Frame`] (depth, registered color, IMU samples since the last frame) and optionally a
//! caller-given gravity direction. Output: [`GroundOutput`] (plane in camera and levelled frames,
//! labels, masked images, obstacle grid, counts, status flags, per-step timings).
//!
//! Levelling, in order of preference: the caller's gravity; a fresh IMU estimate; the previous
//! frame's plane (flag `PRIOR_LEVELLING`); a level camera (flag `LEVEL_FALLBACK`). Without an IMU
//! the fit must find the tilt, so the tilt limit is `max_tilt_no_imu_deg` instead of
//! `max_tilt_imu_deg`.

use std::time::Instant;

use glam::{Mat3, Vec3};

use super::config::GroundConfig;
use super::deproject::{
    deproject_keyed, DeprojectParams, DeprojectScratch, Points, RayTables, VoxelKeys,
};
use super::grid::{update_grid, GridInput, GridScratch, OccupancyGrid};
use super::mask::Resizer;
use super::outlier::{OutlierFilter, OutlierParams};
use super::pca::PcaRefiner;
use super::plane::Plane;
use super::ransac::{PlaneSearch, RansacParams, UP};
use super::segment::{classify_masked, ClassifyParams, LabelCounts};
use super::select;
use super::status::GroundStatus;
use super::voxel::VoxelGrid;
use super::CloudError;
use crate::ingest::attitude::{
    levelled_from_camera, AttitudeConfig, AttitudeFilter, AttitudeState,
};
use crate::ingest::{Frame, ImuKind, Intrinsics, RgbImage};
use crate::kernels::{self, cloud::CloudKernels};
use crate::util::rng::Rng;

/// Wall time of each step of one `process` call, nanoseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct StepTimes {
    /// Attitude update and levelling rotation.
    pub level_ns: u64,
    /// Deprojection of the sampled pixels.
    pub deproject_ns: u64,
    /// Voxel grid.
    pub voxel_ns: u64,
    /// Radius outlier removal.
    pub outlier_ns: u64,
    /// Seed selection and RANSAC.
    pub ransac_ns: u64,
    /// PCA refinement.
    pub pca_ns: u64,
    /// Per-pixel classification and the masked image at camera resolution (one pass).
    pub classify_ns: u64,
    /// Masked image at camera resolution: 0, the masking is fused into `classify` (the field
    /// stays so that reports keep their columns).
    pub mask_ns: u64,
    /// Masked image at network resolution.
    pub resize_ns: u64,
    /// Obstacle grid.
    pub grid_ns: u64,
    /// The whole call.
    pub total_ns: u64,
}

impl StepTimes {
    /// Step names in pipeline order, as used in reports (`total` last).
    pub const NAMES: [&'static str; 11] = [
        "level",
        "deproject",
        "voxel",
        "outlier",
        "ransac",
        "pca",
        "classify",
        "mask",
        "resize",
        "grid",
        "total",
    ];

    /// Values in the order of [`StepTimes::NAMES`].
    pub fn as_array(&self) -> [u64; 11] {
        [
            self.level_ns,
            self.deproject_ns,
            self.voxel_ns,
            self.outlier_ns,
            self.ransac_ns,
            self.pca_ns,
            self.classify_ns,
            self.mask_ns,
            self.resize_ns,
            self.grid_ns,
            self.total_ns,
        ]
    }
}

/// Point counts through the pipeline.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct FitCounts {
    /// Sampled pixels with a depth inside the fit range.
    pub points: usize,
    /// Occupied voxels.
    pub voxels: usize,
    /// Voxels left after outlier removal (RANSAC candidates).
    pub candidates: usize,
    /// Lowest candidates seeding RANSAC.
    pub seeds: usize,
    /// Candidates within the inlier threshold of the final plane.
    pub inliers: usize,
    /// RANSAC hypotheses drawn.
    pub hypotheses: u32,
}

/// Everything one frame produces. Sized by [`GroundOutput::new`]; `process` only overwrites.
#[derive(Debug, Clone)]
pub struct GroundOutput {
    /// Sequence number of the frame.
    pub seq: u64,
    /// Status flags.
    pub status: GroundStatus,
    /// The floor plane in the camera frame (normal up, `d` = camera height); `None`: no plane.
    pub plane: Option<Plane>,
    /// The floor plane in the levelled frame.
    pub plane_levelled: Option<Plane>,
    /// The gravity direction used for levelling (camera frame, unit, down).
    pub gravity: Vec3,
    /// The levelling rotation.
    pub levelled_from_camera: Mat3,
    /// One [`super::Label`] byte per depth pixel.
    pub labels: Vec<u8>,
    /// Label counts.
    pub label_counts: LabelCounts,
    /// Color with every non-ground pixel black, camera resolution.
    pub masked: RgbImage,
    /// The masked image at the network's input size.
    pub masked_net: RgbImage,
    /// The obstacle grid.
    pub grid: OccupancyGrid,
    /// Point counts.
    pub counts: FitCounts,
    /// Per-step timings.
    pub timings: StepTimes,
}

impl GroundOutput {
    /// Buffers for a camera of `intrinsics` and the configured grid and network size.
    pub fn new(cfg: &GroundConfig, intrinsics: &Intrinsics) -> Self {
        let n = intrinsics.width as usize * intrinsics.height as usize;
        Self {
            seq: 0,
            status: GroundStatus::OK,
            plane: None,
            plane_levelled: None,
            gravity: Vec3::Y,
            levelled_from_camera: Mat3::IDENTITY,
            labels: vec![0; n],
            label_counts: LabelCounts::default(),
            masked: RgbImage::new(intrinsics.width, intrinsics.height),
            masked_net: RgbImage::new(cfg.network_size_px, cfg.network_size_px),
            grid: OccupancyGrid::new(&cfg.grid),
            counts: FitCounts::default(),
            timings: StepTimes::default(),
        }
    }

    /// The ground mask (255 ground, 0 otherwise), one byte per depth pixel, into `out`.
    pub fn ground_mask_into(&self, out: &mut Vec<u8>) {
        out.clear();
        out.extend(self.labels.iter().map(|&l| {
            if l == super::Label::Ground as u8 {
                255
            } else {
                0
            }
        }));
    }
}

#[derive(Debug, Clone, Copy)]
struct Prior {
    camera: Plane,
    levelled: Plane,
    gravity_aligned: bool,
    age: u32,
}

/// The ground-plane stage.
#[derive(Debug)]
pub struct GroundStage {
    cfg: GroundConfig,
    intrinsics: Intrinsics,
    rays: RayTables,
    attitude: AttitudeFilter,
    points: Points,
    keys: VoxelKeys,
    deproject_scratch: DeprojectScratch,
    voxels: VoxelGrid,
    outlier: OutlierFilter,
    heights: Vec<u32>,
    candidates: Points,
    search: PlaneSearch,
    pca: PcaRefiner,
    resizer: Resizer,
    col_term: Vec<f32>,
    grid_scratch: GridScratch,
    prior: Option<Prior>,
    kernels: &'static CloudKernels,
}

impl GroundStage {
    /// Check the configuration and intrinsics and size every buffer for frames of `intrinsics`.
    pub fn new(
        cfg: GroundConfig,
        attitude: AttitudeConfig,
        intrinsics: Intrinsics,
    ) -> Result<Self, CloudError> {
        cfg.validate()?;
        attitude.validate()?;
        intrinsics.validate()?;
        // faer's decompositions would otherwise use a thread pool behind our back.
        faer::set_global_parallelism(faer::Par::Seq);
        let s = cfg.fit_stride_px as usize;
        let (w, h) = (intrinsics.width as usize, intrinsics.height as usize);
        let max_points = w.div_ceil(s) * h.div_ceil(s);
        let eval = cfg.ransac_eval_points as usize;
        let rays = RayTables::new(&intrinsics);
        Ok(Self {
            deproject_scratch: DeprojectScratch::new(&rays, s),
            rays,
            attitude: AttitudeFilter::new(attitude),
            points: Points::with_capacity(max_points),
            keys: VoxelKeys::with_capacity(max_points),
            voxels: VoxelGrid::new(
                max_points,
                Vec3::new(cfg.voxel_x_m, cfg.voxel_y_m, cfg.voxel_z_m),
                fit_extent_m(&intrinsics, cfg.fit_max_range_m),
                w.div_ceil(s),
            ),
            outlier: OutlierFilter::with_capacity(
                OutlierParams {
                    radius_m: cfg.outlier_radius_m,
                    min_neighbors: cfg.outlier_min_neighbors,
                    voxel_m: [cfg.voxel_x_m, cfg.voxel_y_m, cfg.voxel_z_m],
                },
                max_points,
            ),
            heights: Vec::with_capacity(max_points),
            candidates: Points::with_capacity(max_points),
            search: PlaneSearch::new(max_points, eval),
            pca: PcaRefiner::new(),
            resizer: Resizer::new(
                intrinsics.width,
                intrinsics.height,
                cfg.network_size_px,
                cfg.network_size_px,
                cfg.network_resize,
            ),
            col_term: vec![0.0; w],
            grid_scratch: GridScratch::new(w, cfg.grid.stride_px),
            prior: None,
            kernels: kernels::cloud::best(),
            cfg,
            intrinsics,
        })
    }

    /// Use the ground-plane kernels of another instruction set (default: the process-wide
    /// choice, [`kernels::cloud::best`]; benches and tests compare sets with this).
    pub fn set_kernels(&mut self, k: &'static CloudKernels) {
        self.kernels = k;
    }

    /// The configuration in use.
    pub fn config(&self) -> &GroundConfig {
        &self.cfg
    }

    /// The intrinsics the stage was built for.
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }

    /// Tell the attitude filter which IMU channels the source delivers: without a gyroscope
    /// ([`ImuKind::AccelOnly`]) it levels from the accelerometer alone (see
    /// [`crate::ingest::attitude`]).
    pub fn set_imu_kind(&mut self, kind: ImuKind) {
        self.attitude.set_gyro_available(kind.has_gyro());
    }

    /// Forget the previous plane and the attitude (a new sequence starts).
    pub fn reset(&mut self) {
        self.prior = None;
        self.attitude.reset();
    }

    /// Process one frame, levelling with its IMU samples (or the fallbacks).
    pub fn process(&mut self, frame: &Frame, out: &mut GroundOutput) -> Result<(), CloudError> {
        self.process_with_gravity(frame, None, out)
    }

    /// Process one frame; `gravity` (camera frame, pointing down, any length) overrides the IMU.
    pub fn process_with_gravity(
        &mut self,
        frame: &Frame,
        gravity: Option<Vec3>,
        out: &mut GroundOutput,
    ) -> Result<(), CloudError> {
        let t_start = Instant::now();
        self.check_frame(frame)?;
        let cfg = &self.cfg;
        let mut status = GroundStatus::OK;
        out.seq = frame.seq;

        // 1. Levelling.
        self.attitude.update_all(&frame.imu);
        let mut tilt = cfg.max_tilt_no_imu_deg;
        let mut gravity_aligned = false;
        let given = gravity.filter(|g| g.is_finite() && g.length() > 1e-6);
        let imu_state = self.attitude.state(frame.capture_ns);
        let g = if let Some(g) = given {
            status.insert(GroundStatus::GRAVITY_GIVEN);
            tilt = cfg.max_tilt_imu_deg;
            gravity_aligned = true;
            g.normalize()
        } else if let (AttitudeState::Fresh, Some(g)) = (imu_state, self.attitude.gravity_dir()) {
            tilt = cfg.max_tilt_imu_deg;
            gravity_aligned = true;
            g
        } else {
            status.insert(match imu_state {
                AttitudeState::Stale => GroundStatus::IMU_STALE,
                _ => GroundStatus::IMU_MISSING,
            });
            match (self.prior, self.attitude.gravity_dir()) {
                (Some(p), _) => {
                    status.insert(GroundStatus::PRIOR_LEVELLING);
                    -p.camera.normal
                }
                (None, Some(stale)) => stale,
                (None, None) => {
                    status.insert(GroundStatus::LEVEL_FALLBACK);
                    Vec3::Y
                }
            }
        };
        let lev = levelled_from_camera(g);
        out.gravity = g;
        out.levelled_from_camera = lev;
        let prior_levelled = self.prior.map(|p| {
            if gravity_aligned && p.gravity_aligned {
                p.levelled
            } else {
                p.camera.rotated(lev)
            }
        });
        let t_level = Instant::now();

        // 2. Deproject the sampled pixels into the levelled frame.
        let params = DeprojectParams {
            stride: cfg.fit_stride_px as usize,
            scale_m: frame.depth.scale_m,
            min_z_m: cfg.fit_min_range_m,
            max_z_m: cfg.fit_max_range_m,
        };
        deproject_keyed(
            self.kernels,
            &frame.depth.data,
            &self.rays,
            params,
            lev,
            self.voxels.inv_size(),
            &mut self.deproject_scratch,
            &mut self.points,
            &mut self.keys,
        )?;
        let t_deproject = Instant::now();

        // 3. Voxel grid (keys from the deprojection), 4. outlier removal.
        self.voxels.build_keyed(&self.points, &self.keys);
        let t_voxel = Instant::now();
        // Outlier removal runs only on the voxels up to two layers above the lowest
        // `seed_fraction` of all voxels: what lies higher (upper walls, furniture tops, ceiling)
        // can neither seed RANSAC nor be a floor inlier, and filtering it was most of the stage's
        // time. The two layers keep the whole noisy floor when it holds most of the voxels (a cut
        // at the median would keep only its lower half and bias the PCA plane downwards).
        let cut_y = seed_cut_y(
            &self.voxels.centroids.y,
            cfg.seed_fraction,
            &mut self.heights,
        ) - 2.0 * cfg.voxel_y_m;
        self.outlier
            .run_below(&self.voxels, cut_y, &mut self.candidates);
        let t_outlier = Instant::now();

        // 5. RANSAC on the lowest candidates, 6. PCA refinement.
        let rp = RansacParams {
            iterations: cfg.ransac_iterations,
            prior_iterations: cfg.ransac_prior_iterations,
            max_rounds: cfg.ransac_max_rounds,
            threshold_m: cfg.ransac_threshold_m,
            eval_points: cfg.ransac_eval_points as usize,
            seed_fraction: cfg.seed_fraction,
            max_tilt_deg: tilt,
            min_height_m: cfg.min_camera_height_m,
            max_height_m: cfg.max_camera_height_m,
            prior_max_angle_deg: cfg.prior_max_angle_deg,
            prior_max_jump_m: cfg.prior_max_height_jump_m,
            below_margin_m: cfg.below_margin_m,
            max_below_fraction: cfg.max_below_fraction,
            min_inliers: cfg.min_plane_inliers as usize,
        };
        let mut counts = FitCounts {
            points: self.points.len(),
            voxels: self.voxels.len(),
            candidates: self.candidates.len(),
            ..FitCounts::default()
        };
        let mut found: Option<Plane> = None;
        let mut t_ransac = Instant::now();
        if self.candidates.len() < cfg.min_candidates as usize {
            status.insert(GroundStatus::TOO_FEW_POINTS);
        } else {
            let mut rng = Rng::fork(cfg.ransac_seed, frame.seq);
            let res = self
                .search
                .search(&self.candidates, &rp, prior_levelled, &mut rng);
            counts.seeds = res.seeds;
            counts.hypotheses = res.hypotheses;
            if res.higher_rejections > 0 {
                status.insert(GroundStatus::HIGHER_PLANE_REJECTED);
            }
            t_ransac = Instant::now();
            if let Some(p) = res.plane {
                let refined = self
                    .pca
                    .refine(&self.candidates, p, cfg.ransac_threshold_m, 2);
                // Keep the refinement only if it still obeys the rules; else the RANSAC plane.
                let pick = match refined {
                    Some((q, n)) if plausible(&q, &rp, prior_levelled) => Some((q, n)),
                    _ => plausible(&p, &rp, prior_levelled).then(|| {
                        let n = super::ransac::score(&self.candidates, &p, cfg.ransac_threshold_m);
                        (p, n as usize)
                    }),
                };
                if let Some((q, n)) = pick {
                    if n >= cfg.min_plane_inliers as usize {
                        found = Some(q);
                        counts.inliers = n;
                    }
                }
            } else if res.jump_rejections > 0 && prior_levelled.is_some() {
                status.insert(GroundStatus::JUMP_REJECTED);
            }
        }
        // The prior: keep the last plane a few frames when no new one is acceptable.
        let plane_levelled = match found {
            Some(p) => {
                self.prior = Some(Prior {
                    camera: p.rotated(lev.transpose()),
                    levelled: p,
                    gravity_aligned,
                    age: 0,
                });
                Some(p)
            }
            None => match (&mut self.prior, prior_levelled) {
                (Some(pr), Some(pl)) if pr.age < cfg.prior_max_age_frames => {
                    pr.age += 1;
                    status.insert(GroundStatus::PRIOR_USED);
                    Some(pl)
                }
                (Some(_), _) => {
                    self.prior = None;
                    status.insert(GroundStatus::PRIOR_RESET | GroundStatus::NO_PLANE);
                    None
                }
                (None, _) => {
                    status.insert(GroundStatus::NO_PLANE);
                    None
                }
            },
        };
        let plane_camera = plane_levelled.map(|p| p.rotated(lev.transpose()));
        let t_pca = Instant::now();

        // 7. Classify every pixel, 8. masked image at camera resolution (one pass).
        let cp = ClassifyParams {
            scale_m: frame.depth.scale_m,
            threshold_m: cfg.ground_threshold_m,
            threshold_per_m: cfg.ground_threshold_per_m,
        };
        out.label_counts = classify_masked(
            self.kernels,
            &frame.depth.data,
            &frame.color.data,
            &self.rays,
            plane_camera.as_ref(),
            cp,
            &mut self.col_term,
            &mut out.labels,
            &mut out.masked.data,
        )?;
        if out.label_counts.no_depth == out.labels.len() {
            status.insert(GroundStatus::NO_DEPTH);
        }
        let t_classify = Instant::now();
        let t_mask = t_classify;

        // 8b. The masked image at network resolution.
        self.resizer
            .run(self.kernels, &out.masked.data, &mut out.masked_net)?;
        let t_resize = Instant::now();

        // 9. Obstacle grid (left as it was when there is no plane and fusion is on).
        if let Some(p) = plane_camera.as_ref() {
            let gi = GridInput {
                depth: &frame.depth.data,
                scale_m: frame.depth.scale_m,
                rays: &self.rays,
                labels: &out.labels,
                plane: p,
            };
            update_grid(
                self.kernels,
                &mut out.grid,
                &cfg.grid,
                &gi,
                &mut self.grid_scratch,
            )?;
        } else if !cfg.grid.fusion {
            out.grid.reset();
        }
        let t_grid = Instant::now();

        out.status = status;
        out.plane = plane_camera;
        out.plane_levelled = plane_levelled;
        out.counts = counts;
        let ns = |a: Instant, b: Instant| b.saturating_duration_since(a).as_nanos() as u64;
        out.timings = StepTimes {
            level_ns: ns(t_start, t_level),
            deproject_ns: ns(t_level, t_deproject),
            voxel_ns: ns(t_deproject, t_voxel),
            outlier_ns: ns(t_voxel, t_outlier),
            ransac_ns: ns(t_outlier, t_ransac),
            pca_ns: ns(t_ransac, t_pca),
            classify_ns: ns(t_pca, t_classify),
            mask_ns: ns(t_classify, t_mask),
            resize_ns: ns(t_mask, t_resize),
            grid_ns: ns(t_resize, t_grid),
            total_ns: ns(t_start, t_grid),
        };
        Ok(())
    }

    fn check_frame(&self, frame: &Frame) -> Result<(), CloudError> {
        let (w, h) = (self.intrinsics.width, self.intrinsics.height);
        let depth_ok = frame.depth.width == w
            && frame.depth.height == h
            && frame.depth.data.len() == w as usize * h as usize;
        if !depth_ok {
            return Err(CloudError::FrameSize {
                what: "depth",
                expected_w: w,
                expected_h: h,
                got_w: frame.depth.width,
                got_h: frame.depth.height,
            });
        }
        let color_ok = frame.color.width == w
            && frame.color.height == h
            && frame.color.data.len() == 3 * w as usize * h as usize;
        if !color_ok {
            return Err(CloudError::FrameSize {
                what: "color (must be registered to depth)",
                expected_w: w,
                expected_h: h,
                got_w: frame.color.width,
                got_h: frame.color.height,
            });
        }
        let s = frame.depth.scale_m;
        if !(s.is_finite() && s > 0.0) {
            return Err(CloudError::DepthScale(s));
        }
        Ok(())
    }
}

/// The levelled `y` at or below which (y points down) the lowest `fraction` of `ys` lie;
/// `-inf` when empty. `scratch` holds the selection keys (linear-time radix selection).
fn seed_cut_y(ys: &[f32], fraction: f32, scratch: &mut Vec<u32>) -> f32 {
    if ys.is_empty() {
        return f32::NEG_INFINITY;
    }
    let n = ys.len();
    let k = ((n as f32 * fraction).ceil() as usize).clamp(1, n) - 1;
    select::kth_smallest(ys.iter().map(|&y| -y), k, scratch).map_or(f32::NEG_INFINITY, |h| -h)
}

/// The farthest a point within the fit range can be from the camera: `max_z` times the longest
/// pixel ray (an image corner), metres.
pub fn fit_extent_m(k: &Intrinsics, max_z_m: f32) -> f32 {
    let ax = (k.cx.abs().max((k.width as f32 - k.cx).abs())) / k.fx;
    let ay = (k.cy.abs().max((k.height as f32 - k.cy).abs())) / k.fy;
    max_z_m * (1.0 + ax * ax + ay * ay).sqrt()
}

fn plausible(p: &Plane, rp: &RansacParams, prior: Option<Plane>) -> bool {
    let ok = p.is_valid()
        && p.angle_to_deg(UP) <= rp.max_tilt_deg
        && p.d >= rp.min_height_m
        && p.d <= rp.max_height_m;
    let near_prior = prior.is_none_or(|q| {
        p.angle_to_deg(q.normal) <= rp.prior_max_angle_deg
            && (p.d - q.d).abs() <= rp.prior_max_jump_m
    });
    ok && near_prior
}
