//! The four stage threads of [`super::Pipeline`] and the packets they hand over.
//!
//! Every packet is a reusable buffer: a producer overwrites it (`clear` + `extend_from_slice`
//! into capacity kept from earlier frames) and swaps it through a [`Slot`]. Each function here is
//! the body of one thread; `run` returns when its input slot is closed and drained (or on a fatal
//! error), and always closes its slots on the way out so neighbours never wait forever.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::Sender;
use std::sync::Arc;
use std::time::{Duration, Instant};

use super::birdseye::BirdsEye;
use super::fusion::{fuse_geometry_only, quantize_probabilities, ProbUpsampler};
use super::slot::{Bell, Slot, Take};
use super::stats::StageStats;
use super::{PipelineConfig, PipelineError, Shared, StartReference, IDLE_WAIT};
use crate::cloud::{GroundOutput, GroundStage, GroundStatus, Plane};
use crate::config::Config;
use crate::ingest::{Frame, Intrinsics, Next, RgbImage, Source};
use crate::nn::{Engine, NnError};
use crate::publish::layout::{self, *};
use crate::publish::payload::{fnv1a64, STAGES};
use crate::publish::services::monotonic_ns;
use crate::publish::{
    FrameHeader, GridGeometry, GridKind, GroundPlane, PublishConfig, Publisher, Status,
};

/// Source -> ground.
#[derive(Debug, Default)]
pub struct FramePacket {
    /// The frame.
    pub frame: Frame,
    /// Monotonic stamp when the source delivered it, ns.
    pub t_source_ns: u64,
    /// Time spent obtaining it, ms.
    pub source_ms: f32,
    /// `layout::FLAG_*` raised before the ground stage.
    pub flags: u32,
}

/// What travels with a frame through every stage.
#[derive(Debug, Clone, Copy, Default)]
pub struct FrameMeta {
    /// Source frame id.
    pub seq: u64,
    /// Capture stamp (source clock), ns.
    pub capture_ns: u64,
    /// Monotonic stamp at the source's output, ns.
    pub t_source_ns: u64,
    /// `layout::FLAG_*`.
    pub flags: u32,
    /// Source latency, ms.
    pub source_ms: f32,
    /// Ground stage latency, ms.
    pub ground_ms: f32,
}

/// Ground -> publisher: the obstacle grid and plane, published before the network runs.
#[derive(Debug, Default)]
pub struct ObstaclePacket {
    /// Frame facts.
    pub meta: FrameMeta,
    /// Obstacle grid cells.
    pub cells: Vec<i8>,
    /// Grid geometry.
    pub geometry: Option<GridGeometry>,
    /// Ground plane payload.
    pub plane: GroundPlane,
}

/// Ground -> network (-> publisher inside [`TravPacket`]).
#[derive(Debug, Default)]
pub struct GroundPacket {
    /// Frame facts.
    pub meta: FrameMeta,
    /// `cloud::Label` per depth pixel.
    pub labels: Vec<u8>,
    /// Depth, units of `scale_m`.
    pub depth: Vec<u16>,
    /// Metres per depth unit.
    pub scale_m: f32,
    /// Depth intrinsics.
    pub intrinsics: Intrinsics,
    /// The masked image at the network's input size.
    pub masked_net: RgbImage,
    /// The floor plane (camera frame), if any.
    pub plane: Option<Plane>,
}

/// Network -> publisher.
#[derive(Debug, Default)]
pub struct TravPacket {
    /// The ground stage's part.
    pub ground: GroundPacket,
    /// Texture probabilities, `net x net` (valid when `net > 0`).
    pub prob: Vec<f32>,
    /// Network side (0: the network did not run).
    pub net: u32,
    /// Network latency, ms.
    pub network_ms: f32,
    /// Reference used.
    pub reference_id: u64,
    /// Its hash.
    pub reference_hash: u64,
}

/// Publisher -> network: a reference image a planner sent.
#[derive(Debug, Default)]
pub struct RefPacket {
    /// Sender's id.
    pub id: u64,
    /// FNV-1a 64 of `rgb`.
    pub hash: u64,
    /// Pixels.
    pub width: u32,
    /// Pixels.
    pub height: u32,
    /// RGB8.
    pub rgb: Vec<u8>,
}

fn copy_into<T: Copy>(dst: &mut Vec<T>, src: &[T]) {
    dst.clear();
    dst.extend_from_slice(src);
}

