//! The synthetic RGB-D + IMU camera: ray-cast rooms with per-pixel ground truth, the embedded
//! default source and the known truth for the ground-plane tests.
//!
//! A seed fixes everything: the room (size, floor texture, furniture, tables, small low objects),
//! the camera's path and oscillation, the IMU biases and every noise sample, so the same seed and
//! configuration give bit-identical frames. Frames are rendered into the caller's [`Frame`] and a
//! [`Truth`] (labels per pixel, floor plane and attitude); nothing is allocated per frame once the
//! buffers have their size.
//!
//! Frames: the camera frame is x right, y down, z forward; the world frame (scene, poses) is z up
//! with the floor at z = 0. Units: metres, radians, m/s^2, rad/s; time stamps in ns. See
//! [`motion`] for the pitch / roll convention.

pub mod motion;
pub mod render;
pub mod scene;
pub mod texture;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use glam::Vec3;
use serde::{Deserialize, Serialize};

pub use motion::{attitude_from_gravity, gravity_in_camera, CameraPose, Trajectory};
pub use scene::{class, Object, ObjectKind, Scene};

use super::{Extrinsics, Frame, IngestError, Intrinsics, Next, Source, SourceInfo};
use crate::config::{check_range, ConfigError};
use crate::util::rng::Rng;
use render::{Renderer, SensorModel, Targets};
use texture::Texture;

/// Configuration section `[synthetic]` (see `deploy/mosts.toml` for the documented defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SyntheticConfig {
    /// Seed of the room, the motion and all noise.
    pub seed: u64,
    /// Image width, pixels (848 or 640 for the D455 modes; any size from 16 works).
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Horizontal field of view of the depth camera, degrees (D455: 87).
    pub hfov_deg: f32,
    /// Vertical field of view, degrees (D455: 58).
    pub vfov_deg: f32,
    /// Camera frame rate, Hz: sets the capture stamps (and the pacing when `paced`).
    pub fps: f32,
    /// Deliver frames at `fps` in wall-clock time (true) or as fast as possible (false).
    pub paced: bool,
    /// Number of frames before the stream ends (0 = endless).
    pub frames: u64,
    /// Metres per depth unit (D455: 0.001).
    pub depth_scale_m: f32,
    /// Minimum measurable depth, metres; closer surfaces read 0.
    pub min_range_m: f32,
    /// Maximum measurable depth, metres; farther surfaces read 0.
    pub max_range_m: f32,
    /// Depth noise RMS as a fraction of the distance at 4 m (grows with the distance squared).
    pub depth_rms_frac_at_4m: f32,
    /// Incidence angles beyond this (from the surface normal) give no depth, degrees.
    pub grazing_angle_deg: f32,
    /// Surfaces darker than this luminance (0..1) lose depth with probability `dark_dropout`.
    pub dark_luma: f32,
    /// Depth dropout probability on dark surfaces.
    pub dark_dropout: f32,
    /// Stereo baseline, metres: surfaces the second imager cannot see (left of near objects)
    /// get no depth (D455: 0.095; 0 = off).
    pub stereo_baseline_m: f32,
    /// Smallest room side, metres.
    pub room_size_min_m: f32,
    /// Largest room side, metres.
    pub room_size_max_m: f32,
    /// Ceiling height, metres.
    pub room_height_m: f32,
    /// Tables (a top on four legs) to place.
    pub table_count: usize,
    /// Other furniture (boxes, upright cylinders) to place.
    pub furniture_count: usize,
    /// Small low objects (flat boxes, cables, discs) to place.
    pub small_object_count: usize,
    /// Smallest small-object height, metres.
    pub small_object_min_m: f32,
    /// Largest small-object height, metres (under 0.05: they are "small" in the truth).
    pub small_object_max_m: f32,
    /// Free space kept between the camera's path and furniture, metres.
    pub path_clearance_m: f32,
    /// Lowest mean camera height above the floor, metres.
    pub camera_height_min_m: f32,
    /// Highest mean camera height above the floor, metres.
    pub camera_height_max_m: f32,
    /// Amplitude of the camera's vertical bob, metres.
    pub height_bob_m: f32,
    /// Largest |pitch| and |roll| of the oscillating camera, degrees.
    pub max_tilt_deg: f32,
    /// Fixed pitch of the camera on the robot, added to the oscillating pitch, degrees (positive:
    /// looking down; a steeply pitched camera without IMU is the ground stage's hardest case).
    pub mount_pitch_deg: f32,
    /// Main frequency of the ballbot-like tilt oscillation, Hz.
    pub tilt_freq_hz: f32,
    /// Driving speed along the path, m/s (0 = the camera stays in place).
    pub speed_mps: f32,
    /// IMU sample rate, Hz.
    pub imu_rate_hz: f32,
    /// Accelerometer white noise per sample (RMS), m/s^2.
    pub accel_noise_mps2: f32,
    /// Largest accelerometer bias per axis (drawn per seed), m/s^2.
    pub accel_bias_mps2: f32,
    /// Gyroscope white noise per sample (RMS), rad/s.
    pub gyro_noise_radps: f32,
    /// Largest gyroscope bias per axis (drawn per seed), rad/s.
    pub gyro_bias_radps: f32,
    /// Side of the baked floor texture, texels (3 mm each; a power of two).
    pub floor_texture_size: u32,
    /// Optional folder of PNG or JPEG textures (`DIR/*.png` and `DIR/<Class>/*.jpg`, any of
    /// `.png`, `.jpg`, `.jpeg`), empty = none.
    /// Unreadable files are reported and skipped.
    pub texture_dir: String,
    /// Probability that the floor uses an image texture when `texture_dir` has any.
    pub image_texture_probability: f32,
    /// Side of the floor area one image texture tile covers, metres.
    pub image_texture_tile_m: f32,
    /// Flat floor patches per room (rugs, mats, carpet areas, spills: zero height, another
    /// material; truth [`class::FLOOR_PATCH`]), placed on or near the camera's path; 0 = none.
    pub floor_patches_per_room: usize,
    /// Smallest floor-patch extent (its long side), metres.
    pub floor_patch_min_m: f32,
    /// Largest floor-patch extent, metres.
    pub floor_patch_max_m: f32,
}

