//! The service side of the iceoryx2 services: one [`Publisher`] owns the node, the output services
//! with their ports, the wake-up notifier and the reference-image input.
//!
//! Hot path (per frame): [`Publisher::loan_traversability_image`] / [`Publisher::loan_grid`] hand
//! out a [`MapLoan`] that points straight into shared memory; the caller writes the map in place
//! and calls [`MapLoan::send`], which stamps the header (layout version, sequence, publish time),
//! delivers the sample (never blocking: subscriber queues overflow, oldest lost) and notifies the
//! event service. Nothing allocates there: the data segments are preallocated for the largest map
//! at [`Publisher::create`].
//!
//! Start-up: the node is created with the explicit config, which removes what dead nodes (a run
//! killed with SIGKILL) left; services are opened-or-created so subscribers that kept running
//! across a restart stay connected.

use std::cell::Cell;

use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher as IoxPublisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::sample_mut::SampleMut;

use super::payload::{
    FrameHeader, GridHeader, GroundPlane, ReferenceHeader, Status, TraversabilityImageHeader,
    WithFrameHeader,
};
use super::services::{
    self, event_id, monotonic_ns, EventService, FixedService, Ipc, SliceService,
};
use super::{layout, PublishConfig, PublishError};

/// Which bird's-eye grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GridKind {
    /// Fused traversability (texture and geometry).
    Traversability,
    /// Obstacles from depth alone.
    Obstacles,
}

/// Geometry of a bird's-eye grid (see [`GridHeader`] for the frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridGeometry {
    /// Cells along x.
    pub width: u32,
    /// Cells along y.
    pub height: u32,
    /// Cell side, metres.
    pub resolution_m: f32,
    /// Corner of cell (0,0), x, levelled robot frame, metres.
    pub origin_x_m: f32,
    /// Corner of cell (0,0), y, levelled robot frame, metres.
    pub origin_y_m: f32,
    /// Grid rotation about z, radians.
    pub origin_yaw_rad: f32,
}

/// One slice output: service, port, counter.
pub(super) struct SliceOut<
    T: core::fmt::Debug + ZeroCopySend + Copy + 'static,
    H: core::fmt::Debug + ZeroCopySend + 'static,
> {
    pub(super) name: String,
    pub(super) _service: SliceService<T, H>,
    pub(super) port: IoxPublisher<Ipc, [T], H>,
    pub(super) max_len: usize,
    pub(super) event: u32,
    pub(super) sequence: Cell<u64>,
}

/// One fixed-struct output.
pub(super) struct FixedOut<T: core::fmt::Debug + ZeroCopySend + Copy + 'static> {
    pub(super) name: String,
    pub(super) _service: FixedService<T>,
    pub(super) port: IoxPublisher<Ipc, T, ()>,
    pub(super) event: u32,
    pub(super) sequence: Cell<u64>,
}

/// A map loaned from shared memory: write the header fields and every element, then
/// [`send`](MapLoan::send). Dropping it without sending returns the memory.
///
/// The elements hold whatever an earlier sample left there (or zeros): overwrite all of them.
pub struct MapLoan<
    'a,
    T: core::fmt::Debug + ZeroCopySend + Copy + 'static,
    H: core::fmt::Debug + ZeroCopySend + 'static,
> {
    sample: SampleMut<Ipc, [T], H>,
    out: &'a SliceOut<T, H>,
    notifier: &'a Notifier<Ipc>,
    events: &'a str,
}

impl<T, H> MapLoan<'_, T, H>
where
    T: core::fmt::Debug + ZeroCopySend + Copy + 'static,
    H: core::fmt::Debug + ZeroCopySend + WithFrameHeader + 'static,
{
    /// The user header (geometry already filled in by the loan call).
    pub fn header_mut(&mut self) -> &mut H {
        self.sample.user_header_mut()
    }

    /// The common frame header: set `source_frame_id`, `capture_ns`, `status_flags` and the
    /// reference fields; `send` sets the rest.
    pub fn frame_mut(&mut self) -> &mut FrameHeader {
        self.sample.user_header_mut().frame_header_mut()
    }

    /// The whole payload, in shared memory.
    pub fn data_mut(&mut self) -> &mut [T] {
        self.sample.payload_mut()
    }

    /// Stamp layout version, sequence and publish time, deliver to every subscriber (never blocks)
    /// and notify the event service. Returns the number of subscribers reached.
    pub fn send(mut self) -> Result<usize, PublishError> {
        let seq = self.out.sequence.get() + 1;
        {
            let h = self.sample.user_header_mut().frame_header_mut();
            h.layout_version = layout::LAYOUT_VERSION;
            h.sequence = seq;
            h.publish_ns = monotonic_ns();
        }
        let reached = self
            .sample
            .send()
            .map_err(PublishError::ipc(&self.out.name, "send"))?;
        self.out.sequence.set(seq);
        self.notifier
            .notify_with_custom_event_id(event_id(self.out.event))
            .map_err(PublishError::ipc(self.events, "notify"))?;
        Ok(reached)
    }
}

