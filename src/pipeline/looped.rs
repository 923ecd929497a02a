//! A source that plays frames rendered in advance, in a loop, so that benches and tests measure
//! the pipeline and not the renderer. Each delivered frame gets a fresh sequence number and a
//! capture stamp (with its IMU stamps shifted by the same amount, so the attitude filter sees a
//! consistent stream):
//! * paced at `fps`: the capture stamp is the CLOCK_MONOTONIC time of release, so a subscriber
//!   can measure camera-to-subscriber latency from `capture_ns`;
//! * unpaced (`fps` = 0): a virtual clock at the recorded frame period.
//!
//! Copies into the caller's frame without allocating once its buffers have the size.

use std::time::{Duration, Instant};

use crate::ingest::{Frame, ImuKind, IngestError, Next, Source, SourceInfo};
use crate::publish::services::monotonic_ns;

/// Pre-rendered frames played in a loop.
pub struct LoopSource {
    frames: Vec<Frame>,
    info: SourceInfo,
    fps: f32,
    period_ns: u64,
    next: u64,
    limit: u64,
    start: Option<Instant>,
    virtual_start_ns: u64,
}

impl LoopSource {
    /// Play `frames` (at least one) at `fps` (0: as fast as asked) for `limit` frames (0: endless).
    pub fn new(frames: Vec<Frame>, fps: f32, limit: u64) -> Result<Self, IngestError> {
        let Some(first) = frames.first() else {
            return Err(IngestError::Format {
                path: "<loop>".into(),
                reason: "no frames to loop".into(),
            });
        };
        let period_ns = match frames.as_slice() {
            [a, b, ..] if b.capture_ns > a.capture_ns => b.capture_ns - a.capture_ns,
            _ => 33_333_333,
        };
        let info = SourceInfo {
            name: format!("loop of {} frames", frames.len()),
            intrinsics: first.intrinsics,
            fps,
            // Frames from a source with a gyroscope (the synthetic camera) or none at all.
            imu: if frames.iter().all(|f| f.imu.is_empty()) {
                ImuKind::Absent
            } else {
                ImuKind::AccelGyro
            },
        };
        Ok(Self {
            virtual_start_ns: first.capture_ns,
            frames,
            info,
            fps: if fps.is_finite() && fps > 0.0 {
                fps
            } else {
                0.0
            },
            period_ns,
            next: 0,
            limit,
            start: None,
        })
    }
}

/// Copy `src` into `dst`, reusing `dst`'s buffers.
pub fn copy_frame(dst: &mut Frame, src: &Frame) {
    dst.seq = src.seq;
    dst.capture_ns = src.capture_ns;
    dst.intrinsics = src.intrinsics;
    dst.color_intrinsics = src.color_intrinsics;
    dst.color_from_depth = src.color_from_depth;
    dst.color.reshape(src.color.width, src.color.height);
    dst.color.data.copy_from_slice(&src.color.data);
    dst.depth.reshape(src.depth.width, src.depth.height);
    dst.depth.data.copy_from_slice(&src.depth.data);
    dst.depth.scale_m = src.depth.scale_m;
    dst.imu.clear();
    dst.imu.extend_from_slice(&src.imu);
}

impl Source for LoopSource {
    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn next_into(&mut self, frame: &mut Frame) -> Result<Next, IngestError> {
        if self.limit > 0 && self.next >= self.limit {
            return Ok(Next::End);
        }
        let src = &self.frames[(self.next % self.frames.len() as u64) as usize];
        let capture_ns = if self.fps > 0.0 {
            let now = Instant::now();
            let start = *self.start.get_or_insert(now);
            let due = start + Duration::from_secs_f64(self.next as f64 / self.fps as f64);
            if due > now {
                std::thread::sleep(due - now);
            }
            monotonic_ns()
        } else {
            self.virtual_start_ns + self.next * self.period_ns
        };
        copy_frame(frame, src);
        frame.seq = self.next;
        frame.capture_ns = capture_ns;
        let shift = capture_ns as i128 - src.capture_ns as i128;
        for s in &mut frame.imu {
            s.stamp_ns = (s.stamp_ns as i128 + shift).max(0) as u64;
        }
        self.next += 1;
        Ok(Next::Frame)
    }
}
