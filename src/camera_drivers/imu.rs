//! IMU samples from a camera SDK into [`ImuSample`]s: axes, time stamps and pairing.
//!
//! * **Axes.** The SDK's extrinsics (`rs2_get_extrinsics(accel profile, colour profile)`, a
//!   column-major rotation) give `p_colour = R p_imu + t` for the IMU streams as delivered;
//!   [`CameraFromImu`] applies `R` (vectors do not translate; the lever arm of a few centimetres is
//!   ignored). After depth is aligned to colour, the colour camera frame is *the* camera frame of
//!   [`crate::ingest::Frame`] (x right, y down, z forward). librealsense's D400 documentation
//!   (`doc/d435i.md`) says the SDK already turns IMU samples into the depth sensor's axes, so `R`
//!   is expected to be close to identity (the colour camera's small rotation against depth plus
//!   the IMU's mounting calibration); the driver logs the angle of `R` at start and warns when it
//!   is large.
//! * **Sign.** librealsense reports the accelerometer as specific force ("the force that resists
//!   G", the same document): a level camera at rest reads about (0, -9.81, 0), which is
//!   `ImuSample::accel_mps2`'s convention; no sign change.
//! * **Clock.** Every stamp the drivers publish (frame `capture_ns` and IMU `stamp_ns`) is on
//!   one clock: `CLOCK_MONOTONIC` in ns, the clock of `publish::services::monotonic_ns` and of
//!   every payload header. [`StampClock`] maps SDK stamps onto it: host-clock stamps (RealSense
//!   `SYSTEM_TIME`, and `GLOBAL_TIME`, the D400 default: device stamps the SDK converts to the
//!   host's `CLOCK_REALTIME`, milliseconds as `f64`) by the realtime - monotonic offset read at
//!   the same moment; device-clock stamps (RealSense `HARDWARE_CLOCK`, OpenNI's microsecond
//!   `OniFrame::timestamp`) by the smallest arrival - stamp difference seen, which removes the
//!   transport latency's jitter.
//! * **Pairing.** Accelerometer and gyroscope arrive as separate streams at different rates (D455:
//!   accel 63 or 250 Hz, gyro 200 or 400 Hz). [`ImuPairer`] emits one sample per gyro reading,
//!   with the accelerometer linearly interpolated at the gyro stamp; a gyro reading waits until an
//!   accel reading at or after it exists, so an output lags the input by up to one accel period.

use std::collections::VecDeque;

use glam::{Mat3, Vec3};

use crate::ingest::ImuSample;

/// Rotation from the IMU frame into the camera frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraFromImu(pub Mat3);

impl CameraFromImu {
    /// From librealsense's `rs2_extrinsics::rotation` (column-major 3x3) of IMU -> camera.
    pub fn from_rs2_rotation(rotation_col_major: [f32; 9]) -> Self {
        Self(Mat3::from_cols_array(&rotation_col_major))
    }

    /// The rotation's angle, degrees (0 for the identity).
    pub fn angle_deg(&self) -> f32 {
        let c =
            ((self.0.x_axis.x + self.0.y_axis.y + self.0.z_axis.z - 1.0) / 2.0).clamp(-1.0, 1.0);
        c.acos().to_degrees()
    }

    /// A vector (acceleration, angular rate) measured in the IMU frame, in the camera frame.
    pub fn apply(&self, v: [f32; 3]) -> Vec3 {
        self.0 * Vec3::from_array(v)
    }
}

impl Default for CameraFromImu {
    fn default() -> Self {
        Self(Mat3::IDENTITY)
    }
}

/// Which clock an SDK stamp is on (librealsense's `rs2_timestamp_domain`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeDomain {
    /// The device's own clock (`RS2_TIMESTAMP_DOMAIN_HARDWARE_CLOCK`, 0; OpenNI stamps).
    Device,
    /// The host's `CLOCK_REALTIME` (`SYSTEM_TIME`, 1, and `GLOBAL_TIME`, 2: device stamps
    /// converted to host time by the SDK).
    HostRealtime,
}

impl TimeDomain {
    /// The domain of an `rs2_timestamp_domain` code; unknown codes count as device clocks (the
    /// mapping that assumes the least).
    pub fn from_realsense(code: i32) -> Self {
        match code {
            1 | 2 => Self::HostRealtime,
            _ => Self::Device,
        }
    }
}

