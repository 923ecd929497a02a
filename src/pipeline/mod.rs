//! The service pipeline: one process, one thread per stage, joined by latest-wins slots.
//!
//! ```text
//!  source ──slot──▶ ground ──slot──▶ network ──slot──▶ publisher (fusion, bird's-eye, iceoryx2)
//!                     └─▶ iceoryx2 (obstacle grid + plane, own ports)
//! ```
//!
//! * **source** reads frames ([`crate::ingest::Source`]) into recycled [`Frame`] buffers.
//! * **ground** runs [`GroundStage`]; it publishes the obstacle grid (cells rendered straight
//!   into the shared-memory loan) and plane itself, before the network runs, through a
//!   [`GroundPublisher`](crate::publish::GroundPublisher) of its own, and hands the labels, depth
//!   and 256x256 masked image to the network.
//! * **network** runs the MOSTS engine on the masked image against the cached reference(s); a
//!   new reference (from a planner, via the publisher thread) takes effect on its next frame.
//! * **publisher** owns the other iceoryx2 ports ([`Publisher`](crate::publish::Publisher); ports
//!   are not `Send`), fuses geometry and texture straight into the loaned traversability image
//!   (falling back to geometry alone when the network vetoes the floor in front or its output is
//!   degenerate: [`failsafe`]),
//!   projects the bird's-eye grid straight into its loan, publishes status, and receives
//!   references.
//!
//! Every slot holds one item; a stage that is slower than its producer gets the newest frame and
//! the stale one is dropped and counted (`Status::drops`, per stage). In lossless mode
//! (`pipeline.lossless`, the demo) producers wait instead. All buffers exist after
//! [`Pipeline::start`]; the steady state allocates nothing (`tests/pipeline_alloc.rs`).

pub mod affinity;
pub mod birdseye;
pub mod failsafe;
pub mod floor_reference;
pub mod fusion;
pub mod looped;
mod publisher;
pub mod slot;
pub mod stages;
pub mod stats;

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::cloud::{CloudError, GroundStage};
use crate::config::{check_range, Config, ConfigError};
use crate::ingest::{Frame, ImuKind, IngestError, Next, Source};
use crate::nn::{Engine, NnError};
use crate::publish::payload::fnv1a64;
use crate::publish::{PublishError, Status};

/// The `[pipeline]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PipelineConfig {
    /// Producers wait for a slow stage instead of dropping frames (offline replay, the demo,
    /// tests). Default false: latest wins, drops are counted.
    pub lossless: bool,
    /// Status report period, milliseconds (0: with every frame).
    pub status_interval_ms: u32,
    /// Frames in each latency window (p50 / p99).
    pub latency_window_frames: usize,
    /// Append the network's probability map (256x256 bytes) to the traversability image.
    pub publish_probability: bool,
    /// How long a live source waits for a frame before the loop checks for shutdown, ms.
    pub source_timeout_ms: u32,
    /// Period of the systemd `STATUS=` line and the log line of `mosts run`, seconds.
    pub report_interval_s: f32,
    /// With `network_cpus` and `stage_cpus` both empty and at least 2 cores: pin the network
    /// thread to the last core and the source, ground and publisher threads to the others, so
    /// they never preempt the network (best effort, see `pipeline::affinity`).
    pub auto_affinity: bool,
    /// Cores the network thread may run on (empty: `auto_affinity` decides).
    pub network_cpus: Vec<usize>,
    /// Cores the source, ground and publisher threads may run on (empty: `auto_affinity`
    /// decides).
    pub stage_cpus: Vec<usize>,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        Self {
            lossless: false,
            status_interval_ms: 1000,
            latency_window_frames: 300,
            publish_probability: true,
            source_timeout_ms: 100,
            report_interval_s: 5.0,
            auto_affinity: false,
            network_cpus: Vec::new(),
            stage_cpus: Vec::new(),
        }
    }
}

