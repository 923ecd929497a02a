//! Configuration of the ground-plane stage (`[ground]` and `[ground.grid]` in `deploy/mosts.toml`).
//!
//! Units are in the field names. Every default is the recommended setting; where a default was
//! chosen by measurement the comment says on what.

use serde::{Deserialize, Serialize};

use crate::config::{check_range, ConfigError};

/// How the masked image is shrunk to the network's input size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ResizeFilter {
    /// Area averaging (each output pixel is the mean of the source pixels it covers, with
    /// fractional weights at the borders), like OpenCV's `INTER_AREA`: no aliasing of fine floor
    /// texture when shrinking 848x480 to 256x256.
    Area,
    /// Bilinear with `align_corners = false` (PyTorch `F.interpolate` semantics); cheaper, aliases
    /// when shrinking by more than 2x.
    Bilinear,
}

/// When the ground stage refines its final plane on the sampled points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PointRefine {
    /// Never: the plane from the voxel centroids stands.
    Off,
    /// On frames levelled without gravity (no IMU, stale IMU, previous plane): measured better
    /// on the real Kinect frames (their far floor is quantised in steps of centimetres, which
    /// the fixed voxel-fit band clips on one side). With gravity the voxel fit measured better
    /// on the synthetic rooms' truth (low objects inside the wider band), and no real frames
    /// with IMU are at hand to decide.
    NoGravity,
    /// On every frame.
    Always,
}

/// The ground-plane stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GroundConfig {
    /// Plane fit: use every n-th pixel in x and y. The voxel grid keeps one point per 3 cm cell, so
    /// subsampling changes nothing while the pixel spacing stays under the voxel size (at 848x480,
    /// fx = 446 px, stride 4 stays under 3 cm up to 3.3 m); farther, the already noisy floor thins
    /// out. Measured on the synthetic rooms (tests/ground_tuning.rs) stride 4 fits as well as
    /// stride 2 (mean normal error 0.17 vs 0.21 degrees) at well under half the voxel and outlier
    /// cost. Classification still uses every pixel.
    pub fit_stride_px: u32,
    /// Plane fit: ignore points closer than this (metres along z).
    pub fit_min_range_m: f32,
    /// Plane fit: ignore points farther than this (depth noise grows with z^2).
    pub fit_max_range_m: f32,
    /// Voxel size along levelled x (right), metres.
    pub voxel_x_m: f32,
    /// Voxel size along levelled y (gravity), metres; coarse so walls keep few points.
    pub voxel_y_m: f32,
    /// Voxel size along levelled z (forward), metres.
    pub voxel_z_m: f32,
    /// Radius outlier removal: neighbour radius between voxel centroids, metres.
    ///
    /// Defaults chosen with tests/ground_tuning.rs (24 synthetic frames, 4 rooms, IMU on): with
    /// stride 4, r = 0.05 m and k = 1 gave mean / max normal error 0.17 / 0.39 degrees keeping 86%
    /// of the voxels, at the lowest cost; k = 2 was 0.19 / 0.42 keeping 66%; r = 0.03 m, k = 2
    /// removed so much (85% of the voxels) that a table-top scene lost its floor.
    pub outlier_radius_m: f32,
    /// Radius outlier removal: a voxel with fewer neighbours than this within the radius is dropped.
    pub outlier_min_neighbors: u32,
    /// Fraction of the candidates, lowest first, that seed RANSAC (the paper uses 0.5).
    pub seed_fraction: f32,
    /// RANSAC hypotheses per round without a usable prior.
    pub ransac_iterations: u32,
    /// RANSAC hypotheses when the previous frame's plane still fits.
    pub ransac_prior_iterations: u32,
    /// Lowest-plane search: rounds of RANSAC on the points below a rejected plane.
    pub ransac_max_rounds: u32,
    /// Inlier distance of RANSAC and PCA, metres (on voxel centroids).
    pub ransac_threshold_m: f32,
    /// Hypotheses are scored on this many randomly chosen seeds (preemptive scoring).
    pub ransac_eval_points: u32,
    /// Seed of the RANSAC random stream (re-seeded per frame from this and the frame sequence).
    pub ransac_seed: u64,
    /// A plane needs at least this many inlier voxels.
    pub min_plane_inliers: u32,
    /// Fewer candidate voxels than this: status "too few points", no fit.
    pub min_candidates: u32,
    /// Largest angle between the floor normal and the levelled up axis when the IMU levelled the
    /// cloud, degrees.
    pub max_tilt_imu_deg: f32,
    /// Same when there is no IMU (camera assumed level, or levelled by the previous plane): the fit
    /// must find the camera's tilt itself, so this is the largest camera pitch/roll accepted.
    pub max_tilt_no_imu_deg: f32,
    /// Without gravity (no IMU, stale IMU, or levelled by the previous plane): re-level the frame
    /// by its first plane and refit from the same voxels with the `max_tilt_imu_deg` limit, so
    /// that seeds and height cut run along the floor's normal instead of the camera's y axis
    /// (a steeply pitched camera without IMU otherwise seeds from the near floor only).
    pub relevel_no_imu: bool,
    /// Refit only when the first plane is more than this far from the levelled up axis, degrees
    /// (a prior-levelled sequence is usually within it: no second fit).
    pub relevel_min_deg: f32,
    /// Most refits per frame (each from the last refit's plane; a camera pitched beyond
    /// `max_tilt_no_imu_deg` needs two).
    pub relevel_max_rounds: u32,
    /// When to refine the final plane on the sampled points (see [`PointRefine`]).
    pub point_refine: PointRefine,
    /// Rounds of that refinement (iteratively reweighted).
    pub point_refine_rounds: u32,
    /// Inlier band of that refinement at zero range, metres ...
    pub point_refine_band_m: f32,
    /// ... widening by this per square metre of range (depth noise grows with its square).
    pub point_refine_band_per_m2: f32,
    /// Cauchy weights in the refinement (scale two thirds of the band): low things inside the
    /// band count less than the floor around the plane.
    pub point_refine_robust: bool,
    /// Plausible camera heights above the floor, metres (the plane's `d`). Narrow these on a robot
    /// whose camera height is known: it is what tells a table top from the floor when no floor is
    /// visible.
    pub min_camera_height_m: f32,
    /// See `min_camera_height_m`.
    pub max_camera_height_m: f32,
    /// Lowest-plane rule: a point more than this below a plane counts as "below it".
    pub below_margin_m: f32,
    /// Lowest-plane rule: a plane with more than this fraction of the candidates (and at least
    /// `min_plane_inliers`) below it is not the floor (a table top, a seat) and the search
    /// continues among the points below it.
    pub max_below_fraction: f32,
    /// Prior: largest change of the floor normal from the previous frame, degrees.
    pub prior_max_angle_deg: f32,
    /// Prior: largest change of the camera height from the previous frame, metres.
    pub prior_max_height_jump_m: f32,
    /// Prior: after this many frames without an accepted plane the prior is forgotten.
    pub prior_max_age_frames: u32,
    /// Classification: a pixel is ground within this distance of the plane, metres ...
    pub ground_threshold_m: f32,
    /// ... plus this much per metre of depth (depth noise grows with range).
    pub ground_threshold_per_m: f32,
    /// Side of the square masked image for the network, pixels.
    pub network_size_px: u32,
    /// How the masked image is shrunk to `network_size_px`.
    pub network_resize: ResizeFilter,
    /// The obstacle grid.
    pub grid: GridConfig,
}

