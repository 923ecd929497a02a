//! The planner-side subscriber API (`mosts::client`). Depends on the payload types and service
//! settings of [`crate::publish`] only, never on the pipeline stages.
//!
//! ```no_run
//! use std::time::Duration;
//! use mosts::client::{Client, Wait};
//! use mosts::publish::PublishConfig;
//!
//! let client = Client::open(&PublishConfig::default())?;
//! loop {
//!     match client.wait(Duration::from_millis(500))? {
//!         Wait::Ready => {}
//!         Wait::Timeout => continue,
//!         Wait::Interrupted => break,
//!     }
//!     while let Some(grid) = client.obstacle_grid.receive()? {
//!         // `grid` borrows the shared memory: no copy of the map.
//!         println!("seq {} {}x{}", grid.header().header.sequence, grid.header().width, grid.header().height);
//!     }
//! }
//! # Ok::<(), mosts::client::ClientError>(())
//! ```
//!
//! Views returned by `receive` borrow a sample in shared memory; each subscriber may hold
//! `max_borrowed` of them at once (config `[publish.<service>]`), so drop them when done. A client
//! survives a restart of the service: its subscribers reconnect to the new publisher by themselves.
//! Not `Send` (iceoryx2 ports hold `Rc`): open it on the thread that reads.

pub mod grid;

use std::cell::OnceCell;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher as IoxPublisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::waitset::WaitSetRunResult;
use iceoryx2_bb_posix::signal::SignalHandler;

use crate::publish::payload::{
    fnv1a64, FrameHeader, GridHeader, GroundPlane, ReferenceHeader, Status,
    TraversabilityImageHeader,
};
use crate::publish::services::{
    self, event_id, monotonic_ns, EventService, FixedService, Ipc, SliceService,
};
use crate::publish::{layout, PublishConfig, PublishError, ServiceQos};

/// Errors of the subscriber API; each names the service.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// Opening the node or a service failed (names the service and carries iceoryx2's error).
    #[error(transparent)]
    Open(#[from] PublishError),
    /// An iceoryx2 operation failed at run time.
    #[error("iceoryx2 service {service}: {op} failed: {source}")]
    Ipc {
        /// Full service name.
        service: String,
        /// What was attempted.
        op: &'static str,
        /// iceoryx2's error.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A received sample does not match its header (wrong layout version, sizes).
    #[error("iceoryx2 service {service}: malformed sample: {reason}")]
    Malformed {
        /// Full service name.
        service: String,
        /// What is wrong, with the values.
        reason: String,
    },
    /// A reference image to send is empty, too large, or its byte count does not match.
    #[error("reference image {width}x{height} with {bytes} bytes is invalid: {reason}")]
    InvalidReference {
        /// Pixels.
        width: u32,
        /// Pixels.
        height: u32,
        /// Bytes given.
        bytes: usize,
        /// Why.
        reason: &'static str,
    },
}

fn ipc_err<'a, E: std::error::Error + Send + Sync + 'static>(
    service: &'a str,
    op: &'static str,
) -> impl FnOnce(E) -> ClientError + 'a {
    move |e| ClientError::Ipc {
        service: service.to_string(),
        op,
        source: Box::new(e),
    }
}

fn check_version(service: &str, h: &FrameHeader) -> Result<(), ClientError> {
    if h.layout_version != layout::LAYOUT_VERSION {
        return Err(ClientError::Malformed {
            service: service.to_string(),
            reason: format!(
                "layout version {} (this client reads {})",
                h.layout_version,
                layout::LAYOUT_VERSION
            ),
        });
    }
    Ok(())
}

/// A traversability image in shared memory.
pub struct ImageView {
    sample: Sample<Ipc, [u8], TraversabilityImageHeader>,
}

impl ImageView {
    /// The header.
    pub fn header(&self) -> &TraversabilityImageHeader {
        self.sample.user_header()
    }

    /// Per-pixel classes (`layout::CLASS_*`), row-major, `width * height`.
    pub fn classes(&self) -> &[u8] {
        let h = self.header();
        &self.sample.payload()[..h.width as usize * h.height as usize]
    }

    /// Texture probability map (`value / 255`), when published.
    pub fn probability(&self) -> Option<&[u8]> {
        let h = self.header();
        if h.prob_width == 0 || h.prob_height == 0 {
            return None;
        }
        let off = h.prob_offset as usize;
        Some(&self.sample.payload()[off..off + h.prob_width as usize * h.prob_height as usize])
    }