impl MapLoan<'_, u8, TraversabilityImageHeader> {
    /// The class plane (`width * height`, `layout::CLASS_*`) and the probability plane (empty when
    /// absent), both in shared memory.
    pub fn planes_mut(&mut self) -> (&mut [u8], &mut [u8]) {
        let h = *self.sample.user_header();
        let split = h.prob_offset as usize;
        self.sample.payload_mut().split_at_mut(split)
    }
}

/// A reference image received from a planner, borrowed from shared memory.
pub struct ReceivedReference {
    sample: Sample<Ipc, [u8], ReferenceHeader>,
}

impl ReceivedReference {
    /// The header (sender's id in `header.reference_id`, hash in `header.reference_hash`).
    pub fn header(&self) -> &ReferenceHeader {
        self.sample.user_header()
    }

    /// RGB8 pixels, row-major, `width * height * 3` bytes.
    pub fn rgb(&self) -> &[u8] {
        self.sample.payload()
    }
}

/// The publishing side of all mosts services. Not `Send`: create it on the publisher thread.
pub struct Publisher {
    cfg: PublishConfig,
    node: Node<Ipc>,
    image: SliceOut<u8, TraversabilityImageHeader>,
    traversability_grid: SliceOut<i8, GridHeader>,
    /// `None` when a [`super::GroundPublisher`] on another thread serves it.
    obstacle_grid: Option<SliceOut<i8, GridHeader>>,
    /// `None` when a [`super::GroundPublisher`] on another thread serves it.
    ground: Option<FixedOut<GroundPlane>>,
    status: FixedOut<Status>,
    events_name: String,
    _events: EventService,
    notifier: Notifier<Ipc>,
    reference_name: String,
    _reference: SliceService<u8, ReferenceHeader>,
    reference_sub: Subscriber<Ipc, [u8], ReferenceHeader>,
    _reference_events: EventService,
    reference_listener: Listener<Ipc>,
    rejected_references: Cell<u64>,
}

pub(super) fn slice_out<T, H>(
    node: &Node<Ipc>,
    cfg: &PublishConfig,
    suffix: &str,
    qos: &super::ServiceQos,
    max_len: usize,
    event: u32,
) -> Result<SliceOut<T, H>, PublishError>
where
    T: core::fmt::Debug + ZeroCopySend + Copy + 'static,
    H: core::fmt::Debug + ZeroCopySend + 'static,
{
    let (name, service) = services::open_slice_service::<T, H, Ipc>(
        node,
        cfg,
        suffix,
        qos,
        services::output_limits(cfg),
    )?;
    let port = service
        .publisher_builder()
        .initial_max_slice_len(max_len)
        .allocation_strategy(AllocationStrategy::Static)
        .max_loaned_samples(2)
        .create()
        .map_err(PublishError::ipc(&name, "create publisher"))?;
    Ok(SliceOut {
        name,
        _service: service,
        port,
        max_len,
        event,
        sequence: Cell::new(0),
    })
}

pub(super) fn fixed_out<T>(
    node: &Node<Ipc>,
    cfg: &PublishConfig,
    suffix: &str,
    qos: &super::ServiceQos,
    event: u32,
) -> Result<FixedOut<T>, PublishError>
where
    T: core::fmt::Debug + ZeroCopySend + Copy + 'static,
{
    let (name, service) = services::open_fixed_service::<T, Ipc>(
        node,
        cfg,
        suffix,
        qos,
        services::output_limits(cfg),
    )?;
    let port = service
        .publisher_builder()
        .max_loaned_samples(1)
        .create()
        .map_err(PublishError::ipc(&name, "create publisher"))?;
    Ok(FixedOut {
        name,
        _service: service,
        port,
        event,
        sequence: Cell::new(0),
    })
}

