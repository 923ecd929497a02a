//! The source, ground and network stage threads of [`super::Pipeline`] and the packets they hand
//! over (the publisher thread is in `publisher.rs`).
//!
//! Every packet is a reusable buffer: a producer overwrites it (`clear` + `extend_from_slice`
//! into capacity kept from earlier frames) and swaps it through a [`Slot`]. Each function here is
//! the body of one thread; `run` returns when its input slot is closed and drained (or on a fatal
//! error), and always closes its slots on the way out so neighbours never wait forever.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::Sender;
use std::sync::Arc;
use std::time::{Duration, Instant};

use super::publisher::PublisherThread;
use super::slot::{Bell, Slot, Take};
use super::{PipelineError, Shared, StartReference};
use crate::cloud::{GridConfig, GroundOutput, GroundStage, GroundStatus, Plane};
use crate::config::Config;
use crate::ingest::{Frame, IngestError, Intrinsics, Next, RgbImage, Source};
use crate::nn::{Engine, NnError};
use crate::publish::layout::*;
use crate::publish::services::monotonic_ns;
use crate::publish::{FrameHeader, GroundPlane, GroundPublisher, PublishConfig};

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

pub(super) fn copy_into<T: Copy>(dst: &mut Vec<T>, src: &[T]) {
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
            trav: Arc::new(Slot::new(TravPacket::default(), l, Some(bell.clone()))),
            // References: latest wins always (a newer reference replaces an unused older one).
            refs: Arc::new(Slot::new(RefPacket::default(), false, None)),
            bell,
            shared: shared.clone(),
        }
    }

    /// Wake the publisher (a rejected frame to report).
    pub(super) fn ring(&self) {
        self.bell.ring();
    }

    pub(super) fn close_all(&self) {
        self.frames.close();
        self.ground.close();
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
            bell: self.bell.clone(),
        }
    }

    pub(super) fn ground_part(
        &self,
        cfg: &Config,
        stage: GroundStage,
        k: &Intrinsics,
    ) -> GroundThread {
        let mut output = GroundOutput::new(&cfg.ground, k);
        // The grid cells are rendered straight into the shared-memory loan.
        output.grid.set_external_cells(true);
        GroundThread {
            shared: self.shared.clone(),
            publish: cfg.publish.clone(),
            grid: cfg.ground.grid.clone(),
            output,
            stage,
            input: self.frames.clone(),
            to_network: self.ground.clone(),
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

    pub(super) fn publisher_part(
        &self,
        cfg: &Config,
        threshold: f32,
        shared: &Arc<Shared>,
    ) -> PublisherThread {
        PublisherThread {
            publish: cfg.publish.clone(),
            pipeline: cfg.pipeline.clone(),
            grid: cfg.ground.grid.clone(),
            threshold,
            fail_safe: cfg.network.fail_safe.clone(),
            shared: shared.clone(),
            frames: self.frames.clone(),
            ground: self.ground.clone(),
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
    bell: Arc<Bell>,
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
                            s.reject(FLAG_INPUT_INVALID);
                            self.bell.ring();
                        }
                        // One malformed frame: go on with the next at once. Any other error may
                        // persist: do not spin on it.
                        if !matches!(e, IngestError::FrameRejected { .. }) {
                            std::thread::sleep(Duration::from_millis(10));
                        }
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

/// The ground thread; it publishes the obstacle grid and plane itself.
pub(super) struct GroundThread {
    shared: Arc<Shared>,
    publish: PublishConfig,
    grid: GridConfig,
    stage: GroundStage,
    output: GroundOutput,
    input: Arc<Slot<FramePacket>>,
    to_network: Arc<Slot<GroundPacket>>,
    bell: Arc<Bell>,
}

/// Pitch and roll (radians) from a gravity direction in the camera frame (see `ingest::synthetic`:
/// gravity = (sin roll cos pitch, cos roll cos pitch, sin pitch)).
pub fn pitch_roll(g: glam::Vec3) -> (f32, f32) {
    let g = g.normalize_or_zero();
    (g.z.clamp(-1.0, 1.0).asin(), g.x.atan2(g.y))
}

impl GroundThread {
    /// Create the obstacle grid / plane publisher on this thread (ports are not `Send`), report
    /// on `ready`, then serve.
    pub(super) fn run(
        mut self,
        ready: Sender<Result<(), PipelineError>>,
    ) -> Result<(), PipelineError> {
        let publisher = match GroundPublisher::create(&self.publish) {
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
        self.serve(&publisher);
        self.close();
        Ok(())
    }

    fn close(&self) {
        self.input.close();
        self.to_network.close();
    }

    fn serve(&mut self, publisher: &GroundPublisher) {
        let mut pkt = FramePacket::default();
        let mut gp = GroundPacket::default();
        let mut pending = 0u32;
        let mut rejected = 0u64;
        loop {
            match self.input.take(&mut pkt, Duration::from_millis(100)) {
                Take::Item => {}
                Take::Empty => {
                    // Idle source: serve late-joining subscribers their history.
                    if let Err(e) = publisher.update_connections() {
                        log::warn!("{e}");
                    }
                    continue;
                }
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
                self.shared.reject(flags | FLAG_INPUT_INVALID);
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
            // Obstacle grid and plane first, before the network runs: the cells are rendered
            // straight into the loan (no map is copied), the plane is sent by value.
            self.publish_obstacles(publisher, &meta);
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
    }

    fn publish_obstacles(&self, publisher: &GroundPublisher, m: &FrameMeta) {
        let out = &self.output;
        let geometry = super::birdseye::grid_geometry(&out.grid);
        match publisher.loan_obstacle_grid(&geometry) {
            Ok(mut loan) => {
                let fh = loan.frame_mut();
                fh.source_frame_id = m.seq;
                fh.capture_ns = m.capture_ns;
                fh.status_flags = m.flags;
                // The obstacle grid does not depend on the reference: report none.
                out.grid.cells_into(&self.grid, loan.data_mut());
                if let Err(e) = loan.send() {
                    self.shared.publish_failed(e);
                }
            }
            Err(e) => self.shared.publish_failed(e),
        }
        let (pitch, roll) = pitch_roll(out.gravity);
        let plane = out.plane.unwrap_or(Plane {
            normal: glam::Vec3::ZERO,
            d: 0.0,
        });
        let mut header = FrameHeader::new(m.seq, m.capture_ns);
        header.status_flags = m.flags;
        let payload = GroundPlane {
            header,
            normal: plane.normal.to_array(),
            d_m: plane.d,
            pitch_rad: pitch,
            roll_rad: roll,
            camera_height_m: plane.d,
            inliers: out.counts.inliers as u32,
            points: out.counts.candidates as u32,
            reserved: 0,
        };
        if let Err(e) = publisher.publish_ground_plane(&payload) {
            self.shared.publish_failed(e);
        }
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