    fn validate(&self, service: &str) -> Result<(), ClientError> {
        let h = self.header();
        check_version(service, &h.header)?;
        let classes = h.width as usize * h.height as usize;
        let prob = h.prob_width as usize * h.prob_height as usize;
        let ok = h.prob_offset as usize == classes && self.sample.payload().len() == classes + prob;
        if !ok {
            return Err(ClientError::Malformed {
                service: service.to_string(),
                reason: format!(
                    "{}x{} classes + {}x{} probability at {} in {} bytes",
                    h.width,
                    h.height,
                    h.prob_width,
                    h.prob_height,
                    h.prob_offset,
                    self.sample.payload().len()
                ),
            });
        }
        Ok(())
    }
}

/// A bird's-eye grid in shared memory.
pub struct GridView {
    sample: Sample<Ipc, [i8], GridHeader>,
}

impl GridView {
    /// The header (geometry, see [`GridHeader`]).
    pub fn header(&self) -> &GridHeader {
        self.sample.user_header()
    }

    /// Cells (`layout::CELL_*`), row-major, `width * height`.
    pub fn cells(&self) -> &[i8] {
        self.sample.payload()
    }

    /// The grid as a geometry-aware borrowed map (distance and corridor queries).
    pub fn map(&self) -> grid::GridMap<'_> {
        grid::GridMap::new(self.header(), self.cells())
    }

    fn validate(&self, service: &str) -> Result<(), ClientError> {
        let h = self.header();
        check_version(service, &h.header)?;
        let n = h.width as usize * h.height as usize;
        if self.cells().len() != n || !(h.resolution_m.is_finite() && h.resolution_m > 0.0) {
            return Err(ClientError::Malformed {
                service: service.to_string(),
                reason: format!(
                    "{}x{} cells at {} m in {} bytes",
                    h.width,
                    h.height,
                    h.resolution_m,
                    self.cells().len()
                ),
            });
        }
        Ok(())
    }
}

/// A typed subscriber of one slice service; `V` is the view it hands out.
pub struct SliceSubscriber<
    T: core::fmt::Debug + ZeroCopySend + Copy + 'static,
    H: core::fmt::Debug + ZeroCopySend + 'static,
> {
    name: String,
    _service: SliceService<T, H>,
    port: Subscriber<Ipc, [T], H>,
}

/// A typed subscriber of one fixed-struct service.
pub struct FixedSubscriber<T: core::fmt::Debug + ZeroCopySend + Copy + 'static> {
    name: String,
    _service: FixedService<T>,
    port: Subscriber<Ipc, T, ()>,
}

/// Subscriber buffer size and history request for `qos`, kept within the limits the service was
/// created with (another process may have created it with other limits).
fn subscriber_sizes(
    qos: &ServiceQos,
    sc: &iceoryx2::service::static_config::publish_subscribe::StaticConfig,
) -> (usize, usize) {
    let buffer = qos.buffer_size.min(sc.subscriber_max_buffer_size());
    (buffer, qos.history_size.min(sc.history_size()).min(buffer))
}

impl<T, H> SliceSubscriber<T, H>
where
    T: core::fmt::Debug + ZeroCopySend + Copy + 'static,
    H: core::fmt::Debug + ZeroCopySend + 'static,
{
    fn open(
        node: &Node<Ipc>,
        cfg: &PublishConfig,
        suffix: &str,
        qos: &ServiceQos,
    ) -> Result<Self, ClientError> {
        let (name, service) = services::open_existing_or_create_slice::<T, H, Ipc>(
            node,
            cfg,
            suffix,
            qos,
            services::output_limits(cfg),
        )?;
        let (buffer, history) = subscriber_sizes(qos, service.static_config());
        let port = service
            .subscriber_builder()
            .buffer_size(buffer)
            .history_request(history)
            .create()
            .map_err(PublishError::ipc(&name, "create subscriber"))?;
        Ok(Self {
            name,
            _service: service,
            port,
        })
    }

    /// Full service name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Whether a sample is waiting.
    pub fn has_samples(&self) -> Result<bool, ClientError> {
        self.port
            .has_samples()
            .map_err(ipc_err(&self.name, "has_samples"))
    }

    fn receive_raw(&self) -> Result<Option<Sample<Ipc, [T], H>>, ClientError> {
        self.port.receive().map_err(ipc_err(&self.name, "receive"))
    }
}

