//! The demo's report: the summary table on stdout and `summary.json` (one entry per frame read
//! back, and the totals the table prints).
//!
//! Per-frame latencies are the ones a planner can measure, not the pipeline's internal stage
//! timers (those are only published as windowed p50 / p99 in `Status`, which the totals carry):
//! `read` is the time the source took to deliver the frame (PNG / JPEG decoding for a replay),
//! `to_plane` runs from that delivery to the ground plane's `publish_ns` (ground thread: source
//! hand-over and the ground-plane stage), `to_image` to the traversability image's `publish_ns`
//! (network, fusion, publishing; in lossless mode it includes waiting behind the previous frame).
//! All stamps are CLOCK_MONOTONIC; a replay's `capture_ns` is the recording's own clock and is not
//! used for latency.

use glam::Vec3;
use serde::Serialize;

use mosts::ingest::attitude::pitch_roll_deg;
use mosts::pipeline::stats::STAGE_NAMES;
use mosts::publish::layout::{self, STAGE_END_TO_END};
use mosts::publish::payload::GroundPlane;
use mosts::publish::Status;

/// The plane as published (camera optical frame, normal towards the camera).
#[derive(Debug, Clone, Serialize)]
pub struct PlaneSummary {
    /// Whether this frame's fit found a plane (`FLAG_NO_PLANE` clear); else the fields hold the
    /// last good plane, as published.
    pub found: bool,
    /// Unit normal.
    pub normal: [f32; 3],
    /// Offset, metres (`normal . p + d_m = 0`).
    pub d_m: f32,
    /// Camera height above the plane, metres.
    pub camera_height_m: f32,
    /// Camera pitch as published (the levelling in use: IMU, else the previous plane, else
    /// level), degrees, positive looking down.
    pub pitch_deg: f32,
    /// Camera roll as published, degrees, positive with the right side lower.
    pub roll_deg: f32,
    /// Camera pitch relative to this plane (from its normal), degrees.
    pub plane_pitch_deg: f32,
    /// Camera roll relative to this plane, degrees.
    pub plane_roll_deg: f32,
    /// Points on the plane.
    pub inliers: u32,
    /// Points considered.
    pub points: u32,
}

impl PlaneSummary {
    /// From the published payload.
    pub fn from_payload(p: &GroundPlane) -> Self {
        let (plane_pitch_deg, plane_roll_deg) = pitch_roll_deg(-Vec3::from_array(p.normal));
        Self {
            plane_pitch_deg,
            plane_roll_deg,
            found: !p.header.has_flag(layout::FLAG_NO_PLANE),
            normal: p.normal,
            d_m: p.d_m,
            camera_height_m: p.camera_height_m,
            pitch_deg: p.pitch_rad.to_degrees(),
            roll_deg: p.roll_rad.to_degrees(),
            inliers: p.inliers,
            points: p.points,
        }
    }
}

/// Latencies of one frame, milliseconds (see the module docs).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct FrameLatency {
    /// Source delivery (decoding).
    pub read: f32,
    /// Delivery to the ground plane published.
    pub to_plane: Option<f32>,
    /// Delivery to the traversability image published.
    pub to_image: Option<f32>,
}

/// One frame read back from shared memory.
#[derive(Debug, Clone, Serialize)]
pub struct FrameSummary {
    /// Camera frame sequence number.
    pub seq: u64,
    /// The source's capture stamp, ns (a replay's own clock).
    pub capture_ns: u64,
    /// `layout::FLAG_*` bits of the traversability image.
    pub status_flags: u32,
    /// Their names (`no_plane`, `imu_missing`, ...).
    pub flags: Vec<String>,
    /// The ground plane of this frame, if it was read back.
    pub plane: Option<PlaneSummary>,
    /// Share of the image's pixels classed drivable.
    pub drivable_fraction: f32,
    /// Latencies, ms.
    pub latency_ms: FrameLatency,
    /// The overlay written for this frame, relative to the output folder.
    pub overlay: Option<String>,
}