/// Layout flags for the ground stage's status bits.
pub fn ground_flags(s: GroundStatus) -> u32 {
    let mut f = 0;
    for (g, l) in [
        (GroundStatus::NO_PLANE, FLAG_NO_PLANE),
        (GroundStatus::TOO_FEW_POINTS, FLAG_TOO_FEW_POINTS),
        (GroundStatus::IMU_STALE, FLAG_IMU_STALE),
        (GroundStatus::IMU_MISSING, FLAG_IMU_MISSING),
        (GroundStatus::NO_DEPTH, FLAG_NO_DEPTH),
    ] {
        if s.contains(g) {
            f |= l;
        }
    }
    f
}

/// Cache the start reference(s) in the engine (embedding computed once).
pub fn cache_reference(engine: &mut Engine, reference: &StartReference) -> Result<(), NnError> {
    let n = engine.input_size();
    let inputs: Vec<Vec<f32>> = reference
        .images
        .iter()
        .map(|img| {
            let mut x = vec![0.0; n * n * 3];
            engine
                .prepare_rgb8(
                    img.as_raw(),
                    img.width() as usize,
                    img.height() as usize,
                    &mut x,
                )
                .map(|()| x)
        })
        .collect::<Result<_, _>>()?;
    let refs: Vec<&[f32]> = inputs.iter().map(|v| v.as_slice()).collect();
    engine.set_references(&refs)
}

/// The slots, created before the threads.
pub(super) struct Parts {
    frames: Arc<Slot<FramePacket>>,
    ground: Arc<Slot<GroundPacket>>,
    obstacles: Arc<Slot<ObstaclePacket>>,
    trav: Arc<Slot<TravPacket>>,
    refs: Arc<Slot<RefPacket>>,
    bell: Arc<Bell>,
    shared: Arc<Shared>,
}

impl Parts {
    pub(super) fn new(cfg: &Config, shared: &Arc<Shared>) -> Self {
        let l = cfg.pipeline.lossless;
        let bell = Bell::new();
        Self {
            frames: Arc::new(Slot::new(FramePacket::default(), l, None)),
            ground: Arc::new(Slot::new(GroundPacket::default(), l, None)),
            obstacles: Arc::new(Slot::new(ObstaclePacket::default(), l, Some(bell.clone()))),
            trav: Arc::new(Slot::new(TravPacket::default(), l, Some(bell.clone()))),
            // References: latest wins always (a newer reference replaces an unused older one).
            refs: Arc::new(Slot::new(RefPacket::default(), false, None)),
            bell,
            shared: shared.clone(),
        }
    }

    pub(super) fn close_all(&self) {
        self.frames.close();
        self.ground.close();
        self.obstacles.close();
        self.trav.close();
        self.refs.close();
    }

    pub(super) fn source_part(
        &self,
        source: Box<dyn Source>,
        first: Frame,
        stop: Arc<AtomicBool>,
    ) -> SourceStage {
        SourceStage {
            source,
            first: Some(first),
            out: self.frames.clone(),
            stop,
            shared_stop: Some(self.shared.clone()),
        }
    }

    pub(super) fn ground_part(
        &self,
        cfg: &Config,
        stage: GroundStage,
        k: &Intrinsics,
    ) -> GroundThread {
        GroundThread {
            shared: self.shared.clone(),
            output: GroundOutput::new(&cfg.ground, k),
            stage,
            input: self.frames.clone(),
            to_network: self.ground.clone(),
            to_publisher: self.obstacles.clone(),
            bell: self.bell.clone(),
        }
    }

    pub(super) fn network_part(&self, engine: Engine, reference: &StartReference) -> NetworkThread {
        let n = engine.input_size();
        NetworkThread {
            input_buf: vec![0.0; n * n * 3],
            ref_buf: vec![0.0; n * n * 3],
            engine,
            reference_id: reference.id,
            reference_hash: reference.hash(),
            input: self.ground.clone(),
            refs: self.refs.clone(),
            out: self.trav.clone(),
        }
    }

