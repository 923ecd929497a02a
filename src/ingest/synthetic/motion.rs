//! Camera motion of the synthetic camera (a ballbot-like robot driving a loop through the room) and
//! the IMU stream it produces.
//!
//! Attitude convention (shared with the truth and the ground stage): `pitch` is the angle of the
//! camera's forward axis (z) below the horizontal (positive = looking down); `roll` is the rotation
//! about the forward axis, positive when the camera's x axis (right) dips below the horizontal.
//! With these, the unit gravity direction in the camera frame (x right, y down, z forward) is
//! `(sin roll cos pitch, cos roll cos pitch, sin pitch)`, the floor's upward normal is its negative,
//! and a resting accelerometer reads `-9.80665 *` that vector (specific force, pointing up).
//!
//! The motion is analytic (an ellipse in the floor plane, a sinusoidal height bob, pitch and roll
//! as sums of two sinusoids of ballbot-like frequencies), so accelerations are exact; body rates
//! come from a central difference of the orientation over 0.1 ms in f64.

use glam::{DMat3, DQuat, DVec3, Mat3, Vec3};

use super::scene::Scene;
use super::SyntheticConfig;
use crate::ingest::ImuSample;
use crate::util::rng::Rng;

/// Standard gravity, m/s^2.
pub const GRAVITY_MPS2: f64 = 9.80665;

/// A camera pose in the world frame (z up, floor at z = 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPose {
    /// Camera centre, metres (z is the height above the floor).
    pub position: Vec3,
    /// Heading of the forward axis about world z, radians (0 = along world +x).
    pub yaw_rad: f32,
    /// Forward axis below the horizontal, radians (positive = looking down).
    pub pitch_rad: f32,
    /// Rotation about the forward axis, radians (positive = right side down).
    pub roll_rad: f32,
}

/// `world_from_camera` rotation (columns: camera x, y, z axes in world coordinates), in f64.
pub fn world_from_camera_f64(yaw: f64, pitch: f64, roll: f64) -> DMat3 {
    let fwd0 = DVec3::new(yaw.cos(), yaw.sin(), 0.0);
    let down0 = DVec3::new(0.0, 0.0, -1.0);
    let right0 = DVec3::new(yaw.sin(), -yaw.cos(), 0.0);
    let (sp, cp) = pitch.sin_cos();
    let (sr, cr) = roll.sin_cos();
    let fwd = fwd0 * cp + down0 * sp;
    let down1 = -fwd0 * sp + down0 * cp;
    let right = right0 * cr + down1 * sr;
    let down = -right0 * sr + down1 * cr;
    DMat3::from_cols(right, down, fwd)
}

impl CameraPose {
    /// `world_from_camera` rotation.
    pub fn world_from_camera(&self) -> Mat3 {
        world_from_camera_f64(
            self.yaw_rad as f64,
            self.pitch_rad as f64,
            self.roll_rad as f64,
        )
        .as_mat3()
    }
}

/// Unit gravity direction in the camera frame for a pitch and roll (see the module docs).
pub fn gravity_in_camera(pitch_rad: f32, roll_rad: f32) -> Vec3 {
    let (sp, cp) = pitch_rad.sin_cos();
    let (sr, cr) = roll_rad.sin_cos();
    Vec3::new(sr * cp, cr * cp, sp)
}

/// Pitch and roll (radians) from a gravity direction (any length) in the camera frame; the inverse
/// of [`gravity_in_camera`].
pub fn attitude_from_gravity(g: Vec3) -> (f32, f32) {
    let g = g.normalize_or_zero();
    (g.z.clamp(-1.0, 1.0).asin(), g.x.atan2(g.y))
}

/// One sinusoid.
#[derive(Debug, Clone, Copy)]
struct Wave {
    amp: f64,
    omega: f64,
    phase: f64,
}

impl Wave {
    fn draw(rng: &mut Rng, amp: f64, freq_hz: f64) -> Self {
        Self {
            amp,
            omega: std::f64::consts::TAU * freq_hz,
            phase: rng.f64() * std::f64::consts::TAU,
        }
    }
    fn at(&self, t: f64) -> f64 {
        self.amp * (self.omega * t + self.phase).sin()
    }
    fn accel(&self, t: f64) -> f64 {
        -self.amp * self.omega * self.omega * (self.omega * t + self.phase).sin()
    }
}

