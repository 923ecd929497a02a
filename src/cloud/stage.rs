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

use super::config::{GroundConfig, PointRefine};
use super::deproject::{
    deproject_keyed, DeprojectParams, DeprojectScratch, Points, RayTables, VoxelKeys,
};
use super::grid::{update_grid, GridInput, GridScratch, OccupancyGrid};
use super::mask::Resizer;
use super::outlier::{OutlierFilter, OutlierParams};
use super::pca::{Band, PcaRefiner};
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
    /// Without IMU: re-levelling by the first plane and the refit (0 when not needed).
    pub relevel_ns: u64,
    /// Refinement of the final plane on the sampled points.
    pub refine_ns: u64,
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
    /// Number of steps (with `total`).
    pub const COUNT: usize = 13;

    /// Step names in pipeline order, as used in reports (`total` last).
    pub const NAMES: [&'static str; Self::COUNT] = [
        "level",
        "deproject",
        "voxel",
        "outlier",
        "ransac",
        "pca",
        "relevel",
        "refine",
        "classify",
        "mask",
        "resize",
        "grid",
        "total",
    ];

    /// Values in the order of [`StepTimes::NAMES`].
    pub fn as_array(&self) -> [u64; Self::COUNT] {
        [
            self.level_ns,
            self.deproject_ns,
            self.voxel_ns,
            self.outlier_ns,
            self.ransac_ns,
            self.pca_ns,
            self.relevel_ns,
            self.refine_ns,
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
    /// Candidates within the inlier threshold of the plane before the point refinement.
    pub inliers: usize,
    /// Sampled points in the band of the final plane (0 when the point refinement is off or
    /// was not kept).
    pub point_inliers: usize,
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
    /// Voxel heights in the re-levelled frame (no-IMU refit).
    relevel_y: Vec<f32>,
    /// The sampled points near the plane (point refinement).
    near_points: Points,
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
            relevel_y: Vec::with_capacity(max_points),
            near_points: Points::with_capacity(max_points),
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
        let mut g = g;
        let mut lev = levelled_from_camera(g);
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
        let lev_points = lev;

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
            let fit = fit_candidates(
                &mut self.search,
                &mut self.pca,
                &self.candidates,
                &rp,
                prior_levelled,
                &mut rng,
            );
            counts.seeds = fit.seeds;
            counts.hypotheses = fit.hypotheses;
            if fit.higher_rejected {
                status.insert(GroundStatus::HIGHER_PLANE_REJECTED);
            }
            t_ransac = fit.t_ransac;
            if let Some((q, n)) = fit.plane {
                found = Some(q);
                counts.inliers = n;
            } else if fit.jump_rejected && prior_levelled.is_some() {
                status.insert(GroundStatus::JUMP_REJECTED);
            }
        }
        let t_pca = Instant::now();

        // 6b. Without gravity, the first fit levelled by a guess (the camera's y axis or the last
        // plane): the lowest-points seeds and the height cut were taken along that guess, so a
        // steeply pitched camera seeds from the near floor and the bottoms of things and the tilt
        // limit is the wide no-IMU one. Re-level by the plane just found and refit from the same
        // voxels: candidates by heights in the new frame (the radius test is rotation-invariant),
        // RANSAC with the IMU tilt limit around the new up, PCA. The refit's plane is kept when it
        // passes the same rules; else the first one stands.
        let mut prior_levelled = prior_levelled;
        // A first plane clamped at the no-IMU tilt limit (a camera pitched beyond it) is off by
        // more than the refit's limit allows in one step: refit again from the refit's plane.
        for _ in 0..cfg.relevel_max_rounds {
            let Some(first) = found.filter(|p| {
                !gravity_aligned && cfg.relevel_no_imu && p.angle_to_deg(UP) > cfg.relevel_min_deg
            }) else {
                break;
            };
            let g2 = (lev.transpose() * -first.normal).normalize_or_zero();
            let lev2 = levelled_from_camera(g2);
            // Voxels (and so the candidates) are in the frame of the deprojection.
            let delta = lev2 * lev_points.transpose();
            let c = &self.voxels.centroids;
            let row = delta.row(1);
            self.relevel_y.clear();
            self.relevel_y.extend(
                c.x.iter()
                    .zip(&c.y)
                    .zip(&c.z)
                    .map(|((&x, &y), &z)| row.dot(Vec3::new(x, y, z))),
            );
            let cut2 = seed_cut_y(&self.relevel_y, cfg.seed_fraction, &mut self.heights)
                - 2.0 * cfg.voxel_y_m;
            let ys = &self.relevel_y;
            self.outlier
                .run_where(&self.voxels, |v| ys[v] >= cut2, &mut self.candidates);
            rotate_points(&mut self.candidates, delta);
            let prior2 = self.prior.map(|p| p.camera.rotated(lev2));
            let rp2 = RansacParams {
                max_tilt_deg: cfg.max_tilt_imu_deg,
                ..rp
            };
            let mut rng = Rng::fork(cfg.ransac_seed ^ RELEVEL_STREAM, frame.seq);
            let fit = fit_candidates(
                &mut self.search,
                &mut self.pca,
                &self.candidates,
                &rp2,
                prior2,
                &mut rng,
            );
            counts.hypotheses += fit.hypotheses;
            let Some((q, n)) = fit.plane else {
                break;
            };
            status.insert(GroundStatus::RELEVELLED);
            found = Some(q);
            counts.candidates = self.candidates.len();
            counts.seeds = fit.seeds;
            counts.inliers = n;
            g = g2;
            lev = lev2;
            prior_levelled = prior2;
        }
        let t_relevel = Instant::now();

        // 6c. The final plane refined on the sampled points themselves (not voxel centroids),
        // in a band that widens with the range like the depth noise. Voxel centroids weight
        // every 3 cm cell alike and the fixed RANSAC band clips the noisier far floor on one
        // side, which tilts the plane by tenths of a degree on real Kinect frames; the points
        // weight the floor as the camera sees it.
        let refine = match cfg.point_refine {
            PointRefine::Off => false,
            PointRefine::NoGravity => !gravity_aligned,
            PointRefine::Always => true,
        };
        if refine {
            if let Some(p) = found {
                // The points are in the frame they were deprojected in (before any re-levelling).
                let to_pts = lev_points * lev.transpose();
                let band = Band {
                    base_m: cfg.point_refine_band_m,
                    per_m2: cfg.point_refine_band_per_m2,
                    robust: cfg.point_refine_robust,
                };
                let start = p.rotated(to_pts);
                // The rounds see only the points within twice the band of the start plane (the
                // refinement moves it by tenths of a degree): a third of them on a room frame.
                select_near(&self.points, &start, band, 2.0, &mut self.near_points);
                let refined = self
                    .pca
                    .refine_band(&self.near_points, start, band, cfg.point_refine_rounds)
                    .map(|(q, n)| (q.rotated(to_pts.transpose()), n));
                // After a refit the frame is levelled by a plane: the IMU limit holds.
                let tilt = if status.contains(GroundStatus::RELEVELLED) {
                    cfg.max_tilt_imu_deg
                } else {
                    tilt
                };
                let rules = RansacParams {
                    max_tilt_deg: tilt,
                    ..rp
                };
                if let Some((q, n)) = refined {
                    if n >= cfg.min_plane_inliers as usize && plausible(&q, &rules, prior_levelled)
                    {
                        found = Some(q);
                        counts.point_inliers = n;
                    }
                }
            }
        }
        out.gravity = g;
        out.levelled_from_camera = lev;
        let t_refine = Instant::now();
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
            relevel_ns: ns(t_pca, t_relevel),
            refine_ns: ns(t_relevel, t_refine),
            classify_ns: ns(t_refine, t_classify),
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

/// Stream of the refit's RANSAC draws (independent of the first fit's).
const RELEVEL_STREAM: u64 = 0x0072_656c_6576_656c;

/// What [`fit_candidates`] found.
struct CandidateFit {
    plane: Option<(Plane, usize)>,
    seeds: usize,
    hypotheses: u32,
    higher_rejected: bool,
    jump_rejected: bool,
    /// When RANSAC ended (the PCA's time follows).
    t_ransac: Instant,
}

/// RANSAC on the candidates, then the PCA refinement, kept only if it still obeys the rules
/// (else the RANSAC plane, if it does); a plane needs `rp.min_inliers` inliers.
fn fit_candidates(
    search: &mut PlaneSearch,
    pca: &mut PcaRefiner,
    cands: &Points,
    rp: &RansacParams,
    prior: Option<Plane>,
    rng: &mut Rng,
) -> CandidateFit {
    let res = search.search(cands, rp, prior, rng);
    let t_ransac = Instant::now();
    let plane = res.plane.and_then(|p| {
        let refined = pca.refine(cands, p, rp.threshold_m, 2);
        let pick = match refined {
            Some((q, n)) if plausible(&q, rp, prior) => Some((q, n)),
            _ => plausible(&p, rp, prior).then(|| {
                let n = super::ransac::score(cands, &p, rp.threshold_m);
                (p, n as usize)
            }),
        };
        pick.filter(|&(_, n)| n >= rp.min_inliers)
    });
    CandidateFit {
        plane,
        seeds: res.seeds,
        hypotheses: res.hypotheses,
        higher_rejected: res.higher_rejections > 0,
        jump_rejected: res.jump_rejections > 0,
        t_ransac,
    }
}

/// The points of `pts` within `factor` times `band` of `plane`, into `out`.
fn select_near(pts: &Points, plane: &Plane, band: Band, factor: f32, out: &mut Points) {
    out.clear();
    let n = plane.normal;
    for ((&x, &y), &z) in pts.x.iter().zip(&pts.y).zip(&pts.z) {
        let h = n.x * x + n.y * y + n.z * z + plane.d;
        if h.abs() < factor * band.half_width(x, y, z) {
            out.push(Vec3::new(x, y, z));
        }
    }
}

/// Rotate every point in place.
fn rotate_points(p: &mut Points, r: Mat3) {
    for ((x, y), z) in p.x.iter_mut().zip(p.y.iter_mut()).zip(p.z.iter_mut()) {
        let q = r * Vec3::new(*x, *y, *z);
        (*x, *y, *z) = (q.x, q.y, q.z);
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

/// Longest pixel ray [`fit_extent_m`] allows, in units of its depth: 3 covers any pinhole camera
/// up to about 140 degrees of diagonal field of view (a D455 needs 1.5).
pub const MAX_FIT_RAY: f32 = 3.0;

/// The farthest a point within the fit range can be from the camera: `max_z` times the longest
/// pixel ray (an image corner), at most [`MAX_FIT_RAY`] times `max_z`, metres (points farther out
/// are dropped). The cap bounds the voxel grid's memory whatever intrinsics a frame declares: a
/// camera input sample with `fx` near 0 (found by the `camera_payload` fuzz target) once sized a
/// 2 GiB column table.
pub fn fit_extent_m(k: &Intrinsics, max_z_m: f32) -> f32 {
    let ax = (k.cx.abs().max((k.width as f32 - k.cx).abs())) / k.fx;
    let ay = (k.cy.abs().max((k.height as f32 - k.cy).abs())) / k.fy;
    max_z_m * (1.0 + ax * ax + ay * ay).sqrt().min(MAX_FIT_RAY)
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