impl Default for GroundConfig {
    fn default() -> Self {
        Self {
            fit_stride_px: 4,
            fit_min_range_m: 0.2,
            fit_max_range_m: 5.0,
            voxel_x_m: 0.03,
            voxel_y_m: 0.2,
            voxel_z_m: 0.03,
            outlier_radius_m: 0.05,
            outlier_min_neighbors: 1,
            seed_fraction: 0.5,
            ransac_iterations: 200,
            ransac_prior_iterations: 40,
            ransac_max_rounds: 3,
            ransac_threshold_m: 0.03,
            ransac_eval_points: 1024,
            ransac_seed: 0x6d6f_7374,
            min_plane_inliers: 50,
            min_candidates: 30,
            max_tilt_imu_deg: 12.0,
            max_tilt_no_imu_deg: 45.0,
            relevel_no_imu: true,
            relevel_min_deg: 1.0,
            relevel_max_rounds: 2,
            point_refine: PointRefine::NoGravity,
            point_refine_rounds: 3,
            point_refine_band_m: 0.012,
            point_refine_band_per_m2: 0.003,
            point_refine_robust: true,
            min_camera_height_m: 0.1,
            max_camera_height_m: 2.5,
            below_margin_m: 0.08,
            max_below_fraction: 0.02,
            prior_max_angle_deg: 10.0,
            prior_max_height_jump_m: 0.15,
            prior_max_age_frames: 10,
            ground_threshold_m: 0.03,
            ground_threshold_per_m: 0.0025,
            network_size_px: 256,
            network_resize: ResizeFilter::Area,
            grid: GridConfig::default(),
        }
    }
}