/// The seeded trajectory of one synthetic run.
#[derive(Debug, Clone)]
pub struct Trajectory {
    center: DVec3,
    radii: DVec3,
    theta0: f64,
    omega_path: f64,
    height0: f64,
    bob: Wave,
    yaw0: f64,
    yaw_wobble: Wave,
    pitch0: f64,
    mount_pitch: f64,
    pitch: [Wave; 2],
    roll: [Wave; 2],
    accel_bias: DVec3,
    gyro_bias: DVec3,
    accel_noise: f64,
    gyro_noise: f64,
    seed: u64,
}

impl Trajectory {
    /// Draw a trajectory for `scene` from the configuration and seed.
    pub fn new(cfg: &SyntheticConfig, scene: &Scene, seed: u64) -> Self {
        let mut rng = Rng::fork(seed, 0x7A7E);
        let max_tilt = (cfg.max_tilt_deg as f64).to_radians();
        let f = cfg.tilt_freq_hz as f64;
        let radii = DVec3::new(scene.path_radii.x as f64, scene.path_radii.y as f64, 0.0);
        let mean_r = 0.5 * (radii.x + radii.y);
        let dir = if rng.chance(0.5) { 1.0 } else { -1.0 };
        let omega_path = dir * cfg.speed_mps as f64 / mean_r.max(0.1);
        let height0 = rng.range_f32(cfg.camera_height_min_m, cfg.camera_height_max_m) as f64;
        let bob_amp = (cfg.height_bob_m as f64).min((height0 - 0.05).max(0.0));
        // Mean pitch slightly down on average; oscillation amplitudes keep |pitch|, |roll| <= max.
        let pitch0 = max_tilt * rng.range_f32(-0.2, 0.5) as f64;
        let room = (max_tilt - pitch0.abs()).max(0.0);
        let p1 = room * rng.range_f32(0.3, 0.75) as f64;
        let p2 = (room - p1) * rng.range_f32(0.1, 0.4) as f64;
        let r1 = max_tilt * rng.range_f32(0.3, 0.75) as f64;
        let r2 = (max_tilt - r1) * rng.range_f32(0.1, 0.4) as f64;
        let fr = |rng: &mut Rng, k: f64| f * k * rng.range_f32(0.7, 1.3) as f64;
        let (fp1, fp2) = (fr(&mut rng, 1.0), fr(&mut rng, 2.1));
        let (fr1, fr2) = (fr(&mut rng, 1.1), fr(&mut rng, 2.3));
        let pitch = [Wave::draw(&mut rng, p1, fp1), Wave::draw(&mut rng, p2, fp2)];
        let roll = [Wave::draw(&mut rng, r1, fr1), Wave::draw(&mut rng, r2, fr2)];
        let bias = |rng: &mut Rng, b: f32| {
            DVec3::new(
                rng.range_f32(-b, b) as f64,
                rng.range_f32(-b, b) as f64,
                rng.range_f32(-b, b) as f64,
            )
        };
        let accel_bias = bias(&mut rng, cfg.accel_bias_mps2);
        let gyro_bias = bias(&mut rng, cfg.gyro_bias_radps);
        let wobble_amp = if cfg.speed_mps > 0.0 {
            rng.range_f32(0.1, 0.45) as f64
        } else {
            0.0
        };
        Self {
            center: DVec3::new(scene.path_center.x as f64, scene.path_center.y as f64, 0.0),
            radii,
            theta0: rng.f64() * std::f64::consts::TAU,
            omega_path,
            height0,
            bob: Wave::draw(&mut rng, bob_amp, 0.4),
            yaw0: rng.f64() * std::f64::consts::TAU,
            yaw_wobble: Wave::draw(&mut rng, wobble_amp, 0.1),
            pitch0,
            mount_pitch: (cfg.mount_pitch_deg as f64).to_radians(),
            pitch,
            roll,
            accel_bias,
            gyro_bias,
            accel_noise: cfg.accel_noise_mps2 as f64,
            gyro_noise: cfg.gyro_noise_radps as f64,
            seed,
        }
    }

    /// Position, yaw, pitch, roll at time `t` seconds (f64).
    fn state(&self, t: f64) -> (DVec3, f64, f64, f64) {
        let th = self.theta0 + self.omega_path * t;
        let pos = self.center
            + DVec3::new(self.radii.x * th.cos(), self.radii.y * th.sin(), 0.0)
            + DVec3::new(0.0, 0.0, self.height0 + self.bob.at(t));
        let heading = if self.omega_path != 0.0 {
            let v = self.omega_path
                * DVec3::new(-self.radii.x * th.sin(), self.radii.y * th.cos(), 0.0);
            v.y.atan2(v.x)
        } else {
            self.yaw0
        };
        let yaw = heading + self.yaw_wobble.at(t);
        let pitch = self.mount_pitch + self.pitch0 + self.pitch[0].at(t) + self.pitch[1].at(t);
        let roll = self.roll[0].at(t) + self.roll[1].at(t);
        (pos, yaw, pitch, roll)
    }