impl PipelineConfig {
    /// Check value ranges.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_range(
            "pipeline.status_interval_ms",
            self.status_interval_ms,
            0,
            60_000,
        )?;
        check_range(
            "pipeline.latency_window_frames",
            self.latency_window_frames,
            1,
            100_000,
        )?;
        check_range(
            "pipeline.source_timeout_ms",
            self.source_timeout_ms,
            1,
            10_000,
        )?;
        check_range(
            "pipeline.report_interval_s",
            self.report_interval_s,
            0.1,
            3600.0,
        )?;
        for (key, cores) in [
            ("pipeline.network_cpus", &self.network_cpus),
            ("pipeline.stage_cpus", &self.stage_cpus),
        ] {
            for &c in cores {
                check_range(key, c, 0, MAX_CORE)?;
            }
        }
        Ok(())
    }
}

/// Largest core number accepted in `pipeline.network_cpus` / `stage_cpus` (the size of a Linux
/// CPU set, minus one).
const MAX_CORE: usize = 1023;

/// Errors that stop the pipeline (per-frame conditions are status flags, never errors).
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The iceoryx2 services could not be created.
    #[error(transparent)]
    Publish(#[from] PublishError),
    /// The ground stage rejected its configuration or the camera.
    #[error(transparent)]
    Ground(#[from] CloudError),
    /// The network rejected the reference image or input.
    #[error(transparent)]
    Network(#[from] NnError),
    /// The source failed before its first frame.
    #[error(transparent)]
    Source(#[from] IngestError),
    /// The source ended (or shutdown was requested) before its first frame.
    #[error("the source {0} delivered no frame")]
    NoFrame(String),
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A stage thread panicked or could not be started.
    #[error("pipeline thread {0}: {1}")]
    Thread(&'static str, String),
}

/// The reference texture(s) the network starts with.
#[derive(Debug, Clone)]
pub struct StartReference {
    /// Published `reference_id` (0 for the configured / embedded default).
    pub id: u64,
    /// RGB8 images (one, or several floor textures: a union).
    pub images: Vec<image::RgbImage>,
}

impl StartReference {
    /// The published hash: FNV-1a 64 of the image bytes (of the hashes, for several images).
    pub fn hash(&self) -> u64 {
        match self.images.as_slice() {
            [one] => fnv1a64(one.as_raw()),
            many => {
                let hs: Vec<u8> = many
                    .iter()
                    .flat_map(|i| fnv1a64(i.as_raw()).to_le_bytes())
                    .collect();
                fnv1a64(&hs)
            }
        }
    }
}

/// State the threads share with the supervisor.
#[derive(Debug, Default)]
pub struct Shared {
    /// Set to stop the source; the other stages drain and end.
    pub stop: AtomicBool,
    /// Frames read from the source.
    pub frames_in: AtomicU64,
    /// Frames whose traversability outputs were published.
    pub frames_published: AtomicU64,
    /// Frames the source skipped (gaps in its sequence numbers).
    pub source_gaps: AtomicU64,
    /// Input frames rejected (bad size, source errors).
    pub frames_rejected: AtomicU64,
    /// `layout::FLAG_*` of rejected frames not yet reported on the status service.
    pub rejected_flags: std::sync::atomic::AtomicU32,
    /// Per-frame publish failures (logged, not fatal).
    pub publish_errors: AtomicU64,
    /// Frames whose network verdict the fail-safe replaced by geometry (`failsafe`).
    pub network_fallbacks: AtomicU64,
    /// The publisher thread has ended.
    pub finished: AtomicBool,
    /// The latest status report.
    pub status: Mutex<Status>,
}

impl Shared {
    /// Count a per-frame publish failure; log the first and every 100th.
    pub fn publish_failed(&self, e: PublishError) {
        let n = self.publish_errors.fetch_add(1, Ordering::Relaxed) + 1;
        if n == 1 || n.is_multiple_of(100) {
            log::warn!("publish failed ({n} failures): {e}");
        }
    }

    /// Count one rejected input frame and remember its flags for the next status report.
    pub fn reject(&self, flags: u32) {
        self.frames_rejected.fetch_add(1, Ordering::Relaxed);
        self.rejected_flags.fetch_or(flags, Ordering::Relaxed);
    }
}

/// A running pipeline.
pub struct Pipeline {
    shared: Arc<Shared>,
    threads: Vec<(&'static str, JoinHandle<Result<(), PipelineError>>)>,
    started: Instant,
}

/// What [`Pipeline::join`] reports.
#[derive(Debug, Clone, Copy)]
pub struct Summary {
    /// The last status report (made at the end of the drain).
    pub status: Status,
    /// Wall time from start to the end of the drain, seconds.
    pub elapsed_s: f64,
    /// Frames rejected as invalid input.
    pub frames_rejected: u64,
}

impl Pipeline {
    /// Read the first frame (sizing every buffer from it), create the services on the publisher
    /// thread, cache the start reference and start the stage threads. `stop` may be set at any
    /// time (signal handler); while waiting for the first frame it makes `start` return
    /// [`PipelineError::NoFrame`].
    pub fn start(
        cfg: &Config,
        source: Box<dyn Source>,
        engine: Engine,
        reference: &StartReference,
        stop: Arc<AtomicBool>,
    ) -> Result<Self, PipelineError> {
        Self::start_with(cfg, source, engine, reference, stop, || {})
    }

    /// [`start`](Self::start), calling `services_ready` once the services exist, before the wait
    /// for the first frame (a live source may stay silent for a while: `mosts run` tells systemd
    /// it is ready at that point).
    pub fn start_with(
        cfg: &Config,
        mut source: Box<dyn Source>,
        mut engine: Engine,
        reference: &StartReference,
        stop: Arc<AtomicBool>,
        services_ready: impl FnOnce(),
    ) -> Result<Self, PipelineError> {
        cfg.validate()?;
        let shared = Arc::new(Shared::default());
        // The services first, so planners can connect while a live source warms up.
        let (tx, rx) = std::sync::mpsc::channel();
        let mut first = Frame::default();
        let parts = stages::Parts::new(cfg, &shared);
        let plan = affinity::Plan::for_this_machine(&cfg.pipeline);
        let (threshold, origin) = cfg.network.threshold_for(engine.meta());
        log::info!("drivable threshold {threshold} ({origin})");
        let publisher_thread = {
            let p = parts.publisher_part(cfg, threshold, &shared);
            let cores = plan.stages.clone();
            spawn("publisher", move || {
                affinity::pin_current("publisher", &cores);
                p.run(tx)
            })?
        };
        match rx.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                let _ = publisher_thread.join();
                return Err(e);
            }
            Err(_) => return Err(join_err("publisher", publisher_thread)),
        }
        services_ready();
        let mut threads = vec![("publisher", publisher_thread)];
        let abort = |threads: Vec<(&'static str, JoinHandle<_>)>, parts: &stages::Parts| {
            parts.close_all();
            for (_, t) in threads {
                let _ = t.join();
            }
        };
        // The first frame.
        let mut rejected_first = 0u64;
        let got = loop {
            if stop.load(Ordering::Relaxed) {
                break Ok(false);
            }
            match source.next_into(&mut first) {
                Ok(Next::Frame) => break Ok(true),
                Ok(Next::End) => break Ok(false),
                Ok(Next::Idle) => continue,
                Err(IngestError::FrameRejected { input, reason }) => {
                    // A malformed first frame does not stop the service: wait for a good one
                    // (logged on the first and every 100th, as the source stage does later).
                    rejected_first += 1;
                    if rejected_first == 1 || rejected_first.is_multiple_of(100) {
                        log::warn!(
                            "{input}: frame rejected before the first frame: {reason} \
                             ({rejected_first} rejected)"
                        );
                    }
                    shared.reject(crate::publish::layout::FLAG_INPUT_INVALID);
                    parts.ring();
                }
                Err(e) => break Err(e),
            }
        };
        match got {
            Ok(true) => {}
            Ok(false) => {
                let name = source.info().name.clone();
                abort(threads, &parts);
                return Err(PipelineError::NoFrame(name));
            }
            Err(e) => {
                abort(threads, &parts);
                return Err(e.into());
            }
        }
        let k = first.intrinsics;
        let mut stage = match GroundStage::new(cfg.ground.clone(), cfg.attitude.clone(), k) {
            Ok(s) => s,
            Err(e) => {
                abort(threads, &parts);
                return Err(e.into());
            }
        };
        let imu = source.info().imu;
        if imu == ImuKind::AccelOnly {
            log::info!(
                "source {} has no gyroscope: levelling from the accelerometer alone \
                 (attitude.accel_only_kp = {})",
                source.info().name,
                cfg.attitude.accel_only_kp
            );
        }
        stage.set_imu_kind(imu);
        if let Err(e) = stages::cache_reference(&mut engine, reference) {
            abort(threads, &parts);
            return Err(e.into());
        }
        let ground = parts.ground_part(cfg, stage, &k);
        let network = parts.network_part(engine, reference);
        let source_part = parts.source_part(source, first, stop);
        let cores = plan.network.clone();
        threads.push((
            "network",
            spawn("network", move || {
                affinity::pin_current("network", &cores);
                network.run()
            })?,
        ));
        // The ground thread opens its own ports (obstacle grid, plane) before frames flow.
        let (tx, rx) = std::sync::mpsc::channel();
        let cores = plan.stages.clone();
        let ground_thread = spawn("ground", move || {
            affinity::pin_current("ground", &cores);
            ground.run(tx)
        })?;
        match rx.recv() {
            Ok(Ok(())) => threads.push(("ground", ground_thread)),
            Ok(Err(e)) => {
                let _ = ground_thread.join();
                abort(threads, &parts);
                return Err(e);
            }
            Err(_) => {
                let e = join_err("ground", ground_thread);
                abort(threads, &parts);
                return Err(e);
            }
        }
        let cores = plan.stages.clone();
        threads.push((
            "source",
            spawn("source", move || {
                affinity::pin_current("source", &cores);
                source_part.run()
            })?,
        ));
        if plan != affinity::Plan::default() {
            log::info!(
                "threads pinned: network to cores {:?}, source / ground / publisher to {:?}",
                plan.network,
                plan.stages
            );
        }
        Ok(Self {
            shared,
            threads,
            started: Instant::now(),
        })
    }

    /// The shared counters and the latest status.
    pub fn shared(&self) -> &Arc<Shared> {
        &self.shared
    }

    /// Ask the source to stop; the stages drain what is in flight and end.
    pub fn stop(&self) {
        self.shared.stop.store(true, Ordering::Relaxed);
    }

    /// Whether every stage has ended (source finished and drained, or a fatal error).
    pub fn is_finished(&self) -> bool {
        self.shared.finished.load(Ordering::Relaxed)
    }

    /// Frames whose traversability outputs were published so far.
    pub fn frames_published(&self) -> u64 {
        self.shared.frames_published.load(Ordering::Relaxed)
    }

    /// The latest status report.
    pub fn status(&self) -> Status {
        *self.shared.status.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Wait for every thread (call [`stop`](Self::stop) first unless the source ends by itself).
    /// Returns the first error of any stage.
    pub fn join(self) -> Result<Summary, PipelineError> {
        let mut first_err = None;
        // Source first: it is the one that decides the end.
        for (name, t) in self.threads.into_iter().rev() {
            let r = t
                .join()
                .unwrap_or_else(|_| Err(PipelineError::Thread(name, "panicked".into())));
            if let Err(e) = r {
                first_err.get_or_insert(e);
            }
        }
        if let Some(e) = first_err {
            return Err(e);
        }
        let status = *self.shared.status.lock().unwrap_or_else(|e| e.into_inner());
        Ok(Summary {
            status,
            elapsed_s: self.started.elapsed().as_secs_f64(),
            frames_rejected: self.shared.frames_rejected.load(Ordering::Relaxed),
        })
    }
}

fn spawn<F>(
    name: &'static str,
    f: F,
) -> Result<JoinHandle<Result<(), PipelineError>>, PipelineError>
where
    F: FnOnce() -> Result<(), PipelineError> + Send + 'static,
{
    std::thread::Builder::new()
        .name(format!("mosts-{name}"))
        .spawn(f)
        .map_err(|e| PipelineError::Thread(name, e.to_string()))
}

fn join_err(name: &'static str, t: JoinHandle<Result<(), PipelineError>>) -> PipelineError {
    match t.join() {
        Ok(Err(e)) => e,
        Ok(Ok(())) => PipelineError::Thread(name, "ended before reporting".into()),
        Err(_) => PipelineError::Thread(name, "panicked".into()),
    }
}

/// How long the publisher thread sleeps between checks when nothing arrives.
pub(crate) const IDLE_WAIT: Duration = Duration::from_millis(20);