impl SliceSubscriber<u8, TraversabilityImageHeader> {
    /// The next queued image (oldest first), or `None`. Never blocks.
    pub fn receive(&self) -> Result<Option<ImageView>, ClientError> {
        let Some(sample) = self.receive_raw()? else {
            return Ok(None);
        };
        let v = ImageView { sample };
        v.validate(&self.name)?;
        Ok(Some(v))
    }

    /// The newest queued image, dropping older ones, or `None`.
    pub fn latest(&self) -> Result<Option<ImageView>, ClientError> {
        let mut newest = None;
        while let Some(v) = self.receive()? {
            newest = Some(v);
        }
        Ok(newest)
    }
}

impl SliceSubscriber<i8, GridHeader> {
    /// The next queued grid (oldest first), or `None`. Never blocks.
    pub fn receive(&self) -> Result<Option<GridView>, ClientError> {
        let Some(sample) = self.receive_raw()? else {
            return Ok(None);
        };
        let v = GridView { sample };
        v.validate(&self.name)?;
        Ok(Some(v))
    }

    /// The newest queued grid, dropping older ones, or `None`.
    pub fn latest(&self) -> Result<Option<GridView>, ClientError> {
        let mut newest = None;
        while let Some(v) = self.receive()? {
            newest = Some(v);
        }
        Ok(newest)
    }
}

impl<T> FixedSubscriber<T>
where
    T: core::fmt::Debug + ZeroCopySend + Copy + crate::publish::payload::WithFrameHeader + 'static,
{
    fn open(
        node: &Node<Ipc>,
        cfg: &PublishConfig,
        suffix: &str,
        qos: &ServiceQos,
    ) -> Result<Self, ClientError> {
        let (name, service) = services::open_existing_or_create_fixed::<T, Ipc>(
            node,
            cfg,
            suffix,
            qos,
            services::output_limits(cfg),
        )?;
        let (buffer, history) = subscriber_sizes(qos, service.static_config());
        let port = service
            .subscriber_builder()
            .buffer_size(buffer)
            .history_request(history)
            .create()
            .map_err(PublishError::ipc(&name, "create subscriber"))?;
        Ok(Self {
            name,
            _service: service,
            port,
        })
    }

    /// Full service name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Whether a sample is waiting.
    pub fn has_samples(&self) -> Result<bool, ClientError> {
        self.port
            .has_samples()
            .map_err(ipc_err(&self.name, "has_samples"))
    }

    /// The next queued value (a copy: these structs are small), or `None`. Never blocks.
    pub fn receive(&self) -> Result<Option<T>, ClientError> {
        let Some(sample) = self
            .port
            .receive()
            .map_err(ipc_err(&self.name, "receive"))?
        else {
            return Ok(None);
        };
        let v = *sample.payload();
        check_version(&self.name, v.frame_header())?;
        Ok(Some(v))
    }

    /// The newest queued value, or `None`.
    pub fn latest(&self) -> Result<Option<T>, ClientError> {
        let mut newest = None;
        while let Some(v) = self.receive()? {
            newest = Some(v);
        }
        Ok(newest)
    }
}

/// What [`Client::wait`] saw.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wait {
    /// At least one subscriber has a sample (or an event arrived).
    Ready,
    /// Nothing arrived within the timeout.
    Timeout,
    /// SIGINT or SIGTERM was received while waiting.
    Interrupted,
}

struct ReferenceSender {
    name: String,
    _service: SliceService<u8, ReferenceHeader>,
    port: IoxPublisher<Ipc, [u8], ReferenceHeader>,
    events_name: String,
    _events: EventService,
    notifier: Notifier<Ipc>,
}

/// A planner's connection to the mosts services.
pub struct Client {
    cfg: PublishConfig,
    node: Node<Ipc>,
    /// Traversability images.
    pub traversability_image: SliceSubscriber<u8, TraversabilityImageHeader>,
    /// Bird's-eye traversability grids.
    pub traversability_grid: SliceSubscriber<i8, GridHeader>,
    /// Obstacle grids (depth only).
    pub obstacle_grid: SliceSubscriber<i8, GridHeader>,
    /// Ground plane and attitude.
    pub ground_plane: FixedSubscriber<GroundPlane>,
    /// Pipeline status.
    pub status: FixedSubscriber<Status>,
    events_name: String,
    _events: EventService,
    listener: Listener<Ipc>,
    waitset: WaitSet<Ipc>,
    reference: OnceCell<ReferenceSender>,
    reference_sequence: std::cell::Cell<u64>,
}