/// Milliseconds (`rs2_time_t`) to nanoseconds, rounded. Whole milliseconds and the fraction are
/// converted apart: `ms * 1e6` of a host stamp (about 1.7e12 ms) would round to 256 ns steps.
pub fn ms_to_ns(ms: f64) -> i64 {
    let whole = ms.floor();
    whole as i64 * 1_000_000 + ((ms - whole) * 1e6).round() as i64
}

/// A device stamp mapped more than this behind its arrival re-anchors the device offset (the
/// device clock jumped: replug, reset).
const DEVICE_REANCHOR_NS: i64 = 1_000_000_000;

/// Maps SDK stamps onto `CLOCK_MONOTONIC` nanoseconds (see the module docs).
#[derive(Debug, Clone, Default)]
pub struct StampClock {
    /// monotonic - device, the smallest seen (latency-free estimate); `None` before the first.
    device_offset_ns: Option<i64>,
}

impl StampClock {
    /// A clock with no device offset yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Map `stamp_ns` (on `domain`'s clock) to monotonic ns. `arrival_ns`: `CLOCK_MONOTONIC` when
    /// the sample was taken from the SDK; `realtime_minus_monotonic_ns`: `CLOCK_REALTIME -
    /// CLOCK_MONOTONIC` read at about that moment ([`realtime_minus_monotonic_ns`]).
    pub fn to_monotonic_ns(
        &mut self,
        stamp_ns: i64,
        domain: TimeDomain,
        arrival_ns: u64,
        realtime_minus_monotonic_ns: i64,
    ) -> u64 {
        let arrival = arrival_ns as i64;
        let mono = match domain {
            TimeDomain::HostRealtime => stamp_ns - realtime_minus_monotonic_ns,
            TimeDomain::Device => {
                let candidate = arrival - stamp_ns;
                let offset = match self.device_offset_ns {
                    Some(o) if candidate >= o && candidate - o <= DEVICE_REANCHOR_NS => o,
                    // Smaller difference: less latency in this one. Far larger: the clock jumped.
                    _ => candidate,
                };
                self.device_offset_ns = Some(offset);
                stamp_ns + offset
            }
        };
        mono.max(0) as u64
    }
}

/// `CLOCK_REALTIME - CLOCK_MONOTONIC` now, nanoseconds (reads both clocks).
pub fn realtime_minus_monotonic_ns() -> i64 {
    let mono = crate::publish::services::monotonic_ns() as i64;
    let real = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as i64)
        .unwrap_or(0);
    real - mono
}

/// What [`ImuPairer`] did with the samples it was given (cumulative).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PairerCounts {
    /// Samples emitted with an interpolated accelerometer reading.
    pub paired: u64,
    /// Samples emitted with the newest accelerometer reading held (the accel stream stalled).
    pub held: u64,
    /// Gyro readings dropped: older than every accelerometer reading, or not newer than the
    /// previous one.
    pub dropped_gyro: u64,
    /// Accelerometer readings dropped for not being newer than the previous one.
    pub dropped_accel: u64,
}

/// Joins accelerometer and gyroscope streams into [`ImuSample`]s at the gyro's stamps.
/// Fixed capacity: no allocation after [`ImuPairer::new`].
#[derive(Debug, Clone)]
pub struct ImuPairer {
    accel: VecDeque<(u64, Vec3)>,
    gyro: VecDeque<(u64, Vec3)>,
    capacity: usize,
    last_gyro_ns: Option<u64>,
    counts: PairerCounts,
}