impl Default for SyntheticConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            width: 848,
            height: 480,
            hfov_deg: 87.0,
            vfov_deg: 58.0,
            fps: 30.0,
            paced: true,
            frames: 0,
            depth_scale_m: 0.001,
            min_range_m: 0.4,
            max_range_m: 6.0,
            depth_rms_frac_at_4m: 0.02,
            grazing_angle_deg: 82.0,
            dark_luma: 0.08,
            dark_dropout: 0.7,
            stereo_baseline_m: 0.095,
            room_size_min_m: 4.0,
            room_size_max_m: 8.0,
            room_height_m: 2.6,
            table_count: 2,
            furniture_count: 4,
            small_object_count: 10,
            small_object_min_m: 0.005,
            small_object_max_m: 0.045,
            path_clearance_m: 0.5,
            camera_height_min_m: 0.2,
            camera_height_max_m: 1.0,
            height_bob_m: 0.01,
            max_tilt_deg: 20.0,
            mount_pitch_deg: 0.0,
            tilt_freq_hz: 0.8,
            speed_mps: 0.4,
            imu_rate_hz: 200.0,
            accel_noise_mps2: 0.02,
            accel_bias_mps2: 0.05,
            gyro_noise_radps: 0.003,
            gyro_bias_radps: 0.005,
            floor_texture_size: 1024,
            texture_dir: String::new(),
            image_texture_probability: 0.5,
            image_texture_tile_m: 0.6,
            floor_patches_per_room: 0,
            floor_patch_min_m: 0.3,
            floor_patch_max_m: 2.0,
        }
    }
}

