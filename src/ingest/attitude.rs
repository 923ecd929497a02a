//! IMU attitude: the gravity direction (hence pitch and roll) of the camera, from the accelerometer
//! fused with the gyroscope by a Mahony-style complementary filter on the gravity vector.
//!
//! Inputs: [`ImuSample`]s in the camera frame (x right, y down, z forward): specific force in m/s^2
//! (at rest it points *up*, away from the floor) and angular rate in rad/s, monotonic stamps in ns.
//! Output: the unit gravity direction `g` (pointing down) in the camera frame, and the rotation
//! `levelled_from_camera` that takes `g` to `+y` with no rotation about the vertical.
//!
//! The filter: the gyroscope propagates `g` (`dg/dt = g x w`, a world-fixed vector seen from a
//! rotating body); the accelerometer's down direction `g_m = -a/|a|` pulls it back through the
//! correction rate `kp * w_a * (g_m x g)` plus an integral term `ki * w_a * (g_m x g)` that learns
//! the gyroscope bias. The accelerometer weight `w_a = max(0, 1 - ||a| - g0| / accel_gate_mps2)`
//! fades the correction out while the robot accelerates (a balancing robot leans to accelerate: its
//! accelerometer then reads gravity plus the lean acceleration, and trusting it would tilt the
//! levelled frame by the lean). Without correction the gyroscope carries the estimate; drift is
//! slow (bias learned while still), corrections resume as soon as `|a|` is near `g0` again.
//!
//! Sources without a gyroscope (TUM RGB-D's Kinect: [`super::ImuKind::AccelOnly`]) switch the
//! filter to accelerometer-only mode ([`AttitudeFilter::set_gyro_available`]): a zero rate read as
//! "not rotating" would let the estimate lag a turning camera by seconds (time constant `1/kp`)
//! and teach the bias integrator the rotation. Instead the estimate follows the gated
//! accelerometer through a first-order low-pass of time constant `1 / accel_only_kp` (no bias to
//! learn), and restarts from the measurement after a gap longer than `max_gap_ms` (nothing carried
//! it across). While the robot accelerates (weight 0) it holds its value.

use glam::{Mat3, Quat, Vec3};
use serde::{Deserialize, Serialize};

use super::ImuSample;
use crate::config::{check_range, ConfigError};

/// Configuration section `[attitude]` (see `deploy/mosts.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AttitudeConfig {
    /// Proportional gain of the accelerometer correction, 1/s (time constant about 1/kp seconds).
    pub kp: f32,
    /// Integral gain (gyroscope bias learning), 1/s^2.
    pub ki: f32,
    /// The accelerometer is trusted fully at `|a| = gravity_mps2` and not at all once `|a|` is this
    /// far from it, m/s^2.
    pub accel_gate_mps2: f32,
    /// Local gravity, m/s^2.
    pub gravity_mps2: f32,
    /// A frame whose newest IMU sample is older than this is flagged "IMU stale", milliseconds.
    pub stale_after_ms: f32,
    /// Gaps between samples longer than this are not integrated (a dropped stream), milliseconds.
    pub max_gap_ms: f32,
    /// Correction gain when the source has no gyroscope, 1/s: the estimate low-passes the gated
    /// accelerometer with time constant `1 / accel_only_kp` seconds.
    pub accel_only_kp: f32,
}

impl Default for AttitudeConfig {
    fn default() -> Self {
        Self {
            kp: 0.5,
            ki: 0.02,
            accel_gate_mps2: 0.5,
            gravity_mps2: 9.80665,
            stale_after_ms: 100.0,
            max_gap_ms: 50.0,
            accel_only_kp: 5.0,
        }
    }
}

impl AttitudeConfig {
    /// Check value ranges.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_range("attitude.kp", self.kp, 0.0, 100.0)?;
        check_range("attitude.ki", self.ki, 0.0, 100.0)?;
        check_range(
            "attitude.accel_gate_mps2",
            self.accel_gate_mps2,
            0.01,
            100.0,
        )?;
        check_range("attitude.gravity_mps2", self.gravity_mps2, 1.0, 20.0)?;
        check_range(
            "attitude.stale_after_ms",
            self.stale_after_ms,
            1.0,
            60_000.0,
        )?;
        check_range("attitude.max_gap_ms", self.max_gap_ms, 0.1, 10_000.0)?;
        check_range("attitude.accel_only_kp", self.accel_only_kp, 0.01, 1000.0)?;
        Ok(())
    }
}