/// A SIGINT / SIGTERM that came while [`Client::open`] installed iceoryx2's capture
/// ([`services::capture_termination_signals`]); reported by the next [`Client::stop_requested`] or
/// [`Client::wait`].
static STOP_BEFORE_OPEN: AtomicBool = AtomicBool::new(false);

impl Client {
    /// Open every output service under the configured prefix and root as it exists (whatever
    /// queue limits the service was configured with), or create it with this `cfg`'s settings when
    /// the service is not running yet; then the service must use settings no larger than these.
    ///
    /// The first `open` in a process installs iceoryx2's SIGINT / SIGTERM capture, which
    /// [`Client::stop_requested`] and [`Client::wait`] report, before it creates anything: a
    /// signal during `open` is reported afterwards, never fatal. An application with handlers of
    /// its own installs them after this, chaining to iceoryx2's (signal-hook does): iceoryx2
    /// installs its capture with a plain `sigaction`, which replaces any handler installed before.
    pub fn open(cfg: &PublishConfig) -> Result<Self, ClientError> {
        if services::capture_termination_signals() {
            STOP_BEFORE_OPEN.store(true, Ordering::Relaxed);
        }
        let node =
            services::create_node::<Ipc>(cfg, &format!("mosts-client-{}", std::process::id()))?;
        let traversability_image = SliceSubscriber::open(
            &node,
            cfg,
            layout::SERVICE_TRAVERSABILITY_IMAGE,
            &cfg.traversability_image,
        )?;
        let traversability_grid = SliceSubscriber::open(
            &node,
            cfg,
            layout::SERVICE_TRAVERSABILITY_GRID,
            &cfg.traversability_grid,
        )?;
        let obstacle_grid = SliceSubscriber::open(
            &node,
            cfg,
            layout::SERVICE_OBSTACLE_GRID,
            &cfg.obstacle_grid,
        )?;
        let ground_plane =
            FixedSubscriber::open(&node, cfg, layout::SERVICE_GROUND_PLANE, &cfg.ground_plane)?;
        let status = FixedSubscriber::open(&node, cfg, layout::SERVICE_STATUS, &cfg.status)?;
        let (events_name, events) =
            services::open_existing_or_create_event(&node, cfg, layout::SERVICE_EVENTS)?;
        let listener = events
            .listener_builder()
            .create()
            .map_err(PublishError::ipc(&events_name, "create listener"))?;
        let waitset = WaitSetBuilder::new()
            .create::<Ipc>()
            .map_err(PublishError::ipc(&events_name, "create waitset"))?;
        Ok(Self {
            cfg: cfg.clone(),
            node,
            traversability_image,
            traversability_grid,
            obstacle_grid,
            ground_plane,
            status,
            events_name,
            _events: events,
            listener,
            waitset,
            reference: OnceCell::new(),
            reference_sequence: std::cell::Cell::new(0),
        })
    }

    /// The iceoryx2 node.
    pub fn node(&self) -> &Node<Ipc> {
        &self.node
    }

    fn any_samples(&self) -> Result<bool, ClientError> {
        Ok(self.traversability_image.has_samples()?
            || self.traversability_grid.has_samples()?
            || self.obstacle_grid.has_samples()?
            || self.ground_plane.has_samples()?
            || self.status.has_samples()?)
    }

    /// Whether SIGINT or SIGTERM arrived since the last call (or the last [`Client::wait`] that
    /// returned [`Wait::Interrupted`]). iceoryx2 catches both signals, so a planner that works for
    /// long between waits (or drains a backlog without waiting) checks this to stop on time.
    pub fn stop_requested() -> bool {
        // Both records are consumed, so neither may short-circuit the other.
        let early = STOP_BEFORE_OPEN.swap(false, Ordering::Relaxed);
        SignalHandler::termination_requested() | early
    }