impl SyntheticConfig {
    /// Check value ranges; the error names the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let f = |k: &str| format!("synthetic.{k}");
        check_range(&f("width"), self.width, 16, 4096)?;
        check_range(&f("height"), self.height, 16, 4096)?;
        check_range(&f("hfov_deg"), self.hfov_deg, 10.0, 170.0)?;
        check_range(&f("vfov_deg"), self.vfov_deg, 10.0, 170.0)?;
        check_range(&f("fps"), self.fps, 0.1, 1000.0)?;
        check_range(&f("depth_scale_m"), self.depth_scale_m, 1e-5, 0.1)?;
        check_range(&f("min_range_m"), self.min_range_m, 0.0, 10.0)?;
        check_range(&f("max_range_m"), self.max_range_m, self.min_range_m, 60.0)?;
        check_range(
            &f("depth_rms_frac_at_4m"),
            self.depth_rms_frac_at_4m,
            0.0,
            0.5,
        )?;
        check_range(&f("grazing_angle_deg"), self.grazing_angle_deg, 0.0, 90.0)?;
        check_range(&f("dark_luma"), self.dark_luma, 0.0, 1.0)?;
        check_range(&f("dark_dropout"), self.dark_dropout, 0.0, 1.0)?;
        check_range(&f("stereo_baseline_m"), self.stereo_baseline_m, 0.0, 0.5)?;
        check_range(&f("room_size_min_m"), self.room_size_min_m, 2.5, 50.0)?;
        check_range(
            &f("room_size_max_m"),
            self.room_size_max_m,
            self.room_size_min_m,
            50.0,
        )?;
        check_range(&f("room_height_m"), self.room_height_m, 1.5, 10.0)?;
        check_range(&f("table_count"), self.table_count, 0, 16)?;
        check_range(&f("furniture_count"), self.furniture_count, 0, 24)?;
        check_range(&f("small_object_count"), self.small_object_count, 0, 24)?;
        check_range(
            &f("small_object_min_m"),
            self.small_object_min_m,
            0.002,
            0.0499,
        )?;
        check_range(
            &f("small_object_max_m"),
            self.small_object_max_m,
            self.small_object_min_m,
            0.0499,
        )?;
        check_range(&f("path_clearance_m"), self.path_clearance_m, 0.0, 5.0)?;
        check_range(
            &f("camera_height_min_m"),
            self.camera_height_min_m,
            0.1,
            2.0,
        )?;
        check_range(
            &f("camera_height_max_m"),
            self.camera_height_max_m,
            self.camera_height_min_m,
            2.0_f32.min(self.room_height_m - 0.3),
        )?;
        check_range(&f("height_bob_m"), self.height_bob_m, 0.0, 0.1)?;
        check_range(&f("max_tilt_deg"), self.max_tilt_deg, 0.0, 45.0)?;
        check_range(&f("mount_pitch_deg"), self.mount_pitch_deg, -60.0, 60.0)?;
        check_range(&f("tilt_freq_hz"), self.tilt_freq_hz, 0.0, 10.0)?;
        check_range(&f("speed_mps"), self.speed_mps, 0.0, 3.0)?;
        check_range(&f("imu_rate_hz"), self.imu_rate_hz, 1.0, 2000.0)?;
        check_range(&f("accel_noise_mps2"), self.accel_noise_mps2, 0.0, 5.0)?;
        check_range(&f("accel_bias_mps2"), self.accel_bias_mps2, 0.0, 2.0)?;
        check_range(&f("gyro_noise_radps"), self.gyro_noise_radps, 0.0, 1.0)?;
        check_range(&f("gyro_bias_radps"), self.gyro_bias_radps, 0.0, 0.5)?;
        check_range(&f("floor_texture_size"), self.floor_texture_size, 64, 4096)?;
        if !self.floor_texture_size.is_power_of_two() {
            return Err(ConfigError::OutOfRange {
                field: f("floor_texture_size"),
                value: self.floor_texture_size.to_string(),
                expected: "a power of two".into(),
            });
        }
        check_range(
            &f("image_texture_probability"),
            self.image_texture_probability,
            0.0,
            1.0,
        )?;
        check_range(
            &f("image_texture_tile_m"),
            self.image_texture_tile_m,
            0.05,
            10.0,
        )?;
        check_range(
            &f("floor_patches_per_room"),
            self.floor_patches_per_room,
            0,
            16,
        )?;
        check_range(&f("floor_patch_min_m"), self.floor_patch_min_m, 0.05, 5.0)?;
        check_range(
            &f("floor_patch_max_m"),
            self.floor_patch_max_m,
            self.floor_patch_min_m,
            5.0,
        )?;
        Ok(())
    }

    /// Pinhole intrinsics for `width` x `height` and the fields of view (principal point at the
    /// image centre). With the defaults this equals [`Intrinsics::default`].
    pub fn intrinsics(&self) -> Intrinsics {
        let (cx, cy) = (self.width as f32 * 0.5, self.height as f32 * 0.5);
        Intrinsics {
            fx: cx / (self.hfov_deg * 0.5).to_radians().tan(),
            fy: cy / (self.vfov_deg * 0.5).to_radians().tan(),
            cx,
            cy,
            width: self.width,
            height: self.height,
        }
    }
}