/// How current the estimate is for a given time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AttitudeState {
    /// No usable IMU sample yet.
    Missing,
    /// The newest sample is older than `stale_after_ms`.
    Stale,
    /// Up to date.
    Fresh,
}

/// The filter state. `update` is allocation-free.
#[derive(Debug, Clone)]
pub struct AttitudeFilter {
    cfg: AttitudeConfig,
    gravity_dir: Vec3,
    bias_correction: Vec3,
    last_ns: Option<u64>,
    initialised: bool,
    gyro: bool,
}

impl AttitudeFilter {
    /// A filter that has seen nothing.
    pub fn new(cfg: AttitudeConfig) -> Self {
        Self {
            cfg,
            gravity_dir: Vec3::Y,
            bias_correction: Vec3::ZERO,
            last_ns: None,
            initialised: false,
            gyro: true,
        }
    }

    /// Whether the samples' `gyro_radps` are measurements (default) or meaningless zeros of a
    /// source without a gyroscope (accelerometer-only mode, see the module docs).
    pub fn set_gyro_available(&mut self, available: bool) {
        self.gyro = available;
    }

    /// Whether the filter integrates the gyroscope.
    pub fn gyro_available(&self) -> bool {
        self.gyro
    }

    /// Forget everything (e.g. after a replay restarts); the gyroscope setting stays.
    pub fn reset(&mut self) {
        let gyro = self.gyro;
        *self = Self::new(self.cfg.clone());
        self.gyro = gyro;
    }

    /// Feed samples, oldest first.
    pub fn update_all(&mut self, samples: &[ImuSample]) {
        for s in samples {
            self.update(s);
        }
    }

    /// Feed one sample.
    pub fn update(&mut self, s: &ImuSample) {
        let a = s.accel_mps2;
        let w = s.gyro_radps;
        if !a.is_finite() || !w.is_finite() {
            return;
        }
        let a_len = a.length();
        let weight = if a_len > 1e-3 {
            (1.0 - (a_len - self.cfg.gravity_mps2).abs() / self.cfg.accel_gate_mps2).max(0.0)
        } else {
            0.0
        };
        let g_meas = if a_len > 1e-3 { -a / a_len } else { Vec3::ZERO };
        if !self.initialised {
            if weight > 0.0 {
                self.gravity_dir = g_meas;
                self.initialised = true;
                self.last_ns = Some(s.stamp_ns);
            }
            return;
        }
        let dt = match self.last_ns {
            Some(t) if s.stamp_ns > t => (s.stamp_ns - t) as f32 * 1e-9,
            _ => 0.0,
        };
        self.last_ns = Some(self.last_ns.map_or(s.stamp_ns, |t| t.max(s.stamp_ns)));
        if !self.gyro {
            self.update_accel_only(g_meas, weight, dt);
            return;
        }
        if dt <= 0.0 || dt * 1e3 > self.cfg.max_gap_ms {
            return;
        }
        let v = self.gravity_dir;
        let err = if weight > 0.0 {
            g_meas.cross(v) * weight
        } else {
            Vec3::ZERO
        };
        self.bias_correction += self.cfg.ki * err * dt;
        let omega = w + self.bias_correction + self.cfg.kp * err;
        let next = v + v.cross(omega) * dt;
        self.gravity_dir = next.normalize_or(v);
    }

    /// Accelerometer-only step: low-pass towards the gated measurement; after a gap, restart from
    /// it (no gyroscope carried the estimate across).
    fn update_accel_only(&mut self, g_meas: Vec3, weight: f32, dt: f32) {
        if weight <= 0.0 || dt <= 0.0 {
            return;
        }
        if dt * 1e3 > self.cfg.max_gap_ms {
            self.gravity_dir = g_meas;
            return;
        }
        let v = self.gravity_dir;
        // The same correction rate as the fused filter, with the accelerometer-only gain; the
        // step is capped at the whole error so a large gain times a long dt cannot overshoot.
        let omega = (self.cfg.accel_only_kp * dt).min(1.0) * weight * g_meas.cross(v);
        self.gravity_dir = (v + v.cross(omega)).normalize_or(v);
    }

