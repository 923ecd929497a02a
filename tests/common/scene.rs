//! A small analytic RGB-D scene renderer for the ground-plane tests and benches: a floor, optional
//! walls, axis-aligned boxes (obstacles, table tops) seen by a pinhole camera with pitch and roll,
//! optional depth noise growing with z^2. Per-pixel truth labels.
//!
//! World frame = the levelled camera frame: origin at the camera, y down along gravity, the floor
//! at y = `camera_height_m`.
#![allow(dead_code)]

use glam::{Mat3, Vec3};
use mosts::ingest::{DepthImage, Frame, ImuSample, Intrinsics, RgbImage};
use mosts::util::rng::Rng;

/// Truth label: no hit.
pub const T_NONE: u8 = 0;
/// Truth label: floor.
pub const T_FLOOR: u8 = 1;
/// Truth label: wall.
pub const T_WALL: u8 = 2;
/// Truth label of box `i` is `T_BOX0 + i`.
pub const T_BOX0: u8 = 3;

/// An axis-aligned box in the world frame.
#[derive(Debug, Clone, Copy)]
pub struct Aabb {
    pub min: Vec3,
    pub max: Vec3,
    pub color: [u8; 3],
}

impl Aabb {
    /// A box standing on the floor: footprint centre (x, z), size (sx, sz), height `h`.
    pub fn on_floor(floor_y: f32, x: f32, z: f32, sx: f32, sz: f32, h: f32) -> Self {
        Self {
            min: Vec3::new(x - sx / 2.0, floor_y - h, z - sz / 2.0),
            max: Vec3::new(x + sx / 2.0, floor_y, z + sz / 2.0),
            color: [200, 40, 40],
        }
    }

    /// A horizontal slab (table top) with its top `top_h` above the floor.
    pub fn slab(floor_y: f32, x: f32, z: f32, sx: f32, sz: f32, top_h: f32) -> Self {
        Self {
            min: Vec3::new(x - sx / 2.0, floor_y - top_h, z - sz / 2.0),
            max: Vec3::new(x + sx / 2.0, floor_y - top_h + 0.03, z + sz / 2.0),
            color: [230, 230, 220],
        }
    }

    fn hit(&self, o: Vec3, d: Vec3) -> Option<f32> {
        let inv = Vec3::ONE / d;
        let t1 = (self.min - o) * inv;
        let t2 = (self.max - o) * inv;
        let tmin = t1.min(t2).max_element();
        let tmax = t1.max(t2).min_element();
        (tmax >= tmin.max(0.0) && tmin > 1e-4).then_some(tmin)
    }
}

/// A scene and its camera.
#[derive(Debug, Clone)]
pub struct Scene {
    pub intrinsics: Intrinsics,
    pub camera_height_m: f32,
    pub pitch_deg: f32,
    pub roll_deg: f32,
    /// Wall planes `z = value` (in front), if any.
    pub wall_z_m: Option<f32>,
    /// Wall plane `x = value` (to the side), if any.
    pub wall_x_m: Option<f32>,
    pub boxes: Vec<Aabb>,
    /// Depth noise: sigma = coefficient * z^2 (0.005 gives 2% RMS at 4 m).
    pub noise_per_m2: f32,
    /// Beyond this range: no depth.
    pub max_range_m: f32,
    pub seed: u64,
}

/// A rendered frame with truth.
pub struct Rendered {
    pub frame: Frame,
    pub truth: Vec<u8>,
    /// True height of each pixel's point above the floor, metres (NaN: no hit).
    pub truth_height: Vec<f32>,
    /// Gravity direction in the camera frame (unit, down).
    pub gravity: Vec3,
}

impl Scene {
    pub fn new(
        intrinsics: Intrinsics,
        camera_height_m: f32,
        pitch_deg: f32,
        roll_deg: f32,
    ) -> Self {
        Self {
            intrinsics,
            camera_height_m,
            pitch_deg,
            roll_deg,
            wall_z_m: None,
            wall_x_m: None,
            boxes: Vec::new(),
            noise_per_m2: 0.0,
            max_range_m: 8.0,
            seed: 1,
        }
    }

    /// `levelled_from_camera` of the camera: pitch down about x, then roll about z.
    pub fn world_from_camera(&self) -> Mat3 {
        Mat3::from_rotation_x(-self.pitch_deg.to_radians())
            * Mat3::from_rotation_z(self.roll_deg.to_radians())
    }

    /// The true floor plane in the camera frame: (normal up, d = camera height).
    pub fn floor_normal_camera(&self) -> Vec3 {
        self.world_from_camera().transpose() * Vec3::new(0.0, -1.0, 0.0)
    }