/// A group per texture file: files of one subfolder (`DIR/<Class>/*.png`) share one, every file
/// directly in `dir` has its own.
fn texture_groups<'a>(
    dir: &std::path::Path,
    files: impl Iterator<Item = &'a std::path::Path>,
) -> Vec<usize> {
    let mut folders: Vec<&std::path::Path> = Vec::new();
    files
        .enumerate()
        .map(|(i, f)| match f.parent() {
            Some(p) if p != dir => match folders.iter().position(|&q| q == p) {
                Some(k) => k,
                None => {
                    folders.push(p);
                    folders.len() - 1
                }
            },
            _ => usize::MAX / 2 + i,
        })
        .collect()
}

/// The truth class of one pixel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TruthClass {
    /// Drivable floor with a depth measurement.
    Floor,
    /// Small low object (< 5 cm tall) with depth.
    SmallObject,
    /// Large obstacle (furniture, table top or leg) with depth.
    LargeObstacle,
    /// Wall, ceiling or other, with depth.
    WallOther,
    /// Flat floor patch of another material (floor geometrically, not drivable), with depth.
    FloorPatch,
    /// No depth measurement (whatever the surface).
    NoDepth,
}

impl TruthClass {
    /// Decode a label value (see [`class`]).
    pub fn from_label(label: u8) -> Self {
        if label & class::NO_DEPTH_FLAG != 0 {
            return Self::NoDepth;
        }
        match label {
            class::FLOOR => Self::Floor,
            class::SMALL_OBJECT => Self::SmallObject,
            class::LARGE_OBSTACLE => Self::LargeObstacle,
            class::FLOOR_PATCH => Self::FloorPatch,
            _ => Self::WallOther,
        }
    }
}

/// Ground truth of one synthetic frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Truth {
    /// Sequence number of the frame this truth belongs to.
    pub seq: u64,
    /// Its capture stamp, ns.
    pub capture_ns: u64,
    /// Label image width, pixels.
    pub width: u32,
    /// Label image height, pixels.
    pub height: u32,
    /// Per-pixel label, row-major: the surface class ([`class::FLOOR`], [`class::SMALL_OBJECT`],
    /// [`class::LARGE_OBSTACLE`], [`class::WALL_OTHER`], [`class::FLOOR_PATCH`]) or-ed with
    /// [`class::NO_DEPTH_FLAG`] where
    /// the depth image is 0. So `label == class::FLOOR` means "floor with depth".
    pub labels: Vec<u8>,
    /// Per-pixel object id: 0 for floor (floor patches included) / walls / ceiling, `1 + i` for
    /// `scene.objects[i]`
    /// (synthetic camera only; empty after a replay).
    pub instance: Vec<u8>,
    /// The floor's unit normal in the camera frame, pointing up (away from the floor).
    pub floor_normal: Vec3,
    /// The floor plane offset: `floor_normal . p + floor_d_m = 0` for floor points p (camera
    /// frame, metres); equals the camera height above the floor.
    pub floor_d_m: f32,
    /// Camera pitch, radians (positive = looking down; see [`motion`]).
    pub pitch_rad: f32,
    /// Camera roll, radians (positive = right side down).
    pub roll_rad: f32,
    /// Camera height above the floor, metres.
    pub height_m: f32,
    /// Camera pose in the world frame (synthetic camera only; default after a replay).
    pub pose: Option<CameraPose>,
}

impl Truth {
    /// Resize the label buffers (keeping their allocation when large enough).
    pub fn reshape(&mut self, width: u32, height: u32) {
        self.width = width;
        self.height = height;
        let n = width as usize * height as usize;
        self.labels.resize(n, 0);
        self.instance.resize(n, 0);
    }