impl GroundConfig {
    /// Check value ranges; errors name the dotted key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_range("ground.fit_stride_px", self.fit_stride_px, 1, 16)?;
        check_range("ground.fit_min_range_m", self.fit_min_range_m, 0.0, 10.0)?;
        check_range("ground.fit_max_range_m", self.fit_max_range_m, 0.1, 50.0)?;
        if self.fit_max_range_m <= self.fit_min_range_m {
            return Err(ConfigError::OutOfRange {
                field: "ground.fit_max_range_m".into(),
                value: self.fit_max_range_m.to_string(),
                expected: format!(
                    "greater than ground.fit_min_range_m = {}",
                    self.fit_min_range_m
                ),
            });
        }
        check_range("ground.voxel_x_m", self.voxel_x_m, 0.005, 1.0)?;
        check_range("ground.voxel_y_m", self.voxel_y_m, 0.005, 2.0)?;
        check_range("ground.voxel_z_m", self.voxel_z_m, 0.005, 1.0)?;
        check_range("ground.outlier_radius_m", self.outlier_radius_m, 0.0, 1.0)?;
        check_range(
            "ground.outlier_min_neighbors",
            self.outlier_min_neighbors,
            0,
            26,
        )?;
        check_range("ground.seed_fraction", self.seed_fraction, 0.05, 1.0)?;
        check_range(
            "ground.ransac_iterations",
            self.ransac_iterations,
            1,
            100_000,
        )?;
        check_range(
            "ground.ransac_prior_iterations",
            self.ransac_prior_iterations,
            1,
            100_000,
        )?;
        check_range("ground.ransac_max_rounds", self.ransac_max_rounds, 1, 10)?;
        check_range(
            "ground.ransac_threshold_m",
            self.ransac_threshold_m,
            0.001,
            0.5,
        )?;
        check_range(
            "ground.ransac_eval_points",
            self.ransac_eval_points,
            16,
            1 << 20,
        )?;
        check_range(
            "ground.min_plane_inliers",
            self.min_plane_inliers,
            3,
            1 << 24,
        )?;
        check_range("ground.min_candidates", self.min_candidates, 3, 1 << 24)?;
        check_range("ground.max_tilt_imu_deg", self.max_tilt_imu_deg, 0.0, 89.0)?;
        check_range(
            "ground.max_tilt_no_imu_deg",
            self.max_tilt_no_imu_deg,
            0.0,
            89.0,
        )?;
        check_range("ground.relevel_min_deg", self.relevel_min_deg, 0.0, 45.0)?;
        check_range("ground.relevel_max_rounds", self.relevel_max_rounds, 0, 5)?;
        check_range(
            "ground.point_refine_rounds",
            self.point_refine_rounds,
            0,
            20,
        )?;
        check_range(
            "ground.point_refine_band_m",
            self.point_refine_band_m,
            0.001,
            0.5,
        )?;
        check_range(
            "ground.point_refine_band_per_m2",
            self.point_refine_band_per_m2,
            0.0,
            0.1,
        )?;
        check_range(
            "ground.min_camera_height_m",
            self.min_camera_height_m,
            0.0,
            10.0,
        )?;
        check_range(
            "ground.max_camera_height_m",
            self.max_camera_height_m,
            0.01,
            10.0,
        )?;
        if self.max_camera_height_m <= self.min_camera_height_m {
            return Err(ConfigError::OutOfRange {
                field: "ground.max_camera_height_m".into(),
                value: self.max_camera_height_m.to_string(),
                expected: format!(
                    "greater than ground.min_camera_height_m = {}",
                    self.min_camera_height_m
                ),
            });
        }
        check_range("ground.below_margin_m", self.below_margin_m, 0.0, 1.0)?;
        check_range(
            "ground.max_below_fraction",
            self.max_below_fraction,
            0.0,
            1.0,
        )?;
        check_range(
            "ground.prior_max_angle_deg",
            self.prior_max_angle_deg,
            0.0,
            90.0,
        )?;
        check_range(
            "ground.prior_max_height_jump_m",
            self.prior_max_height_jump_m,
            0.0,
            10.0,
        )?;
        check_range(
            "ground.prior_max_age_frames",
            self.prior_max_age_frames,
            0,
            1_000_000,
        )?;
        check_range(
            "ground.ground_threshold_m",
            self.ground_threshold_m,
            0.001,
            1.0,
        )?;
        check_range(
            "ground.ground_threshold_per_m",
            self.ground_threshold_per_m,
            0.0,
            0.5,
        )?;
        check_range("ground.network_size_px", self.network_size_px, 8, 4096)?;
        self.grid.validate()
    }
}

