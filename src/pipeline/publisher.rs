//! The publisher thread of [`super::Pipeline`]: owns the iceoryx2 ports of the fused outputs
//! (ports are not `Send`), fuses geometry and texture straight into the loaned traversability
//! image (with the fail-safe of [`super::failsafe`]: geometry only when the network vetoes the
//! floor in front or its output is degenerate), projects the bird's-eye grid straight into its
//! loan, publishes status reports and receives reference images from planners (handed to the
//! network thread).
//!
//! The obstacle grid and ground plane do not pass through here: the ground thread publishes them
//! itself ([`crate::publish::GroundPublisher`]), writing the grid in place.

use std::sync::atomic::Ordering;
use std::sync::mpsc::Sender;
use std::sync::Arc;
use std::time::{Duration, Instant};

use super::birdseye::BirdsEye;
use super::failsafe::{FailSafe, Verdict};
use super::fusion::{fuse_geometry_only, quantize_probabilities, GroundCounts, ProbUpsampler};
use super::slot::{Bell, Slot, Take};
use super::stages::{copy_into, FrameMeta, FramePacket, GroundPacket, RefPacket, TravPacket};
use super::stats::StageStats;
use super::{PipelineConfig, PipelineError, Shared, IDLE_WAIT};
use crate::publish::layout::{self, *};
use crate::publish::payload::{fnv1a64, STAGES};
use crate::publish::services::monotonic_ns;
use crate::publish::{FrameHeader, GridKind, PublishConfig, Publisher, Status};

/// The publisher thread (owns the iceoryx2 ports).
pub(super) struct PublisherThread {
    pub(super) publish: PublishConfig,
    pub(super) pipeline: PipelineConfig,
    pub(super) grid: crate::cloud::GridConfig,
    pub(super) threshold: f32,
    pub(super) fail_safe: crate::nn::FailSafeConfig,
    pub(super) shared: Arc<Shared>,
    pub(super) frames: Arc<Slot<FramePacket>>,
    pub(super) ground: Arc<Slot<GroundPacket>>,
    pub(super) trav: Arc<Slot<TravPacket>>,
    pub(super) refs: Arc<Slot<RefPacket>>,
    pub(super) bell: Arc<Bell>,
}

/// Buffers and tables of the publisher thread, built with the first frame.
struct Fusion {
    up: ProbUpsampler,
    fail_safe: FailSafe,
    birdseye: BirdsEye,
}

struct Reporter {
    stats: StageStats,
    last_report: Instant,
    published_at_report: u64,
    last_flags: u32,
    drops_seen: u64,
    last: FrameMeta,
    reference: (u64, u64),
    rejected_seen: u64,
}

impl PublisherThread {
    pub(super) fn run(self, ready: Sender<Result<(), PipelineError>>) -> Result<(), PipelineError> {
        let publisher = match Publisher::create_without_ground(&self.publish) {
            Ok(p) => {
                let _ = ready.send(Ok(()));
                p
            }
            Err(e) => {
                self.close();
                let _ = ready.send(Err(e.into()));
                return Ok(());
            }
        };
        let r = self.serve(&publisher);
        self.close();
        self.shared.finished.store(true, Ordering::Relaxed);
        r
    }

    fn close(&self) {
        self.frames.close();
        self.ground.close();
        self.trav.close();
        self.refs.close();
    }

    fn serve(&self, publisher: &Publisher) -> Result<(), PipelineError> {
        let mut tp = TravPacket::default();
        let mut rp = RefPacket {
            rgb: Vec::with_capacity(
                (layout::MAX_IMAGE_WIDTH * layout::MAX_IMAGE_HEIGHT * 3) as usize,
            ),
            ..RefPacket::default()
        };
        let mut fusion: Option<Fusion> = None;
        let mut rep = Reporter {
            stats: StageStats::new(self.pipeline.latency_window_frames),
            last_report: Instant::now(),
            published_at_report: 0,
            last_flags: 0,
            drops_seen: 0,
            last: FrameMeta::default(),
            reference: (0, 0),
            rejected_seen: 0,
        };
        let mut trav_open = true;
        let mut idle_since = Instant::now();
        while trav_open {
            let mut worked = false;
            match self.trav.try_take(&mut tp) {
                Take::Item => {
                    worked = true;
                    self.receive_reference(publisher, &mut rp);
                    self.publish_traversability(publisher, &mut tp, &mut fusion, &mut rep);
                }
                Take::Closed => trav_open = false,
                Take::Empty => {}
            }
            if worked {
                idle_since = Instant::now();
                continue;
            }
            self.receive_reference(publisher, &mut rp);
            let rejected = self.shared.frames_rejected.load(Ordering::Relaxed);
            if rejected != rep.rejected_seen {
                // A rejected input frame produces no outputs: report it on the status at once.
                rep.rejected_seen = rejected;
                self.report(publisher, &mut rep, false);
            }
            if idle_since.elapsed() > Duration::from_millis(100) {
                if let Err(e) = publisher.update_connections() {
                    log::warn!("{e}");
                }
                idle_since = Instant::now();
            }
            if trav_open {
                self.bell.wait(IDLE_WAIT);
            }
        }
        // The drain is over: one last status with the final counters.
        self.report(publisher, &mut rep, true);
        Ok(())
    }