    /// Class of pixel `i` (row-major index).
    pub fn class_at(&self, i: usize) -> TruthClass {
        TruthClass::from_label(self.labels.get(i).copied().unwrap_or(class::NO_DEPTH_FLAG))
    }

    /// Fill the plane and attitude fields from a pose.
    pub fn set_pose(&mut self, pose: &CameraPose) {
        self.floor_normal = -gravity_in_camera(pose.pitch_rad, pose.roll_rad);
        self.floor_d_m = pose.position.z;
        self.pitch_rad = pose.pitch_rad;
        self.roll_rad = pose.roll_rad;
        self.height_m = pose.position.z;
        self.pose = Some(*pose);
    }
}

/// First capture stamp of a synthetic stream, ns (IMU samples exist before it).
pub const START_NS: u64 = 1_000_000_000;

/// The synthetic camera (a [`Source`]).
pub struct SyntheticCamera {
    cfg: SyntheticConfig,
    info: SourceInfo,
    scene: Scene,
    trajectory: Trajectory,
    renderer: Renderer,
    sensor: SensorModel,
    frame_period_ns: u64,
    imu_period_ns: u64,
    seq: u64,
    truth: Truth,
    pace_start: Option<Instant>,
    skipped_textures: Vec<(PathBuf, String)>,
}

impl SyntheticCamera {
    /// Build the scene and trajectory for `cfg` (its `seed`). Textures from `cfg.texture_dir` that
    /// cannot be read are logged and skipped (see [`Self::skipped_textures`]).
    pub fn new(cfg: &SyntheticConfig) -> Result<Self, IngestError> {
        cfg.validate()?;
        let mut images = Vec::new();
        let mut groups = Vec::new();
        let mut skipped = Vec::new();
        if !cfg.texture_dir.is_empty() {
            let found = texture::load_image_textures(std::path::Path::new(&cfg.texture_dir));
            for (path, why) in &found.skipped {
                log::warn!("synthetic: skipping texture {}: {why}", path.display());
            }
            skipped = found.skipped;
            images = found
                .tiles
                .iter()
                .map(|(_, w, h, d)| Texture::from_rgb8(*w, *h, d, cfg.image_texture_tile_m))
                .collect();
            groups = texture_groups(
                std::path::Path::new(&cfg.texture_dir),
                found.tiles.iter().map(|t| t.0.as_path()),
            );
        }
        let scene = Scene::generate_grouped(cfg, cfg.seed, &images, &groups);
        let trajectory = Trajectory::new(cfg, &scene, cfg.seed);
        let intrinsics = cfg.intrinsics();
        let sensor = SensorModel::from_config(cfg);
        let mut truth = Truth::default();
        truth.reshape(cfg.width, cfg.height);
        Ok(Self {
            info: SourceInfo {
                name: format!("synthetic seed={}", cfg.seed),
                intrinsics,
                fps: cfg.fps,
                imu: super::ImuKind::AccelGyro,
            },
            renderer: Renderer::new(cfg.width, cfg.height),
            frame_period_ns: (1e9 / cfg.fps as f64).round() as u64,
            imu_period_ns: (1e9 / cfg.imu_rate_hz as f64).round() as u64,
            cfg: cfg.clone(),
            scene,
            trajectory,
            sensor,
            seq: 0,
            truth,
            pace_start: None,
            skipped_textures: skipped,
        })
    }