/// One row of the table.
#[derive(Debug, Clone, Serialize)]
pub struct StageRow {
    /// Stage name.
    pub stage: &'static str,
    /// Median latency, ms.
    pub p50_ms: f32,
    /// 99th percentile latency, ms.
    pub p99_ms: f32,
    /// Frames dropped in front of the stage.
    pub drops: u64,
}

/// The totals the table prints.
#[derive(Debug, Clone, Serialize)]
pub struct Totals {
    /// Frames published.
    pub frames_published: u64,
    /// Frames read from the source.
    pub frames_in: u64,
    /// Input frames rejected.
    pub frames_rejected: u64,
    /// Frames dropped end to end.
    pub frames_dropped: u64,
    /// Frames read back through shared memory (entries of `frames`).
    pub frames_read_back: u64,
    /// Wall time of the run, seconds.
    pub elapsed_s: f64,
    /// Published frames per second of wall time.
    pub fps: f64,
    /// Fail-safe fallbacks to the geometry-only map.
    pub network_fallbacks: u64,
    /// Per-stage p50 / p99 and drops (the pipeline's last status).
    pub stages: Vec<StageRow>,
}

impl Totals {
    /// From the pipeline's final status.
    pub fn new(s: &Status, elapsed_s: f64, rejected: u64, read_back: u64) -> Self {
        Self {
            frames_published: s.frames_published,
            frames_in: s.frames_in,
            frames_rejected: rejected,
            frames_dropped: s.drops[STAGE_END_TO_END as usize],
            frames_read_back: read_back,
            elapsed_s,
            fps: s.frames_published as f64 / elapsed_s.max(1e-9),
            network_fallbacks: s.network_fallbacks,
            stages: STAGE_NAMES
                .iter()
                .enumerate()
                .map(|(i, &stage)| StageRow {
                    stage,
                    p50_ms: s.latency_p50_ms[i],
                    p99_ms: s.latency_p99_ms[i],
                    drops: s.drops[i],
                })
                .collect(),
        }
    }

    /// The table and the end-to-end line on stdout.
    pub fn print(&self) {
        println!(
            "{:<12} {:>9} {:>9} {:>7}",
            "stage", "p50 ms", "p99 ms", "drops"
        );
        for r in &self.stages {
            println!(
                "{:<12} {:>9.2} {:>9.2} {:>7}",
                r.stage, r.p50_ms, r.p99_ms, r.drops
            );
        }
        println!(
            "end-to-end: {:.1} FPS ({} frames in {:.2} s, {} read, {} rejected, {} dropped)",
            self.fps,
            self.frames_published,
            self.elapsed_s,
            self.frames_in,
            self.frames_rejected,
            self.frames_dropped
        );
    }
}

/// `summary.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// The source (`synthetic seed=1`, `replay:DIR`).
    pub source: String,
    /// The model.
    pub model: String,
    /// The reference (`embedded`, a path, or the crop taken from the first frame).
    pub reference: String,
    /// iceoryx2 service prefix.
    pub prefix: String,
    /// Per frame, in sequence order.
    pub frames: Vec<FrameSummary>,
    /// What the table prints.
    pub totals: Totals,
}

/// The names of the `layout::FLAG_*` bits set in `flags` (`FLAG_NO_PLANE` -> `no_plane`).
pub fn flag_names(flags: u32) -> Vec<String> {
    layout::CONSTANTS
        .iter()
        .filter_map(|(name, value, ..)| {
            let short = name.strip_prefix("FLAG_")?;
            (flags & (*value as u32) != 0).then(|| short.to_ascii_lowercase())
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_are_named() {
        let f = layout::FLAG_NO_PLANE | layout::FLAG_IMU_MISSING;
        assert_eq!(flag_names(f), vec!["no_plane", "imu_missing"]);
        assert!(flag_names(0).is_empty());
    }
}