    pub(super) fn publisher_part(&self, cfg: &Config, shared: &Arc<Shared>) -> PublisherThread {
        PublisherThread {
            publish: cfg.publish.clone(),
            pipeline: cfg.pipeline.clone(),
            grid: cfg.ground.grid.clone(),
            threshold: cfg.network.drivable_threshold,
            shared: shared.clone(),
            frames: self.frames.clone(),
            ground: self.ground.clone(),
            obstacles: self.obstacles.clone(),
            trav: self.trav.clone(),
            refs: self.refs.clone(),
            bell: self.bell.clone(),
        }
    }
}

/// The source thread.
pub(super) struct SourceStage {
    source: Box<dyn Source>,
    first: Option<Frame>,
    out: Arc<Slot<FramePacket>>,
    stop: Arc<AtomicBool>,
    shared_stop: Option<Arc<Shared>>,
}

impl SourceStage {
    pub(super) fn run(mut self) -> Result<(), PipelineError> {
        let mut pkt = FramePacket::default();
        let mut pending = 0u32;
        let mut last_seq: Option<u64> = None;
        let mut errors = 0u64;
        let stopped = |s: &Self| {
            s.stop.load(Ordering::Relaxed)
                || s.shared_stop
                    .as_ref()
                    .is_some_and(|x| x.stop.load(Ordering::Relaxed))
        };
        loop {
            let t0 = Instant::now();
            if let Some(f) = self.first.take() {
                pkt.frame = f;
            } else {
                if stopped(&self) {
                    break;
                }
                match self.source.next_into(&mut pkt.frame) {
                    Ok(Next::Frame) => {}
                    Ok(Next::End) => break,
                    Ok(Next::Idle) => continue,
                    Err(e) => {
                        pending |= FLAG_INPUT_INVALID;
                        errors += 1;
                        if errors == 1 || errors.is_multiple_of(100) {
                            log::warn!("source {}: {e} ({errors} errors)", self.source.info().name);
                        }
                        if let Some(s) = &self.shared_stop {
                            s.frames_rejected.fetch_add(1, Ordering::Relaxed);
                        }
                        std::thread::sleep(Duration::from_millis(10));
                        continue;
                    }
                }
            }
            pkt.source_ms = t0.elapsed().as_secs_f32() * 1e3;
            pkt.t_source_ns = monotonic_ns();
            pkt.flags = std::mem::take(&mut pending);
            if let Some(s) = &self.shared_stop {
                s.frames_in.fetch_add(1, Ordering::Relaxed);
                if let Some(prev) = last_seq {
                    let gap = pkt.frame.seq.saturating_sub(prev + 1);
                    s.source_gaps.fetch_add(gap, Ordering::Relaxed);
                }
            }
            last_seq = Some(pkt.frame.seq);
            if !self.out.put(&mut pkt) {
                break;
            }
        }
        self.out.close();
        Ok(())
    }
}

/// The ground thread.
pub(super) struct GroundThread {
    shared: Arc<Shared>,
    stage: GroundStage,
    output: GroundOutput,
    input: Arc<Slot<FramePacket>>,
    to_network: Arc<Slot<GroundPacket>>,
    to_publisher: Arc<Slot<ObstaclePacket>>,
    bell: Arc<Bell>,
}

/// Pitch and roll (radians) from a gravity direction in the camera frame (see `ingest::synthetic`:
/// gravity = (sin roll cos pitch, cos roll cos pitch, sin pitch)).
pub fn pitch_roll(g: glam::Vec3) -> (f32, f32) {
    let g = g.normalize_or_zero();
    (g.z.clamp(-1.0, 1.0).asin(), g.x.atan2(g.y))
}