    /// Block until a sample is waiting on any subscriber, `timeout` passes, or SIGINT/SIGTERM
    /// arrives. Sleeps on the event service through a `WaitSet` (no busy polling). Returns at once
    /// when samples are already queued.
    pub fn wait(&self, timeout: Duration) -> Result<Wait, ClientError> {
        let deadline = std::time::Instant::now() + timeout;
        if STOP_BEFORE_OPEN.swap(false, Ordering::Relaxed) {
            return Ok(Wait::Interrupted);
        }
        loop {
            self.drain_events()?;
            if self.any_samples()? {
                return Ok(Wait::Ready);
            }
            let now = std::time::Instant::now();
            if now >= deadline {
                return Ok(Wait::Timeout);
            }
            let guard = self
                .waitset
                .attach_notification(&self.listener)
                .map_err(ipc_err(&self.events_name, "attach to waitset"))?;
            let result = self
                .waitset
                .wait_and_process_once_with_timeout(
                    |_| CallbackProgression::Continue,
                    deadline - now,
                )
                .map_err(ipc_err(&self.events_name, "wait"))?;
            drop(guard);
            match result {
                WaitSetRunResult::Interrupt | WaitSetRunResult::TerminationRequest => {
                    return Ok(Wait::Interrupted)
                }
                WaitSetRunResult::StopRequest | WaitSetRunResult::AllEventsHandled => {}
            }
        }
    }

    /// Consume pending wake-ups (so the listener never fills); call when polling without `wait`.
    pub fn drain_events(&self) -> Result<u64, ClientError> {
        self.listener
            .try_wait(|_| {})
            .map_err(ipc_err(&self.events_name, "try_wait"))
    }

    fn reference_sender(&self) -> Result<&ReferenceSender, ClientError> {
        if let Some(s) = self.reference.get() {
            return Ok(s);
        }
        // Created on first use: the port preallocates room for full-size images.
        let cfg = &self.cfg;
        let (name, service) = services::open_existing_or_create_slice::<u8, ReferenceHeader, Ipc>(
            &self.node,
            cfg,
            layout::SERVICE_REFERENCE_IMAGE,
            &cfg.reference,
            services::reference_limits(cfg),
        )?;
        let max = (layout::MAX_IMAGE_WIDTH * layout::MAX_IMAGE_HEIGHT * 3) as usize;
        let port = service
            .publisher_builder()
            .initial_max_slice_len(max)
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(1)
            .create()
            .map_err(PublishError::ipc(&name, "create publisher"))?;
        let (events_name, events) = services::open_existing_or_create_event(
            &self.node,
            cfg,
            layout::SERVICE_REFERENCE_EVENTS,
        )?;
        let notifier = events
            .notifier_builder()
            .create()
            .map_err(PublishError::ipc(&events_name, "create notifier"))?;
        Ok(self.reference.get_or_init(|| ReferenceSender {
            name,
            _service: service,
            port,
            events_name,
            _events: events,
            notifier,
        }))
    }

    /// Send a new reference image (RGB8, row-major, `width * height * 3` bytes) with a non-zero
    /// `id`; the service uses it from its next frame on and reports `id` and the image hash in
    /// every header. Returns the number of service instances reached (0: none running; the image
    /// is not kept for a later start).
    pub fn send_reference(
        &self,
        id: u64,
        width: u32,
        height: u32,
        rgb: &[u8],
    ) -> Result<usize, ClientError> {
        let invalid = |reason| ClientError::InvalidReference {
            width,
            height,
            bytes: rgb.len(),
            reason,
        };
        if width == 0 || height == 0 {
            return Err(invalid("empty image"));
        }
        if width > layout::MAX_IMAGE_WIDTH || height > layout::MAX_IMAGE_HEIGHT {
            return Err(invalid("larger than 1280x720"));
        }
        if rgb.len() != width as usize * height as usize * 3 {
            return Err(invalid("byte count is not width * height * 3"));
        }
        if id == 0 {
            return Err(invalid("id 0 is reserved for the embedded default"));
        }
        let s = self.reference_sender()?;
        let mut sample = s
            .port
            .loan_slice_uninit(rgb.len())
            .map_err(ipc_err(&s.name, "loan"))?;
        let seq = self.reference_sequence.get() + 1;
        let mut header = ReferenceHeader {
            header: FrameHeader::new(0, monotonic_ns()),
            width,
            height,
        };
        header.header.sequence = seq;
        header.header.reference_id = id;
        header.header.reference_hash = fnv1a64(rgb);
        header.header.publish_ns = monotonic_ns();
        *sample.user_header_mut() = header;
        let n = sample
            .write_from_slice(rgb)
            .send()
            .map_err(ipc_err(&s.name, "send"))?;
        self.reference_sequence.set(seq);
        s.notifier
            .notify_with_custom_event_id(event_id(layout::EVENT_REFERENCE))
            .map_err(ipc_err(&s.events_name, "notify"))?;
        Ok(n)
    }
}