impl ImuPairer {
    /// A pairer that holds up to `capacity` (>= 2) readings of each stream; when more gyro
    /// readings wait than that (the accel stream stopped), the oldest go out with the newest
    /// accel reading held.
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(2);
        Self {
            accel: VecDeque::with_capacity(capacity),
            gyro: VecDeque::with_capacity(2 * capacity),
            capacity,
            last_gyro_ns: None,
            counts: PairerCounts::default(),
        }
    }

    /// Counts so far.
    pub fn counts(&self) -> PairerCounts {
        self.counts
    }

    /// Add an accelerometer reading (specific force, camera frame).
    pub fn push_accel(&mut self, stamp_ns: u64, accel_mps2: Vec3) {
        if self.accel.back().is_some_and(|&(t, _)| stamp_ns <= t) {
            self.counts.dropped_accel += 1;
            return;
        }
        if self.accel.len() == self.capacity {
            self.accel.pop_front();
        }
        self.accel.push_back((stamp_ns, accel_mps2));
    }

    /// Add a gyroscope reading (rad/s, camera frame).
    pub fn push_gyro(&mut self, stamp_ns: u64, gyro_radps: Vec3) {
        let newest = self.gyro.back().map(|&(t, _)| t).or(self.last_gyro_ns);
        if newest.is_some_and(|t| stamp_ns <= t) {
            self.counts.dropped_gyro += 1;
            return;
        }
        if self.gyro.len() == 2 * self.capacity {
            // Nobody drains: bound the queue (drain_into keeps it at `capacity`).
            self.gyro.pop_front();
            self.counts.dropped_gyro += 1;
        }
        self.gyro.push_back((stamp_ns, gyro_radps));
    }

    /// Append every sample that can be formed now to `out`, oldest first.
    pub fn drain_into(&mut self, out: &mut Vec<ImuSample>) {
        while let Some(&(t, g)) = self.gyro.front() {
            let Some(&(first_t, _)) = self.accel.front() else {
                if self.gyro.len() > self.capacity {
                    // No accelerometer at all yet and the queue is full: nothing to pair with.
                    self.gyro.pop_front();
                    self.counts.dropped_gyro += 1;
                    continue;
                }
                break;
            };
            if t < first_t {
                // Older than every accel reading kept: cannot be interpolated.
                self.gyro.pop_front();
                self.counts.dropped_gyro += 1;
                continue;
            }
            let Some(i) = self.accel.iter().position(|&(ta, _)| ta >= t) else {
                if self.gyro.len() > self.capacity {
                    let &(_, a) = self.accel.back().unwrap_or(&(0, Vec3::ZERO));
                    self.emit(t, a, g, out);
                    self.counts.held += 1;
                    continue;
                }
                // Wait for an accel reading at or after t.
                break;
            };
            let (t1, a1) = self.accel[i];
            let a = if t1 == t || i == 0 {
                a1
            } else {
                let (t0, a0) = self.accel[i - 1];
                let f = (t - t0) as f64 / (t1 - t0) as f64;
                a0 + (a1 - a0) * f as f32
            };
            self.emit(t, a, g, out);
            self.counts.paired += 1;
        }
        // Keep the accel readings future gyro stamps (> the last one emitted) may need: the
        // newest at or before that stamp and everything after it.
        if let Some(t) = self.gyro.front().map(|&(t, _)| t).or(self.last_gyro_ns) {
            while self.accel.len() >= 2 && self.accel[1].0 <= t {
                self.accel.pop_front();
            }
        }
    }

    fn emit(&mut self, t: u64, a: Vec3, g: Vec3, out: &mut Vec<ImuSample>) {
        self.gyro.pop_front();
        self.last_gyro_ns = Some(t);
        out.push(ImuSample {
            stamp_ns: t,
            accel_mps2: a,
            gyro_radps: g,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn rs2_rotation_is_column_major() {
        // IMU x -> camera y, IMU y -> camera -x (a 90 degree turn about z). Column 0 is the image of
        // IMU x: (0, 1, 0).
        let r = CameraFromImu::from_rs2_rotation([0.0, 1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
        assert_eq!(r.apply([1.0, 0.0, 0.0]), Vec3::new(0.0, 1.0, 0.0));
        assert_eq!(r.apply([0.0, 1.0, 0.0]), Vec3::new(-1.0, 0.0, 0.0));
        // A D455-like mount: the IMU's axes flipped about x (y and z reversed). At rest on a level
        // robot the IMU reads +9.81 on its y (its y points up); in the camera frame that is
        // (0, -9.81, 0): specific force pointing up, y down.
        let flip =
            CameraFromImu::from_rs2_rotation([1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0]);
        assert_eq!(flip.apply([0.0, 9.81, 0.0]), Vec3::new(0.0, -9.81, 0.0));
        assert!((r.angle_deg() - 90.0).abs() < 1e-3);
        assert!((flip.angle_deg() - 180.0).abs() < 1e-3);
        assert_eq!(CameraFromImu::default().angle_deg(), 0.0);
    }

    #[test]
    fn host_stamps_use_the_clock_offset() {
        let mut c = StampClock::new();
        let offset = 1_700_000_000_000_000_000i64; // realtime - monotonic
        let stamp = ms_to_ns(1_700_000_000_123.5); // realtime ms as the SDK gives it
        let mono = c.to_monotonic_ns(stamp, TimeDomain::HostRealtime, 999, offset);
        assert_eq!(mono, 123_500_000);
        assert_eq!(TimeDomain::from_realsense(2), TimeDomain::HostRealtime);
        assert_eq!(TimeDomain::from_realsense(0), TimeDomain::Device);
    }

    #[test]
    fn device_stamps_take_the_smallest_latency_and_reanchor_on_jumps() {
        let mut c = StampClock::new();
        // Device clock = monotonic - 5 s; latencies 3, 1, 2 ms.
        let dev = |mono: u64| mono as i64 - 5_000 * MS as i64;
        let m0 = c.to_monotonic_ns(dev(100 * MS), TimeDomain::Device, 103 * MS, 0);
        assert_eq!(m0, 100 * MS + 3 * MS);
        let m1 = c.to_monotonic_ns(dev(133 * MS), TimeDomain::Device, 134 * MS, 0);
        assert_eq!(m1, 133 * MS + MS);
        let m2 = c.to_monotonic_ns(dev(166 * MS), TimeDomain::Device, 168 * MS, 0);
        assert_eq!(m2, 166 * MS + MS, "keeps the 1 ms offset");
        // The device clock restarts from 0: mapped 200 s behind, re-anchored.
        let m3 = c.to_monotonic_ns(0, TimeDomain::Device, 200_000 * MS, 0);
        assert_eq!(m3, 200_000 * MS);
    }

    fn accel_at(t: u64) -> Vec3 {
        // Linear in time, so interpolation is exact.
        Vec3::new(t as f32 / MS as f32, -9.81, 0.5)
    }

    #[test]
    fn gyro_at_400_hz_pairs_with_accel_at_250_hz() {
        let mut p = ImuPairer::new(64);
        let mut out = Vec::new();
        // 100 ms: accel every 4 ms, gyro every 2.5 ms, interleaved as they would arrive.
        let mut events: Vec<(u64, bool)> = (0..=25).map(|k| (k * 4 * MS, true)).collect();
        events.extend((1..40).map(|k| (k * 5 * MS / 2, false)));
        events.sort();
        for (t, is_accel) in events {
            if is_accel {
                p.push_accel(t, accel_at(t));
            } else {
                p.push_gyro(t, Vec3::new(0.0, 0.0, t as f32));
            }
            p.drain_into(&mut out);
        }
        assert_eq!(out.len(), 39, "every gyro reading in (0, 100 ms) pairs");
        for (k, s) in out.iter().enumerate() {
            let t = (k as u64 + 1) * 5 * MS / 2;
            assert_eq!(s.stamp_ns, t);
            assert!(
                (s.accel_mps2 - accel_at(t)).length() < 1e-4,
                "{k}: {:?}",
                s.accel_mps2
            );
            assert_eq!(s.gyro_radps.z, t as f32);
        }
        assert!(out.windows(2).all(|w| w[0].stamp_ns < w[1].stamp_ns));
        assert_eq!(p.counts().paired, 39);
        assert!(p.accel.len() <= 2, "old accel readings are pruned");
    }

    #[test]
    fn gyro_waits_for_accel_then_holds_when_it_stalls() {
        let mut p = ImuPairer::new(4);
        let mut out = Vec::new();
        p.push_gyro(MS, Vec3::X); // before any accel: dropped once accel arrives
        p.push_accel(2 * MS, accel_at(2 * MS));
        p.push_gyro(3 * MS, Vec3::Y);
        p.drain_into(&mut out);
        assert!(
            out.is_empty(),
            "3 ms waits for an accel reading at or after it"
        );
        assert_eq!(p.counts().dropped_gyro, 1);
        p.push_accel(4 * MS, accel_at(4 * MS));
        p.drain_into(&mut out);
        assert_eq!(out.len(), 1);
        assert!((out[0].accel_mps2 - accel_at(3 * MS)).length() < 1e-5);
        // Accel stalls; gyro keeps coming: beyond the capacity the oldest go out held.
        for k in 5..=10 {
            p.push_gyro(k * MS, Vec3::Z);
        }
        p.drain_into(&mut out);
        assert_eq!(p.counts().held, 2, "6 waiting, capacity 4");
        assert_eq!(out.len(), 3);
        assert_eq!(out[1].accel_mps2, accel_at(4 * MS), "held newest reading");
        // Out-of-order and duplicate readings are dropped.
        p.push_gyro(10 * MS, Vec3::Z);
        p.push_accel(4 * MS, Vec3::ZERO);
        assert_eq!(p.counts().dropped_gyro, 2);
        assert_eq!(p.counts().dropped_accel, 1);
    }
}