/// The 2D obstacle grid in the levelled robot frame (nav_msgs/OccupancyGrid semantics).
///
/// Frame: x forward, y left (REP 103), origin on the floor below the camera, no yaw (the IMU gives
/// pitch and roll only). Cell (col, row) covers x in `[col, col+1) * resolution_m + origin_x_m`,
/// y in `[row, row+1) * resolution_m + origin_y_m`, with `origin = -size/2`: the robot is at the
/// centre of the grid, cell (`width/2`, `height/2`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GridConfig {
    /// Cell side, metres.
    pub resolution_m: f32,
    /// Extent along x (forward), metres.
    pub size_x_m: f32,
    /// Extent along y (left), metres.
    pub size_y_m: f32,
    /// Obstacle points start this high above the floor plane, metres.
    pub obstacle_min_height_m: f32,
    /// Obstacle points end at the robot's height (anything higher cannot be hit), metres.
    pub robot_height_m: f32,
    /// Use every n-th pixel in x and y for the grid (stride 3 keeps the pixel spacing under one
    /// 5 cm cell up to 7.4 m at 848x480, fx = 446 px, and 5.6 m at 640x480: the whole grid).
    pub stride_px: u32,
    /// Single frame: a cell needs this many obstacle points to be occupied.
    pub min_hits: u32,
    /// Fuse frames with log-odds (assumes the robot-fixed grid; without odometry this suits a robot
    /// that stands or moves slowly). Off: every frame's grid stands alone.
    pub fusion: bool,
    /// Log-odds added to a cell with obstacle points in a frame.
    pub log_odds_hit: f32,
    /// Log-odds added to a cell seen as floor (and not hit) in a frame; negative.
    pub log_odds_miss: f32,
    /// Clamp of the log-odds (lower).
    pub log_odds_min: f32,
    /// Clamp of the log-odds (upper).
    pub log_odds_max: f32,
    /// Log-odds above which a cell reads 100 (occupied).
    pub occupied_threshold: f32,
    /// Log-odds below which a cell reads 0 (free).
    pub free_threshold: f32,
}

impl Default for GridConfig {
    fn default() -> Self {
        Self {
            resolution_m: 0.05,
            size_x_m: 10.0,
            size_y_m: 10.0,
            obstacle_min_height_m: 0.05,
            robot_height_m: 1.8,
            stride_px: 3,
            min_hits: 2,
            fusion: false,
            log_odds_hit: 0.85,
            log_odds_miss: -0.4,
            log_odds_min: -2.0,
            log_odds_max: 3.5,
            occupied_threshold: 0.5,
            free_threshold: -0.3,
        }
    }
}

impl GridConfig {
    /// Check value ranges.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_range("ground.grid.resolution_m", self.resolution_m, 0.005, 5.0)?;
        check_range("ground.grid.size_x_m", self.size_x_m, 0.1, 200.0)?;
        check_range("ground.grid.size_y_m", self.size_y_m, 0.1, 200.0)?;
        let cells = (self.size_x_m / self.resolution_m) * (self.size_y_m / self.resolution_m);
        check_range("ground.grid (cells)", cells, 1.0, 16.0e6)?;
        check_range(
            "ground.grid.obstacle_min_height_m",
            self.obstacle_min_height_m,
            0.0,
            5.0,
        )?;
        check_range(
            "ground.grid.robot_height_m",
            self.robot_height_m,
            0.01,
            10.0,
        )?;
        check_range("ground.grid.stride_px", self.stride_px, 1, 16)?;
        check_range("ground.grid.min_hits", self.min_hits, 1, 1_000_000)?;
        check_range("ground.grid.log_odds_hit", self.log_odds_hit, 0.0, 10.0)?;
        check_range("ground.grid.log_odds_miss", self.log_odds_miss, -10.0, 0.0)?;
        check_range("ground.grid.log_odds_min", self.log_odds_min, -50.0, 0.0)?;
        check_range("ground.grid.log_odds_max", self.log_odds_max, 0.0, 50.0)?;
        check_range(
            "ground.grid.occupied_threshold",
            self.occupied_threshold,
            0.0,
            50.0,
        )?;
        check_range(
            "ground.grid.free_threshold",
            self.free_threshold,
            -50.0,
            0.0,
        )?;
        Ok(())
    }

    /// Grid width (cells along x, forward).
    pub fn width_cells(&self) -> u32 {
        (self.size_x_m / self.resolution_m).round().max(1.0) as u32
    }

    /// Grid height (cells along y, left).
    pub fn height_cells(&self) -> u32 {
        (self.size_y_m / self.resolution_m).round().max(1.0) as u32
    }
}