impl Publisher {
    /// Create the node (cleaning up dead nodes of a killed previous run), open or create every
    /// service and create the ports. `cfg` should be validated.
    pub fn create(cfg: &PublishConfig) -> Result<Self, PublishError> {
        Self::create_with(cfg, true)
    }

    /// [`create`](Self::create) without the obstacle grid and ground plane ports: a
    /// [`super::GroundPublisher`] on the ground-plane thread serves those (it writes the obstacle
    /// grid straight into its loan). [`loan_grid`](Self::loan_grid) of the obstacle grid and
    /// [`publish_ground_plane`](Self::publish_ground_plane) then fail with
    /// [`PublishError::NotServed`].
    pub fn create_without_ground(cfg: &PublishConfig) -> Result<Self, PublishError> {
        Self::create_with(cfg, false)
    }

    fn create_with(cfg: &PublishConfig, with_ground: bool) -> Result<Self, PublishError> {
        let node_name = format!("mosts-publisher-{}", std::process::id());
        let node = services::create_node(cfg, &node_name)?;
        let img_max = cfg.max_image_width as usize * cfg.max_image_height as usize
            + (layout::MAX_PROB_SIDE * layout::MAX_PROB_SIDE) as usize;
        let grid_max = cfg.max_grid_side as usize * cfg.max_grid_side as usize;
        let image = slice_out(
            &node,
            cfg,
            layout::SERVICE_TRAVERSABILITY_IMAGE,
            &cfg.traversability_image,
            img_max,
            layout::EVENT_TRAVERSABILITY_IMAGE,
        )?;
        let traversability_grid = slice_out(
            &node,
            cfg,
            layout::SERVICE_TRAVERSABILITY_GRID,
            &cfg.traversability_grid,
            grid_max,
            layout::EVENT_TRAVERSABILITY_GRID,
        )?;
        let (obstacle_grid, ground) = if with_ground {
            let (g, p) = super::ground::ground_outputs(&node, cfg)?;
            (Some(g), Some(p))
        } else {
            (None, None)
        };
        let status = fixed_out(
            &node,
            cfg,
            layout::SERVICE_STATUS,
            &cfg.status,
            layout::EVENT_STATUS,
        )?;
        let (events_name, events) =
            services::open_event_service(&node, cfg, layout::SERVICE_EVENTS)?;
        let notifier = events
            .notifier_builder()
            .create()
            .map_err(PublishError::ipc(&events_name, "create notifier"))?;

        let (reference_name, reference) = services::open_slice_service::<u8, ReferenceHeader, Ipc>(
            &node,
            cfg,
            layout::SERVICE_REFERENCE_IMAGE,
            &cfg.reference,
            services::reference_limits(cfg),
        )?;
        let reference_sub = reference
            .subscriber_builder()
            .buffer_size(cfg.reference.buffer_size)
            .create()
            .map_err(PublishError::ipc(&reference_name, "create subscriber"))?;
        let (ref_events_name, reference_events) =
            services::open_event_service(&node, cfg, layout::SERVICE_REFERENCE_EVENTS)?;
        let reference_listener = reference_events
            .listener_builder()
            .create()
            .map_err(PublishError::ipc(&ref_events_name, "create listener"))?;
        Ok(Self {
            cfg: cfg.clone(),
            node,
            image,
            traversability_grid,
            obstacle_grid,
            ground,
            status,
            events_name,
            _events: events,
            notifier,
            reference_name,
            _reference: reference,
            reference_sub,
            _reference_events: reference_events,
            reference_listener,
            rejected_references: Cell::new(0),
        })
    }

    /// The configuration the services were created with.
    pub fn config(&self) -> &PublishConfig {
        &self.cfg
    }

    /// The iceoryx2 node (for waiting, listing, diagnostics).
    pub fn node(&self) -> &Node<Ipc> {
        &self.node
    }

