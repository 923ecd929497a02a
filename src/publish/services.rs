//! What every process sharing the mosts services must agree on: the explicit iceoryx2 `Config`
//! (root path out of `/tmp` when deployed, dead-node cleanup on), full service names under the
//! prefix, the QoS of each service and the clock of the stamps.
//!
//! Both the [`super::Publisher`] and `mosts::client` open services only through the functions here,
//! so their settings cannot diverge. Publish-subscribe services use safe overflow (a full subscriber
//! queue loses its oldest sample; the publisher never blocks) and static preallocation sized for the
//! largest map, so a stalled or dead subscriber that holds all its samples can never starve the
//! publisher of memory.

use core::fmt::Debug;
use std::time::Duration;

use iceoryx2::config::Config as IoxConfig;
use iceoryx2::node::Node;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::EventOpenError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use iceoryx2::service::port_factory::{event, publish_subscribe};
use iceoryx2::service::Service;

use super::{layout, PublishConfig, PublishError, ServiceQos};

/// The iceoryx2 service type used everywhere (inter-process, ports not `Send`).
pub type Ipc = ipc::Service;

/// A publish-subscribe service of `[T]` slices with user header `H`.
pub type SliceService<T, H, S = Ipc> = publish_subscribe::PortFactory<S, [T], H>;
/// A publish-subscribe service of one fixed struct.
pub type FixedService<T, S = Ipc> = publish_subscribe::PortFactory<S, T, ()>;
/// An event service.
pub type EventService<S = Ipc> = event::PortFactory<S>;

/// Alignment of every slice payload, bytes. Not an iceoryx2 setting (overriding the payload
/// alignment of a `[u8]` service makes iceoryx2 reserve `alignment` bytes per element): it follows
/// from the chunk layout, where the payload starts right after the user header, and every user
/// header here is 8-aligned with a size that is a multiple of 8 (checked by the layout tests and
/// at every camera loan).
pub const SLICE_PAYLOAD_ALIGNMENT: usize = 8;

/// Current CLOCK_MONOTONIC time in nanoseconds: the clock of every `*_ns` stamp in the payloads,
/// comparable across processes on one machine. Returns 0 if the clock cannot be read (it always can
/// on Linux).
pub fn monotonic_ns() -> u64 {
    use iceoryx2_bb_posix::clock::{ClockType, Time};
    match Time::now_with_clock(ClockType::Monotonic) {
        Ok(t) => t.seconds() * 1_000_000_000 + u64::from(t.nanoseconds()),
        Err(_) => 0,
    }
}

/// Full service name: prefix + suffix (`mosts/` + `obstacles/grid`).
pub fn service_name(cfg: &PublishConfig, suffix: &str) -> String {
    format!("{}{}", cfg.prefix, suffix)
}

/// The explicit iceoryx2 configuration: given root path, dead-node cleanup on node creation and on
/// service open. Passing it to `NodeBuilder` skips iceoryx2's config-file search and user lookup.
pub fn iceoryx_config(cfg: &PublishConfig) -> Result<IoxConfig, PublishError> {
    let mut root = cfg.root_path.clone();
    if !root.ends_with('/') {
        root.push('/');
    }
    let path = Path::new(root.as_bytes()).map_err(|e| PublishError::InvalidName {
        what: "root path",
        value: root.clone(),
        reason: format!("{e:?}"),
    })?;
    let mut c = IoxConfig::default();
    c.global.set_root_path(&path);
    c.global.node.cleanup_dead_nodes_on_creation = true;
    c.global.node.cleanup_dead_nodes_on_destruction = true;
    c.global.service.cleanup_dead_nodes_on_open = true;
    c.global.creation_timeout = Duration::from_millis(500);
    Ok(c)
}

/// Install iceoryx2's SIGINT / SIGTERM capture now, for a process that stops on it (a planner,
/// `mosts fake-publisher`), and return whether one came between the installation and this read
/// (the query consumes it). iceoryx2 installs the capture lazily, on the first query; call this
/// before [`create_node`]: otherwise a SIGTERM that arrives while the node and its services are
/// being created takes the default action and kills the process halfway through writing its
/// records under the iceoryx2 root, records that no later dead-node cleanup removes. Not for a
/// process with handlers of its own installed before (`mosts run`): iceoryx2 installs its capture
/// with a plain `sigaction`, which replaces them.
pub fn capture_termination_signals() -> bool {
    iceoryx2_bb_posix::signal::SignalHandler::termination_requested()
}