    fn receive_reference(&self, publisher: &Publisher, rp: &mut RefPacket) {
        match publisher.try_receive_reference() {
            Ok(Some(r)) => {
                let h = *r.header();
                rp.id = h.header.reference_id;
                rp.width = h.width;
                rp.height = h.height;
                copy_into(&mut rp.rgb, r.rgb());
                rp.hash = fnv1a64(&rp.rgb);
                drop(r);
                self.refs.put(rp);
            }
            Ok(None) => {}
            Err(e) => log::warn!("{e}"),
        }
    }

    fn failed(&self, e: crate::publish::PublishError) {
        self.shared.publish_failed(e);
    }

    fn total_drops(&self) -> u64 {
        self.shared.source_gaps.load(Ordering::Relaxed)
            + self.frames.drops()
            + self.ground.drops()
            + self.trav.drops()
    }

    fn publish_traversability(
        &self,
        publisher: &Publisher,
        tp: &mut TravPacket,
        fusion: &mut Option<Fusion>,
        rep: &mut Reporter,
    ) {
        let t0 = Instant::now();
        let g = &tp.ground;
        let k = g.intrinsics;
        let n = (k.width as usize) * (k.height as usize);
        if g.labels.len() != n || g.depth.len() != n {
            return;
        }
        let net = tp.net;
        let rebuild = fusion
            .as_ref()
            .is_none_or(|f| f.up.size() != (k.width, k.height) || (net > 0 && f.up.net() != net));
        if rebuild {
            *fusion = Some(Fusion {
                up: ProbUpsampler::new(k.width, k.height, net.max(1)),
                fail_safe: FailSafe::new(&self.fail_safe, k.width, k.height),
                birdseye: BirdsEye::new(&k, &self.grid),
            });
        }
        let Some(fu) = fusion.as_mut() else { return };
        let drops = self.total_drops();
        let mut flags = g.meta.flags;
        if drops > rep.drops_seen {
            flags |= FLAG_FRAMES_DROPPED;
        }
        rep.drops_seen = drops;
        let with_prob = net > 0 && self.pipeline.publish_probability;
        let prob_dims = with_prob.then_some((net, net));
        let mut fusion_ns = 0u64;
        let mut image =
            match publisher.loan_traversability_image(k.width, k.height, prob_dims, self.threshold)
            {
                Ok(l) => l,
                Err(e) => return self.failed(e),
            };
        let geometry = *fu.birdseye.geometry();
        let mut grid = match publisher.loan_grid(GridKind::Traversability, &geometry) {
            Ok(l) => l,
            Err(e) => return self.failed(e),
        };
        {
            let tf = Instant::now();
            let (classes, probs) = image.planes_mut();
            if net > 0 {
                let (verdict, counts) =
                    fu.fail_safe
                        .fuse(&mut fu.up, &g.labels, &tp.prob, self.threshold, classes);
                flags |= verdict.flags();
                if verdict.fallback() {
                    self.fell_back(g.meta.seq, &verdict, &counts, fu.fail_safe.config());
                }
                if with_prob {
                    // The network's map goes out as it was, also on a fallback (diagnosis).
                    quantize_probabilities(&tp.prob, probs);
                }
            } else {
                fuse_geometry_only(&g.labels, classes);
                flags |= FLAG_GEOMETRY_FALLBACK;
            }
            fu.birdseye.project(
                classes,
                &g.depth,
                g.scale_m,
                g.plane.as_ref(),
                grid.data_mut(),
            );
            fusion_ns += tf.elapsed().as_nanos() as u64;
        }
        // Stamped after the fusion: the fail-safe's flags are part of them.
        for fh in [image.frame_mut(), grid.frame_mut()] {
            fh.source_frame_id = g.meta.seq;
            fh.capture_ns = g.meta.capture_ns;
            fh.status_flags = flags;
            fh.reference_id = tp.reference_id;
            fh.reference_hash = tp.reference_hash;
        }
        if let Err(e) = image.send() {
            self.failed(e);
        }
        if let Err(e) = grid.send() {
            self.failed(e);
        }
        let publish_ms = (t0.elapsed().as_nanos() as u64).saturating_sub(fusion_ns) as f32 * 1e-6;
        let e2e_ms = monotonic_ns().saturating_sub(g.meta.t_source_ns) as f32 * 1e-6;
        let s = &mut rep.stats;
        s.record(STAGE_SOURCE, g.meta.source_ms);
        s.record(STAGE_GROUND, g.meta.ground_ms);
        s.record(STAGE_NETWORK, tp.network_ms);
        s.record(STAGE_FUSION, fusion_ns as f32 * 1e-6);
        s.record(STAGE_PUBLISH, publish_ms);
        s.record(STAGE_END_TO_END, e2e_ms);
        rep.last_flags = flags;
        rep.last = g.meta;
        rep.reference = (tp.reference_id, tp.reference_hash);
        self.shared.frames_published.fetch_add(1, Ordering::Relaxed);
        let due =
            rep.last_report.elapsed().as_millis() as u64 >= self.pipeline.status_interval_ms as u64;
        if due {
            self.report(publisher, rep, false);
        }
    }