    /// The gravity direction (unit, pointing down) in the camera frame, once initialised.
    pub fn gravity_dir(&self) -> Option<Vec3> {
        self.initialised.then_some(self.gravity_dir)
    }

    /// Whether the estimate is usable at `now_ns` (a frame's capture stamp).
    pub fn state(&self, now_ns: u64) -> AttitudeState {
        match (self.initialised, self.last_ns) {
            (true, Some(t)) => {
                let age_ms = now_ns.saturating_sub(t) as f32 * 1e-6;
                if age_ms > self.cfg.stale_after_ms {
                    AttitudeState::Stale
                } else {
                    AttitudeState::Fresh
                }
            }
            _ => AttitudeState::Missing,
        }
    }
}

/// The rotation `levelled_from_camera` taking the gravity direction `g` (camera frame) to `+y`,
/// the smallest such rotation (its axis is horizontal, so it adds no yaw).
pub fn levelled_from_camera(g: Vec3) -> Mat3 {
    let g = g.normalize_or(Vec3::Y);
    Mat3::from_quat(Quat::from_rotation_arc(g, Vec3::Y))
}

/// Pitch and roll of the camera in degrees for a gravity direction `g` in the camera frame.
/// Pitch is positive when the camera looks down, roll positive when its right side is lower.
pub fn pitch_roll_deg(g: Vec3) -> (f32, f32) {
    let g = g.normalize_or(Vec3::Y);
    let pitch = g.z.clamp(-1.0, 1.0).asin().to_degrees();
    let roll = g.x.atan2(g.y).to_degrees();
    (pitch, roll)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::util::rng::Rng;

    fn tilted_gravity(pitch_deg: f32) -> Vec3 {
        let p = pitch_deg.to_radians();
        Vec3::new(0.0, p.cos(), p.sin())
    }

    #[test]
    fn levelling_maps_gravity_to_y() {
        let g = Vec3::new(0.2, 0.9, 0.3).normalize();
        let r = levelled_from_camera(g);
        assert!((r * g - Vec3::Y).length() < 1e-5);
        let (p, _) = pitch_roll_deg(tilted_gravity(15.0));
        assert!((p - 15.0).abs() < 1e-3);
    }

    #[test]
    fn converges_at_rest_and_rejects_lean_acceleration() {
        let cfg = AttitudeConfig::default();
        let mut f = AttitudeFilter::new(cfg.clone());
        assert_eq!(f.state(0), AttitudeState::Missing);
        let g0 = cfg.gravity_mps2;
        let truth = tilted_gravity(10.0);
        let mut rng = Rng::new(5);
        let mut t = 0u64;
        // Start wrong (first sample level), then see the true attitude with noise for 10 s.
        f.update(&ImuSample {
            stamp_ns: t,
            accel_mps2: -g0 * Vec3::Y,
            gyro_radps: Vec3::ZERO,
        });
        for _ in 0..2000 {
            t += 5_000_000;
            let noise = Vec3::new(rng.normal(), rng.normal(), rng.normal()) * 0.05;
            f.update(&ImuSample {
                stamp_ns: t,
                accel_mps2: -g0 * truth + noise,
                gyro_radps: Vec3::new(0.01, 0.0, 0.0), // a constant bias
            });
        }
        let est = f.gravity_dir().expect("initialised");
        assert!(est.angle_between(truth).to_degrees() < 0.5, "{est}");
        assert_eq!(f.state(t + 50_000_000), AttitudeState::Fresh);
        assert_eq!(f.state(t + 500_000_000), AttitudeState::Stale);
        // A 3 m/s^2 horizontal forward acceleration for 1 s (the robot leans into it): |a| is
        // then sqrt(g^2 + 9) = 10.25 m/s^2, so the gate keeps the weight near 0.1 and the attitude
        // within 1.5 degrees; an ungated filter tilts by several degrees towards
        // atan(3/9.8) = 17 degrees.
        let fwd_h = Vec3::new(0.0, -truth.z, truth.y); // horizontal, forward
        let lean = |f: &mut AttitudeFilter, mut t: u64| {
            for _ in 0..200 {
                t += 5_000_000;
                f.update(&ImuSample {
                    stamp_ns: t,
                    accel_mps2: -g0 * truth + 3.0 * fwd_h,
                    gyro_radps: Vec3::new(0.01, 0.0, 0.0),
                });
            }
            f.gravity_dir()
                .expect("initialised")
                .angle_between(truth)
                .to_degrees()
        };
        let mut ungated = f.clone();
        ungated.cfg.accel_gate_mps2 = 100.0;
        let err_gated = lean(&mut f, t);
        let err_ungated = lean(&mut ungated, t);
        assert!(err_gated < 1.5, "gated error {err_gated} deg");
        assert!(err_ungated > 4.0, "ungated error {err_ungated} deg");
    }

    /// The camera pitches down from level to 30 degrees in 1 s, then holds for 1.5 s; its IMU has
    /// no gyroscope (zero rate). The accelerometer-only mode follows within a degree; the fused
    /// filter, reading the zeros as "not rotating", still lags by several degrees.
    #[test]
    fn accel_only_mode_follows_a_turning_camera_without_gyro() {
        let cfg = AttitudeConfig::default();
        let g0 = cfg.gravity_mps2;
        let mut fused = AttitudeFilter::new(cfg.clone());
        let mut accel_only = AttitudeFilter::new(cfg);
        accel_only.set_gyro_available(false);
        assert!(!accel_only.gyro_available());
        let mut rng = Rng::new(3);
        let mut truth = tilted_gravity(0.0);
        for i in 0..=500u64 {
            let t_s = i as f32 * 0.005;
            truth = tilted_gravity(30.0 * t_s.min(1.0));
            let noise = Vec3::new(rng.normal(), rng.normal(), rng.normal()) * 0.05;
            let s = ImuSample {
                stamp_ns: i * 5_000_000,
                accel_mps2: -g0 * truth + noise,
                gyro_radps: Vec3::ZERO,
            };
            fused.update(&s);
            accel_only.update(&s);
        }
        let err = |f: &AttitudeFilter| {
            f.gravity_dir()
                .expect("initialised")
                .angle_between(truth)
                .to_degrees()
        };
        assert!(err(&accel_only) < 1.0, "accel-only {}", err(&accel_only));
        assert!(err(&fused) > 5.0, "fused {}", err(&fused));
        // A gap longer than max_gap_ms: the accel-only estimate restarts from the measurement.
        let level = tilted_gravity(0.0);
        accel_only.update(&ImuSample {
            stamp_ns: 10_000_000_000,
            accel_mps2: -g0 * level,
            gyro_radps: Vec3::ZERO,
        });
        let g = accel_only.gravity_dir().expect("initialised");
        assert!(g.angle_between(level).to_degrees() < 0.01, "{g}");
        accel_only.reset();
        assert!(!accel_only.gyro_available(), "reset keeps the mode");
    }

    #[test]
    fn gyro_tracks_rotation() {
        let mut f = AttitudeFilter::new(AttitudeConfig {
            kp: 0.0,
            ki: 0.0,
            ..AttitudeConfig::default()
        });
        let g0 = 9.80665;
        f.update(&ImuSample {
            stamp_ns: 0,
            accel_mps2: -g0 * Vec3::Y,
            gyro_radps: Vec3::ZERO,
        });
        // Pitch the camera down at 0.2 rad/s about its x axis for 1 s.
        let rate = 0.2f32;
        for i in 1..=200u64 {
            f.update(&ImuSample {
                stamp_ns: i * 5_000_000,
                accel_mps2: -g0 * Vec3::Y,
                gyro_radps: Vec3::new(rate, 0.0, 0.0),
            });
        }
        let (pitch, _) = pitch_roll_deg(f.gravity_dir().expect("init"));
        // Rotating about +x (right) turns z (forward) towards -y (up)... i.e. the camera looks up:
        // gravity gains a negative z component.
        assert!((pitch + rate.to_degrees()).abs() < 0.5, "{pitch}");
    }
}