impl GroundThread {
    pub(super) fn run(mut self) -> Result<(), PipelineError> {
        let mut pkt = FramePacket::default();
        let mut gp = GroundPacket::default();
        let mut op = ObstaclePacket::default();
        let mut pending = 0u32;
        let mut rejected = 0u64;
        loop {
            match self.input.take(&mut pkt, Duration::from_millis(200)) {
                Take::Item => {}
                Take::Empty => continue,
                Take::Closed => break,
            }
            let f = &pkt.frame;
            let mut flags = pkt.flags | std::mem::take(&mut pending);
            if f.imu
                .iter()
                .any(|s| !s.accel_mps2.is_finite() || !s.gyro_radps.is_finite())
            {
                flags |= FLAG_IMU_INVALID;
            }
            if let Err(e) = self.stage.process(f, &mut self.output) {
                // A wrong-size or malformed frame: flagged on the next output, never fatal.
                rejected += 1;
                if rejected == 1 || rejected.is_multiple_of(100) {
                    log::warn!("frame {} rejected: {e} ({rejected} rejected)", f.seq);
                }
                pending |= flags | FLAG_INPUT_INVALID;
                self.shared.frames_rejected.fetch_add(1, Ordering::Relaxed);
                self.shared
                    .rejected_flags
                    .fetch_or(flags | FLAG_INPUT_INVALID, Ordering::Relaxed);
                self.bell.ring();
                continue;
            }
            let out = &self.output;
            flags |= ground_flags(out.status);
            let meta = FrameMeta {
                seq: f.seq,
                capture_ns: f.capture_ns,
                t_source_ns: pkt.t_source_ns,
                flags,
                source_ms: pkt.source_ms,
                ground_ms: out.timings.total_ns as f32 * 1e-6,
            };
            // Obstacle grid and plane first: the publisher sends them at once.
            op.meta = meta;
            copy_into(&mut op.cells, &out.grid.data);
            op.geometry = Some(super::birdseye::grid_geometry(&out.grid));
            let (pitch, roll) = pitch_roll(out.gravity);
            let plane = out.plane.unwrap_or(Plane {
                normal: glam::Vec3::ZERO,
                d: 0.0,
            });
            op.plane = GroundPlane {
                header: FrameHeader::new(f.seq, f.capture_ns),
                normal: plane.normal.to_array(),
                d_m: plane.d,
                pitch_rad: pitch,
                roll_rad: roll,
                camera_height_m: plane.d,
                inliers: out.counts.inliers as u32,
                points: out.counts.candidates as u32,
                reserved: 0,
            };
            if !self.to_publisher.put(&mut op) {
                break;
            }
            gp.meta = meta;
            copy_into(&mut gp.labels, &out.labels);
            copy_into(&mut gp.depth, &f.depth.data);
            gp.scale_m = f.depth.scale_m;
            gp.intrinsics = f.intrinsics;
            gp.masked_net.width = out.masked_net.width;
            gp.masked_net.height = out.masked_net.height;
            copy_into(&mut gp.masked_net.data, &out.masked_net.data);
            gp.plane = out.plane;
            if !self.to_network.put(&mut gp) {
                break;
            }
        }
        self.input.close();
        self.to_network.close();
        self.to_publisher.close();
        Ok(())
    }
}

/// The network thread.
pub(super) struct NetworkThread {
    engine: Engine,
    input_buf: Vec<f32>,
    ref_buf: Vec<f32>,
    reference_id: u64,
    reference_hash: u64,
    input: Arc<Slot<GroundPacket>>,
    refs: Arc<Slot<RefPacket>>,
    out: Arc<Slot<TravPacket>>,
}

impl NetworkThread {
    /// Cache `rp` (embedding computed once); false when the engine rejects it.
    fn use_reference(&mut self, rp: &RefPacket) -> bool {
        let r = self
            .engine
            .prepare_rgb8(
                &rp.rgb,
                rp.width as usize,
                rp.height as usize,
                &mut self.ref_buf,
            )
            .and_then(|()| self.engine.set_reference(&self.ref_buf));
        match r {
            Ok(()) => {
                self.reference_id = rp.id;
                self.reference_hash = rp.hash;
                log::info!(
                    "reference {} ({}x{}, hash {:016x}) in use",
                    rp.id,
                    rp.width,
                    rp.height,
                    rp.hash
                );
                true
            }
            Err(e) => {
                log::warn!("reference {} rejected: {e}", rp.id);
                false
            }
        }
    }