    fn loan<'a, T, H>(
        &'a self,
        out: &'a SliceOut<T, H>,
        len: usize,
        header: H,
    ) -> Result<MapLoan<'a, T, H>, PublishError>
    where
        T: core::fmt::Debug + ZeroCopySend + Copy + 'static,
        H: core::fmt::Debug + ZeroCopySend + Copy + Default + 'static,
    {
        loan_slice(out, &self.notifier, &self.events_name, len, header)
    }

    /// Loan a traversability image of `width` x `height` classes, with an optional probability map
    /// of `prob` = (width, height).
    pub fn loan_traversability_image(
        &self,
        width: u32,
        height: u32,
        prob: Option<(u32, u32)>,
        probability_threshold: f32,
    ) -> Result<MapLoan<'_, u8, TraversabilityImageHeader>, PublishError> {
        let check = |what: &'static str, got: u32, max: u32| {
            if got > max {
                Err(PublishError::TooLarge {
                    service: self.image.name.clone(),
                    what,
                    got: got as usize,
                    max: max as usize,
                })
            } else {
                Ok(())
            }
        };
        check("image width", width, self.cfg.max_image_width)?;
        check("image height", height, self.cfg.max_image_height)?;
        let (pw, ph) = prob.unwrap_or((0, 0));
        check("probability map width", pw, layout::MAX_PROB_SIDE)?;
        check("probability map height", ph, layout::MAX_PROB_SIDE)?;
        let classes = width as usize * height as usize;
        let header = TraversabilityImageHeader {
            header: FrameHeader::new(0, 0),
            width,
            height,
            prob_width: pw,
            prob_height: ph,
            prob_offset: classes as u32,
            probability_threshold,
        };
        self.loan(&self.image, classes + pw as usize * ph as usize, header)
    }

    /// Loan a bird's-eye grid of the given geometry; fill it with `layout::CELL_*` values.
    pub fn loan_grid(
        &self,
        kind: GridKind,
        geometry: &GridGeometry,
    ) -> Result<MapLoan<'_, i8, GridHeader>, PublishError> {
        let out = match kind {
            GridKind::Traversability => &self.traversability_grid,
            GridKind::Obstacles => self
                .obstacle_grid
                .as_ref()
                .ok_or_else(|| self.not_served(layout::SERVICE_OBSTACLE_GRID))?,
        };
        let (header, cells) = grid_header(out, geometry, self.cfg.max_grid_side)?;
        self.loan(out, cells, header)
    }

    fn not_served(&self, suffix: &str) -> PublishError {
        PublishError::NotServed {
            service: services::service_name(&self.cfg, suffix),
        }
    }

    fn send_fixed<T>(&self, out: &FixedOut<T>, value: &T) -> Result<usize, PublishError>
    where
        T: core::fmt::Debug + ZeroCopySend + Copy + WithFrameHeader + 'static,
    {
        send_fixed_on(out, &self.notifier, &self.events_name, value)
    }

    /// Publish the ground plane (small: written by value).
    pub fn publish_ground_plane(&self, plane: &GroundPlane) -> Result<usize, PublishError> {
        let out = self
            .ground
            .as_ref()
            .ok_or_else(|| self.not_served(layout::SERVICE_GROUND_PLANE))?;
        self.send_fixed(out, plane)
    }

    /// Publish a status report.
    pub fn publish_status(&self, status: &Status) -> Result<usize, PublishError> {
        self.send_fixed(&self.status, status)
    }

    /// The newest valid reference image a planner sent since the last call, if any (older ones
    /// are skipped; malformed ones are logged, counted and skipped). Never blocks.
    pub fn try_receive_reference(&self) -> Result<Option<ReceivedReference>, PublishError> {
        // Drain the wake-ups so the listener's socket never fills.
        let _ = self.reference_listener.try_wait(|_| {});
        let mut newest = None;
        while let Some(sample) = self
            .reference_sub
            .receive()
            .map_err(PublishError::ipc(&self.reference_name, "receive"))?
        {
            let h = *sample.user_header();
            if reference_sample_ok(&h, sample.payload().len()) {
                // Dropping the previous one returns it to the sender's pool.
                newest = Some(ReceivedReference { sample });
            } else {
                self.rejected_references
                    .set(self.rejected_references.get() + 1);
                log::warn!(
                    "{}: rejected reference id {} ({}x{}, {} bytes, layout {})",
                    self.reference_name,
                    h.header.reference_id,
                    h.width,
                    h.height,
                    sample.payload().len(),
                    h.header.layout_version
                );
            }
        }
        Ok(newest)
    }

    /// Connect subscribers that joined since the last send and hand them the history (the last
    /// sample of each service). Sending does this too; call it when no frame has been sent for a
    /// while (the source is idle) so late joiners are served promptly.
    pub fn update_connections(&self) -> Result<(), PublishError> {
        let ports: [(&str, &dyn UpdateConnections); 3] = [
            (&self.image.name, &self.image.port),
            (
                &self.traversability_grid.name,
                &self.traversability_grid.port,
            ),
            (&self.status.name, &self.status.port),
        ];
        for (name, port) in ports {
            port.update_connections()
                .map_err(PublishError::ipc(name, "update_connections"))?;
        }
        if let (Some(g), Some(p)) = (&self.obstacle_grid, &self.ground) {
            super::ground::update_ground_connections(g, p)?;
        }
        Ok(())
    }

    /// Malformed reference images rejected since start.
    pub fn rejected_references(&self) -> u64 {
        self.rejected_references.get()
    }
}