    /// The room being rendered.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The camera's trajectory (poses and ideal IMU readings over time).
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }

    /// The configuration this camera was built from.
    pub fn config(&self) -> &SyntheticConfig {
        &self.cfg
    }

    /// Image texture files that could not be read, with the reason.
    pub fn skipped_textures(&self) -> &[(PathBuf, String)] {
        &self.skipped_textures
    }

    /// Truth of the last frame delivered through [`Source::next_into`].
    pub fn truth(&self) -> &Truth {
        &self.truth
    }

    /// Capture stamp of frame `seq`, ns.
    pub fn capture_ns(&self, seq: u64) -> u64 {
        START_NS + seq * self.frame_period_ns
    }

    /// Time of frame `seq` on the trajectory, seconds.
    fn time_s(stamp_ns: u64) -> f64 {
        (stamp_ns as f64 - START_NS as f64) * 1e-9
    }

    /// The pose of frame `seq`.
    pub fn pose_of(&self, seq: u64) -> CameraPose {
        self.trajectory.pose(Self::time_s(self.capture_ns(seq)))
    }

    /// Render the next frame of the sequence (no pacing) into `frame` and its truth into `truth`.
    /// Returns [`Next::End`] once `frames` frames were produced (when `frames` > 0).
    pub fn render_into(
        &mut self,
        frame: &mut Frame,
        truth: &mut Truth,
    ) -> Result<Next, IngestError> {
        if self.cfg.frames > 0 && self.seq >= self.cfg.frames {
            return Ok(Next::End);
        }
        let pose = self.pose_of(self.seq);
        self.render_pose(&pose, false, frame, truth);
        Ok(Next::Frame)
    }

    /// Render the next frame (sequence number and stamps advance as usual) from a fixed `pose`
    /// instead of the trajectory; its IMU samples are those of a camera held still at `pose`.
    /// For tests that need a given height and tilt.
    pub fn render_at(&mut self, pose: &CameraPose, frame: &mut Frame, truth: &mut Truth) {
        self.render_pose(pose, true, frame, truth);
    }

    fn render_pose(
        &mut self,
        pose: &CameraPose,
        still: bool,
        frame: &mut Frame,
        truth: &mut Truth,
    ) {
        let seq = self.seq;
        let k = self.info.intrinsics;
        let capture_ns = self.capture_ns(seq);
        frame.seq = seq;
        frame.capture_ns = capture_ns;
        frame.intrinsics = k;
        frame.color_intrinsics = k;
        frame.color_from_depth = Extrinsics::IDENTITY;
        frame.color.reshape(k.width, k.height);
        frame.depth.reshape(k.width, k.height);
        frame.depth.scale_m = self.cfg.depth_scale_m;
        truth.reshape(k.width, k.height);
        truth.seq = seq;
        truth.capture_ns = capture_ns;
        truth.set_pose(pose);

        // IMU samples with stamps in (previous capture, this capture].
        frame.imu.clear();
        let prev_ns = capture_ns.saturating_sub(self.frame_period_ns);
        let first = prev_ns / self.imu_period_ns + 1;
        let last = capture_ns / self.imu_period_ns;
        for i in first..=last {
            let stamp = i * self.imu_period_ns;
            let s = if still {
                self.trajectory.imu_static(i, stamp, pose)
            } else {
                self.trajectory.imu_sample(i, stamp, Self::time_s(stamp))
            };
            frame.imu.push(s);
        }

        let mut rng = Rng::fork(self.cfg.seed ^ 0xDE97_0000, seq);
        self.renderer.render(
            &self.scene,
            pose,
            &k,
            &self.sensor,
            &mut rng,
            Targets {
                color: &mut frame.color.data,
                depth: &mut frame.depth.data,
                labels: &mut truth.labels,
                instance: &mut truth.instance,
            },
        );
        self.seq += 1;
    }
}

impl Source for SyntheticCamera {
    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn next_into(&mut self, frame: &mut Frame) -> Result<Next, IngestError> {
        if self.cfg.paced {
            let now = Instant::now();
            let start = *self.pace_start.get_or_insert(now);
            let due = start + Duration::from_nanos(self.seq * self.frame_period_ns);
            if due > now {
                std::thread::sleep(due - now);
            }
        }
        let mut truth = std::mem::take(&mut self.truth);
        let r = self.render_into(frame, &mut truth);
        self.truth = truth;
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn texture_groups_are_the_subfolders() {
        let dir = std::path::Path::new("tex");
        let files = [
            "tex/a.png",
            "tex/Wood/b.png",
            "tex/Wood/c.png",
            "tex/d.png",
            "tex/Rug/e.png",
        ]
        .map(std::path::PathBuf::from);
        let g = texture_groups(dir, files.iter().map(|p| p.as_path()));
        assert_eq!((g[1], g[2], g[4]), (0, 0, 1));
        assert!(g[0] != g[3] && g[0] > 1 && g[3] > 1);
    }

    #[test]
    fn default_intrinsics_equal_frame_default() {
        assert_eq!(
            SyntheticConfig::default().intrinsics(),
            Intrinsics::default()
        );
        SyntheticConfig::default()
            .validate()
            .expect("defaults valid");
    }
}