    pub fn render(&self) -> Rendered {
        let k = self.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let r = self.world_from_camera();
        let mut depth = DepthImage::new(k.width, k.height, 0.001);
        let mut color = RgbImage::new(k.width, k.height);
        let mut truth = vec![T_NONE; w * h];
        let mut truth_height = vec![f32::NAN; w * h];
        let mut rng = Rng::new(self.seed);
        let fy = self.camera_height_m;
        for v in 0..h {
            for u in 0..w {
                let rc = Vec3::new((u as f32 - k.cx) / k.fx, (v as f32 - k.cy) / k.fy, 1.0);
                let d = r * rc;
                let mut best = f32::INFINITY;
                let mut lab = T_NONE;
                let mut col = [0u8; 3];
                if d.y > 1e-6 {
                    let t = fy / d.y;
                    if t < best {
                        best = t;
                        lab = T_FLOOR;
                        let p = d * t;
                        let tile = ((p.x * 4.0).floor() as i32 + (p.z * 4.0).floor() as i32) & 1;
                        col = if tile == 0 {
                            [150, 110, 70]
                        } else {
                            [120, 85, 50]
                        };
                    }
                }
                if let Some(wz) = self.wall_z_m {
                    if d.z > 1e-6 {
                        let t = wz / d.z;
                        if t < best && (d * t).y < fy {
                            best = t;
                            lab = T_WALL;
                            col = [180, 180, 190];
                        }
                    }
                }
                if let Some(wx) = self.wall_x_m {
                    if d.x.abs() > 1e-6 && d.x.signum() == wx.signum() {
                        let t = wx / d.x;
                        if t < best && (d * t).y < fy {
                            best = t;
                            lab = T_WALL;
                            col = [170, 175, 190];
                        }
                    }
                }
                for (i, b) in self.boxes.iter().enumerate() {
                    if let Some(t) = b.hit(Vec3::ZERO, d) {
                        if t < best {
                            best = t;
                            lab = T_BOX0 + i as u8;
                            col = b.color;
                        }
                    }
                }
                // rc.z = 1, so the ray parameter is the camera z (depth).
                let mut z = best;
                if z.is_finite() && self.noise_per_m2 > 0.0 {
                    z += self.noise_per_m2 * z * z * rng.normal();
                }
                let i = v * w + u;
                if z.is_finite() && z > 0.1 && z < self.max_range_m {
                    depth.data[i] = (z * 1000.0).round().clamp(1.0, 65535.0) as u16;
                    truth[i] = lab;
                    truth_height[i] = fy - (d * best).y;
                    color.data[i * 3..i * 3 + 3].copy_from_slice(&col);
                } else {
                    truth[i] = T_NONE;
                }
            }
        }
        let gravity = r.transpose() * Vec3::Y;
        let frame = Frame {
            seq: self.seed,
            capture_ns: 1_000_000_000,
            color,
            depth,
            intrinsics: k,
            color_intrinsics: k,
            ..Frame::default()
        };
        Rendered {
            frame,
            truth,
            truth_height,
            gravity,
        }
    }
}

/// IMU samples at rest for `gravity` (camera frame, unit), ending at `end_ns`, 200 Hz.
pub fn imu_at_rest(gravity: Vec3, end_ns: u64, n: usize) -> Vec<ImuSample> {
    (0..n)
        .map(|i| ImuSample {
            stamp_ns: end_ns - (n - 1 - i) as u64 * 5_000_000,
            accel_mps2: -9.80665 * gravity,
            gyro_radps: Vec3::ZERO,
        })
        .collect()
}

/// D455 depth at 848x480.
pub fn d455_848() -> Intrinsics {
    Intrinsics::default()
}

/// D455 depth at 640x480 (same field of view).
pub fn d455_640() -> Intrinsics {
    let d = Intrinsics::default();
    Intrinsics {
        fx: d.fx * 640.0 / 848.0,
        fy: d.fy,
        cx: 320.0,
        cy: 240.0,
        width: 640,
        height: 480,
    }
}

/// A floor with a few obstacles of 5-40 cm in front of the camera.
pub fn cluttered(k: Intrinsics, height: f32, pitch: f32, roll: f32, seed: u64) -> Scene {
    let mut s = Scene::new(k, height, pitch, roll);
    s.seed = seed;
    s.noise_per_m2 = 0.005;
    let mut rng = Rng::new(seed ^ 0x5eed);
    let fy = height;
    let heights = [0.05, 0.08, 0.15, 0.4];
    for (i, &bh) in heights.iter().enumerate() {
        let x = -1.0 + 0.65 * i as f32 + rng.range_f32(-0.1, 0.1);
        let z = rng.range_f32(1.8, 3.0);
        s.boxes.push(Aabb::on_floor(fy, x, z, 0.25, 0.25, bh));
    }
    s.wall_z_m = Some(6.0);
    s
}