/// Whether a reference image sample a planner sent is well formed: the current layout version, a
/// size within the published limits and a payload of exactly `width * height * 3` RGB8 bytes.
pub fn reference_sample_ok(h: &ReferenceHeader, payload_len: usize) -> bool {
    h.header.layout_version == layout::LAYOUT_VERSION
        && h.width > 0
        && h.height > 0
        && h.width <= layout::MAX_IMAGE_WIDTH
        && h.height <= layout::MAX_IMAGE_HEIGHT
        && payload_len == h.width as usize * h.height as usize * 3
}

/// Loan `len` elements from `out` with `header`; the loan notifies `events` on send.
pub(super) fn loan_slice<'a, T, H>(
    out: &'a SliceOut<T, H>,
    notifier: &'a Notifier<Ipc>,
    events: &'a str,
    len: usize,
    header: H,
) -> Result<MapLoan<'a, T, H>, PublishError>
where
    T: core::fmt::Debug + ZeroCopySend + Copy + 'static,
    H: core::fmt::Debug + ZeroCopySend + Copy + Default + 'static,
{
    if len > out.max_len {
        return Err(PublishError::TooLarge {
            service: out.name.clone(),
            what: "payload elements",
            got: len,
            max: out.max_len,
        });
    }
    let mut uninit = out
        .port
        .loan_slice_uninit(len)
        .map_err(PublishError::ipc(&out.name, "loan"))?;
    *uninit.user_header_mut() = header;
    // SAFETY: `T` is `u8` or `i8` (the only element types of the slice services): every bit
    // pattern is valid, and the chunk lies in a shared-memory segment obtained from mmap, whose
    // bytes are always initialised (zero-filled by the kernel, afterwards only ever written
    // with whole integer values). The contents are stale, not uninitialised; the `MapLoan`
    // documentation tells the caller to overwrite them.
    let sample = unsafe { uninit.assume_init() };
    Ok(MapLoan {
        sample,
        out,
        notifier,
        events,
    })
}

/// The header of a grid of `geometry` on `out`, and its cell count; refuses grids larger than
/// `max_side` cells.
pub(super) fn grid_header(
    out: &SliceOut<i8, GridHeader>,
    geometry: &GridGeometry,
    max_side: u32,
) -> Result<(GridHeader, usize), PublishError> {
    for (what, got) in [
        ("grid width", geometry.width),
        ("grid height", geometry.height),
    ] {
        if got > max_side {
            return Err(PublishError::TooLarge {
                service: out.name.clone(),
                what,
                got: got as usize,
                max: max_side as usize,
            });
        }
    }
    let header = GridHeader {
        header: FrameHeader::new(0, 0),
        width: geometry.width,
        height: geometry.height,
        resolution_m: geometry.resolution_m,
        origin_x_m: geometry.origin_x_m,
        origin_y_m: geometry.origin_y_m,
        origin_yaw_rad: geometry.origin_yaw_rad,
    };
    Ok((header, geometry.width as usize * geometry.height as usize))
}

/// Stamp `value` (layout version, sequence, publish time), send it on `out` and notify `events`.
pub(super) fn send_fixed_on<T>(
    out: &FixedOut<T>,
    notifier: &Notifier<Ipc>,
    events: &str,
    value: &T,
) -> Result<usize, PublishError>
where
    T: core::fmt::Debug + ZeroCopySend + Copy + WithFrameHeader + 'static,
{
    let mut v = *value;
    let seq = out.sequence.get() + 1;
    {
        let h = v.frame_header_mut();
        h.layout_version = layout::LAYOUT_VERSION;
        h.sequence = seq;
        h.publish_ns = monotonic_ns();
    }
    let sample = out
        .port
        .loan_uninit()
        .map_err(PublishError::ipc(&out.name, "loan"))?;
    let reached = sample
        .write_payload(v)
        .send()
        .map_err(PublishError::ipc(&out.name, "send"))?;
    out.sequence.set(seq);
    notifier
        .notify_with_custom_event_id(event_id(out.event))
        .map_err(PublishError::ipc(events, "notify"))?;
    Ok(reached)
}