    /// Count a fail-safe fallback; log the first and every 100th (never per frame).
    fn fell_back(&self, seq: u64, v: &Verdict, c: &GroundCounts, cfg: &crate::nn::FailSafeConfig) {
        let n = self
            .shared
            .network_fallbacks
            .fetch_add(1, Ordering::Relaxed)
            + 1;
        if n == 1 || n.is_multiple_of(100) {
            let why = if v.veto_front {
                "the network vetoed the floor in front"
            } else {
                "the network's output is degenerate"
            };
            log::warn!(
                "frame {seq}: {why}: publishing the geometry-only drivable map \
                 (front region: {} of {} ground px vetoed; image: {} of {} ground px below {}, \
                 {} above {}) ({n} fallback frames)",
                c.front_vetoed,
                c.front_ground,
                c.low,
                c.ground,
                cfg.degenerate_low,
                c.high,
                cfg.degenerate_high
            );
        }
    }

    fn report(&self, publisher: &Publisher, rep: &mut Reporter, last: bool) {
        let published = self.shared.frames_published.load(Ordering::Relaxed);
        let dt = rep.last_report.elapsed().as_secs_f32();
        let frames = published - rep.published_at_report;
        let (p50, p99) = rep.stats.percentiles();
        let mut drops = [0u64; STAGES];
        drops[STAGE_SOURCE as usize] = self.shared.source_gaps.load(Ordering::Relaxed);
        drops[STAGE_GROUND as usize] = self.frames.drops();
        drops[STAGE_NETWORK as usize] = self.ground.drops();
        drops[STAGE_FUSION as usize] = self.trav.drops();
        // The obstacle grid and plane go out from the ground thread: nothing waits in front of
        // the publish step, so drops[STAGE_PUBLISH] stays 0.
        drops[STAGE_END_TO_END as usize] = drops[..STAGE_END_TO_END as usize].iter().sum();
        let mut header = FrameHeader::new(rep.last.seq, rep.last.capture_ns);
        header.status_flags =
            rep.last_flags | self.shared.rejected_flags.swap(0, Ordering::Relaxed);
        header.reference_id = rep.reference.0;
        header.reference_hash = rep.reference.1;
        let prev_fps = self.shared.status.lock().map(|s| s.fps).unwrap_or(0.0);
        let fps = if frames > 0 && dt > 0.0 {
            frames as f32 / dt
        } else if last {
            prev_fps
        } else {
            0.0
        };
        let status = Status {
            header,
            fps,
            stage_count: layout::STAGE_COUNT,
            latency_p50_ms: p50,
            latency_p99_ms: p99,
            frames_in: self.shared.frames_in.load(Ordering::Relaxed),
            frames_published: published,
            drops,
            frames_rejected: self.shared.frames_rejected.load(Ordering::Relaxed),
            publish_errors: self.shared.publish_errors.load(Ordering::Relaxed),
            network_fallbacks: self.shared.network_fallbacks.load(Ordering::Relaxed),
        };
        if let Err(e) = publisher.publish_status(&status) {
            self.failed(e);
        }
        if let Ok(mut s) = self.shared.status.lock() {
            *s = status;
        }
        if frames > 0 {
            rep.last_report = Instant::now();
            rep.published_at_report = published;
        }
    }
}