    pub(super) fn run(mut self) -> Result<(), PipelineError> {
        let mut tp = TravPacket::default();
        let mut rp = RefPacket::default();
        let mut changed = false;
        loop {
            match self.input.take(&mut tp.ground, Duration::from_millis(50)) {
                Take::Item => {}
                Take::Empty => continue,
                Take::Closed => break,
            }
            // A reference that arrived before this frame takes effect with it (checked after the
            // take, so one put while this thread waited is not missed).
            if self.refs.try_take(&mut rp) == Take::Item {
                changed |= self.use_reference(&rp);
            }
            let t0 = Instant::now();
            let g = &tp.ground;
            let n = self.engine.input_size();
            tp.net = 0;
            if g.plane.is_some() && g.masked_net.width > 0 {
                let r = self
                    .engine
                    .prepare_rgb8(
                        &g.masked_net.data,
                        g.masked_net.width as usize,
                        g.masked_net.height as usize,
                        &mut self.input_buf,
                    )
                    .and_then(|()| self.engine.forward_query(&self.input_buf));
                match r {
                    Ok(prob) => {
                        copy_into(&mut tp.prob, prob);
                        tp.net = n as u32;
                    }
                    Err(e) => log::warn!("frame {}: network failed: {e}", g.meta.seq),
                }
            }
            if tp.net == 0 {
                tp.ground.meta.flags |= FLAG_NO_TEXTURE;
            }
            if changed {
                tp.ground.meta.flags |= FLAG_REFERENCE_CHANGED;
                changed = false;
            }
            tp.reference_id = self.reference_id;
            tp.reference_hash = self.reference_hash;
            tp.network_ms = t0.elapsed().as_secs_f32() * 1e3;
            if !self.out.put(&mut tp) {
                break;
            }
        }
        self.input.close();
        self.out.close();
        Ok(())
    }
}

/// The publisher thread (owns the iceoryx2 ports).
pub(super) struct PublisherThread {
    publish: PublishConfig,
    pipeline: PipelineConfig,
    grid: crate::cloud::GridConfig,
    threshold: f32,
    shared: Arc<Shared>,
    frames: Arc<Slot<FramePacket>>,
    ground: Arc<Slot<GroundPacket>>,
    obstacles: Arc<Slot<ObstaclePacket>>,
    trav: Arc<Slot<TravPacket>>,
    refs: Arc<Slot<RefPacket>>,
    bell: Arc<Bell>,
}

/// Buffers and tables of the publisher thread, built with the first frame.
struct Fusion {
    up: ProbUpsampler,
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
        let publisher = match Publisher::create(&self.publish) {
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
        self.obstacles.close();
        self.trav.close();
        self.refs.close();
    }

    fn serve(&self, publisher: &Publisher) -> Result<(), PipelineError> {
        let mut op = ObstaclePacket::default();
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
        let (mut obstacles_open, mut trav_open) = (true, true);
        let mut idle_since = Instant::now();
        while obstacles_open || trav_open {
            let mut worked = false;
            match self.obstacles.try_take(&mut op) {
                Take::Item => {
                    worked = true;
                    self.publish_obstacles(publisher, &op);
                }
                Take::Closed => obstacles_open = false,
                Take::Empty => {}
            }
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
            if obstacles_open || trav_open {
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
        let n = self.shared.publish_errors.fetch_add(1, Ordering::Relaxed) + 1;
        if n == 1 || n.is_multiple_of(100) {
            log::warn!("publish failed ({n} failures): {e}");
        }
    }

    fn publish_obstacles(&self, publisher: &Publisher, op: &ObstaclePacket) {
        let Some(geometry) = op.geometry else { return };
        let m = &op.meta;
        match publisher.loan_grid(GridKind::Obstacles, &geometry) {
            Ok(mut loan) => {
                let fh = loan.frame_mut();
                fh.source_frame_id = m.seq;
                fh.capture_ns = m.capture_ns;
                fh.status_flags = m.flags;
                // The obstacle grid does not depend on the reference: report none.
                loan.data_mut().copy_from_slice(&op.cells);
                if let Err(e) = loan.send() {
                    self.failed(e);
                }
            }
            Err(e) => self.failed(e),
        }
        let mut plane = op.plane;
        plane.header.status_flags = m.flags;
        if let Err(e) = publisher.publish_ground_plane(&plane) {
            self.failed(e);
        }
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
        for fh in [image.frame_mut(), grid.frame_mut()] {
            fh.source_frame_id = g.meta.seq;
            fh.capture_ns = g.meta.capture_ns;
            fh.status_flags = flags;
            fh.reference_id = tp.reference_id;
            fh.reference_hash = tp.reference_hash;
        }
        {
            let tf = Instant::now();
            let (classes, probs) = image.planes_mut();
            if net > 0 {
                fu.up.fuse(&g.labels, &tp.prob, self.threshold, classes);
                if with_prob {
                    quantize_probabilities(&tp.prob, probs);
                }
            } else {
                fuse_geometry_only(&g.labels, classes);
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
        drops[STAGE_PUBLISH as usize] = self.obstacles.drops();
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