/// Create a node named `name` with the explicit config. iceoryx2 removes the resources of dead
/// nodes (a previous run killed with SIGKILL) here. Signal handling stays with the application
/// (see [`capture_termination_signals`]).
pub fn create_node<S: Service>(cfg: &PublishConfig, name: &str) -> Result<Node<S>, PublishError> {
    let iox = iceoryx_config(cfg)?;
    std::fs::create_dir_all(&cfg.root_path).map_err(|e| PublishError::InvalidName {
        what: "root path",
        value: cfg.root_path.clone(),
        reason: format!("cannot create directory: {e}"),
    })?;
    let node_name = NodeName::new(name).map_err(|e| PublishError::InvalidName {
        what: "node name",
        value: name.to_string(),
        reason: format!("{e:?}"),
    })?;
    let node = NodeBuilder::new()
        .config(&iox)
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<S>()
        .map_err(|source| PublishError::Node {
            root: cfg.root_path.clone(),
            source,
        })?;
    // Creation already removed dead nodes; this catches any that raced with it.
    let state = node.try_cleanup_dead_nodes();
    if state.cleanups > 0 || state.failed_cleanups > 0 {
        log::info!(
            "iceoryx2 root {}: removed {} dead node(s), {} could not be removed",
            cfg.root_path,
            state.cleanups,
            state.failed_cleanups
        );
    }
    Ok(node)
}

/// Nodes registered under the configured root: `(alive, dead)`. Dead ones are processes that were
/// killed without cleaning up; the next node creation removes them.
pub fn count_nodes(cfg: &PublishConfig) -> Result<(usize, usize), PublishError> {
    let iox = iceoryx_config(cfg)?;
    let (mut alive, mut dead) = (0, 0);
    Node::<Ipc>::list(&iox, |state| {
        match state {
            NodeState::Alive(_) => alive += 1,
            NodeState::Dead(_) => dead += 1,
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
        }
        CallbackProgression::Continue
    })
    .map_err(PublishError::ipc(&cfg.root_path, "list nodes"))?;
    Ok((alive, dead))
}

fn iox_service_name(full: &str) -> Result<ServiceName, PublishError> {
    ServiceName::new(full).map_err(|e| PublishError::InvalidName {
        what: "service name",
        value: full.to_string(),
        reason: format!("{e:?}"),
    })
}

/// Who opens a service; fixes the publisher / subscriber limits of the services.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// Publishers the service accepts.
    pub max_publishers: usize,
    /// Subscribers the service accepts.
    pub max_subscribers: usize,
}

/// Limits of the output services (one mosts publisher, a restarted one overlapping briefly).
pub fn output_limits(cfg: &PublishConfig) -> Limits {
    Limits {
        max_publishers: 2,
        max_subscribers: cfg.max_subscribers,
    }
}

/// Limits of the reference input (planners publish, the service subscribes).
pub fn reference_limits(cfg: &PublishConfig) -> Limits {
    Limits {
        max_publishers: cfg.max_reference_senders,
        max_subscribers: 2,
    }
}

/// Limits of the camera input (one driver, the service and maybe a recorder subscribe).
pub fn camera_limits(_cfg: &PublishConfig) -> Limits {
    Limits {
        max_publishers: 2,
        max_subscribers: 2,
    }
}

/// Open or create a slice service with the agreed settings.
pub fn open_slice_service<T, H, S: Service>(
    node: &Node<S>,
    cfg: &PublishConfig,
    suffix: &str,
    qos: &ServiceQos,
    limits: Limits,
) -> Result<(String, SliceService<T, H, S>), PublishError>
where
    T: Debug + ZeroCopySend + Copy + 'static,
    H: Debug + ZeroCopySend + 'static,
{
    let full = service_name(cfg, suffix);
    let svc = node
        .service_builder(&iox_service_name(&full)?)
        .publish_subscribe::<[T]>()
        .user_header::<H>()
        .enable_safe_overflow(true)
        .history_size(qos.history_size)
        .subscriber_max_buffer_size(qos.buffer_size)
        .subscriber_max_borrowed_samples(qos.max_borrowed)
        .max_subscribers(limits.max_subscribers)
        .max_publishers(limits.max_publishers)
        .max_nodes(cfg.max_nodes)
        .open_or_create()
        .map_err(PublishError::ipc(&full, "open_or_create"))?;
    Ok((full, svc))
}

/// Open or create a fixed-struct service with the agreed settings.
pub fn open_fixed_service<T, S: Service>(
    node: &Node<S>,
    cfg: &PublishConfig,
    suffix: &str,
    qos: &ServiceQos,
    limits: Limits,
) -> Result<(String, FixedService<T, S>), PublishError>
where
    T: Debug + ZeroCopySend + Copy + 'static,
{
    let full = service_name(cfg, suffix);
    let svc = node
        .service_builder(&iox_service_name(&full)?)
        .publish_subscribe::<T>()
        .enable_safe_overflow(true)
        .history_size(qos.history_size)
        .subscriber_max_buffer_size(qos.buffer_size)
        .subscriber_max_borrowed_samples(qos.max_borrowed)
        .max_subscribers(limits.max_subscribers)
        .max_publishers(limits.max_publishers)
        .max_nodes(cfg.max_nodes)
        .open_or_create()
        .map_err(PublishError::ipc(&full, "open_or_create"))?;
    Ok((full, svc))
}