    /// The camera pose at time `t` seconds.
    pub fn pose(&self, t: f64) -> CameraPose {
        let (p, yaw, pitch, roll) = self.state(t);
        CameraPose {
            position: p.as_vec3(),
            yaw_rad: yaw as f32,
            pitch_rad: pitch as f32,
            roll_rad: roll as f32,
        }
    }

    /// Exact (noise-free) IMU reading at `t`: specific force and body rate in the camera frame.
    pub fn imu_ideal(&self, t: f64) -> (DVec3, DVec3) {
        let th = self.theta0 + self.omega_path * t;
        let w2 = self.omega_path * self.omega_path;
        let accel = DVec3::new(
            -w2 * self.radii.x * th.cos(),
            -w2 * self.radii.y * th.sin(),
            self.bob.accel(t),
        );
        let (_, yaw, pitch, roll) = self.state(t);
        let r = world_from_camera_f64(yaw, pitch, roll);
        let f_world = accel + DVec3::new(0.0, 0.0, GRAVITY_MPS2);
        let f_cam = r.transpose() * f_world;
        let h = 1e-4;
        let (_, y0, p0, r0) = self.state(t - h);
        let (_, y1, p1, r1) = self.state(t + h);
        let ra = world_from_camera_f64(y0, p0, r0);
        let rb = world_from_camera_f64(y1, p1, r1);
        let rel = DQuat::from_mat3(&(ra.transpose() * rb));
        let (axis, angle) = rel.to_axis_angle();
        let gyro = if angle.abs() < 1e-15 {
            DVec3::ZERO
        } else {
            axis * (angle / (2.0 * h))
        };
        (f_cam, gyro)
    }

    /// The IMU sample stamped `stamp_ns`, at time `t` seconds, index `k` of the stream (noise and
    /// bias included; the noise of sample `k` depends only on the seed and `k`).
    pub fn imu_sample(&self, k: u64, stamp_ns: u64, t: f64) -> ImuSample {
        let (f, w) = self.imu_ideal(t);
        self.noisy(k, stamp_ns, f, w)
    }

    /// A sample of a camera held still at `pose` (gravity only).
    pub fn imu_static(&self, k: u64, stamp_ns: u64, pose: &CameraPose) -> ImuSample {
        let g = gravity_in_camera(pose.pitch_rad, pose.roll_rad).as_dvec3();
        self.noisy(k, stamp_ns, -g * GRAVITY_MPS2, DVec3::ZERO)
    }

    fn noisy(&self, k: u64, stamp_ns: u64, f: DVec3, w: DVec3) -> ImuSample {
        let mut rng = Rng::fork(self.seed ^ 0x1A0_1A0, k);
        let mut n3 = |s: f64| {
            DVec3::new(
                rng.normal() as f64 * s,
                rng.normal() as f64 * s,
                rng.normal() as f64 * s,
            )
        };
        let a = f + self.accel_bias + n3(self.accel_noise);
        let g = w + self.gyro_bias + n3(self.gyro_noise);
        ImuSample {
            stamp_ns,
            accel_mps2: a.as_vec3(),
            gyro_radps: g.as_vec3(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gravity_convention_round_trips() {
        for &(p, r) in &[(0.0f32, 0.0f32), (0.3, -0.2), (-0.1, 0.34)] {
            let g = gravity_in_camera(p, r);
            let m = world_from_camera_f64(0.7, p as f64, r as f64).as_mat3();
            // World down expressed in the camera frame.
            let down_cam = m.transpose() * Vec3::new(0.0, 0.0, -1.0);
            assert!((down_cam - g).length() < 1e-5, "{down_cam} vs {g}");
            let (p2, r2) = attitude_from_gravity(g * 9.8);
            assert!((p2 - p).abs() < 1e-5 && (r2 - r).abs() < 1e-5);
        }
        let m = world_from_camera_f64(0.0, 0.0, 0.0);
        assert!((m.determinant() - 1.0).abs() < 1e-12);
    }
}