/// Open or create an event service with the agreed settings.
pub fn open_event_service<S: Service>(
    node: &Node<S>,
    cfg: &PublishConfig,
    suffix: &str,
) -> Result<(String, EventService<S>), PublishError> {
    let full = service_name(cfg, suffix);
    let svc = node
        .service_builder(&iox_service_name(&full)?)
        .event()
        .max_nodes(cfg.max_nodes)
        .max_listeners(cfg.max_subscribers + 2)
        .max_notifiers(cfg.max_reference_senders.max(2) + 2)
        .event_id_max_value(layout::EVENT_ID_MAX as usize)
        .open_or_create()
        .map_err(PublishError::ipc(&full, "open_or_create"))?;
    Ok((full, svc))
}

/// Open a slice service as it exists, whatever limits its creator chose (only the types must
/// match); create it with the agreed settings when it does not exist yet. For subscribers, which
/// then work with a service configured differently from their own `[publish]` section.
pub fn open_existing_or_create_slice<T, H, S: Service>(
    node: &Node<S>,
    cfg: &PublishConfig,
    suffix: &str,
    qos: &ServiceQos,
    limits: Limits,
) -> Result<(String, SliceService<T, H, S>), PublishError>
where
    T: Debug + ZeroCopySend + Copy + 'static,
    H: Debug + ZeroCopySend + 'static,
{
    let full = service_name(cfg, suffix);
    match node
        .service_builder(&iox_service_name(&full)?)
        .publish_subscribe::<[T]>()
        .user_header::<H>()
        .open()
    {
        Ok(svc) => Ok((full, svc)),
        Err(PublishSubscribeOpenError::DoesNotExist) => {
            open_slice_service(node, cfg, suffix, qos, limits)
        }
        Err(e) => Err(PublishError::ipc(&full, "open")(e)),
    }
}

/// Fixed-struct variant of [`open_existing_or_create_slice`].
pub fn open_existing_or_create_fixed<T, S: Service>(
    node: &Node<S>,
    cfg: &PublishConfig,
    suffix: &str,
    qos: &ServiceQos,
    limits: Limits,
) -> Result<(String, FixedService<T, S>), PublishError>
where
    T: Debug + ZeroCopySend + Copy + 'static,
{
    let full = service_name(cfg, suffix);
    match node
        .service_builder(&iox_service_name(&full)?)
        .publish_subscribe::<T>()
        .open()
    {
        Ok(svc) => Ok((full, svc)),
        Err(PublishSubscribeOpenError::DoesNotExist) => {
            open_fixed_service(node, cfg, suffix, qos, limits)
        }
        Err(e) => Err(PublishError::ipc(&full, "open")(e)),
    }
}

/// Event variant of [`open_existing_or_create_slice`].
pub fn open_existing_or_create_event<S: Service>(
    node: &Node<S>,
    cfg: &PublishConfig,
    suffix: &str,
) -> Result<(String, EventService<S>), PublishError> {
    let full = service_name(cfg, suffix);
    match node
        .service_builder(&iox_service_name(&full)?)
        .event()
        .open()
    {
        Ok(svc) => Ok((full, svc)),
        Err(EventOpenError::DoesNotExist) => open_event_service(node, cfg, suffix),
        Err(e) => Err(PublishError::ipc(&full, "open")(e)),
    }
}

/// Publishers currently attached to the slice service `<prefix><suffix>` (0 when it does not
/// exist). Dead nodes of killed runs are removed first, so a count above 0 means a live process
/// publishes there.
pub fn live_publishers(cfg: &PublishConfig, suffix: &str) -> Result<usize, PublishError> {
    let node = create_node::<Ipc>(cfg, &format!("mosts-probe-{}", std::process::id()))?;
    let full = service_name(cfg, suffix);
    match node
        .service_builder(&iox_service_name(&full)?)
        .publish_subscribe::<[u8]>()
        .user_header::<super::payload::TraversabilityImageHeader>()
        .open()
    {
        Ok(svc) => Ok(svc.dynamic_config().number_of_publishers()),
        Err(PublishSubscribeOpenError::DoesNotExist) => Ok(0),
        Err(e) => Err(PublishError::ipc(&full, "open")(e)),
    }
}

/// The event id of a `layout::EVENT_*` constant.
pub fn event_id(id: u32) -> EventId {
    EventId::new(id as usize)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_use_the_prefix() {
        let cfg = PublishConfig::with_prefix_and_root("robot7/mosts/", "/tmp/x");
        assert_eq!(
            service_name(&cfg, layout::SERVICE_OBSTACLE_GRID),
            "robot7/mosts/obstacles/grid"
        );
    }

    #[test]
    fn root_path_lands_in_the_config() {
        let cfg = PublishConfig::with_prefix_and_root("p/", "/run/mosts");
        let c = iceoryx_config(&cfg).expect("valid");
        assert_eq!(c.global.root_path().to_string(), "/run/mosts/");
    }

    #[test]
    fn clock_is_monotonic() {
        let a = monotonic_ns();
        let b = monotonic_ns();
        assert!(a > 0 && b >= a);
    }
}
