//! iceoryx2 payload types and the publishing side.
//!
//! * [`layout`]: the single description of every shared-memory layout and constant; `build.rs`
//!   renders it with [`cgen`] into the C header `mosts_payloads.h` ([`C_HEADER`]).
//! * [`payload`]: the `#[repr(C)]` Rust types (`ZeroCopySend`, versioned type names).
//! * [`services`]: service names under the configured prefix, the explicit iceoryx2 `Config`, the
//!   QoS every process must agree on, the monotonic clock of the stamps.
//! * [`Publisher`]: the service side: creates the node and services (cleaning up what a killed
//!   previous run left), offers loan -> write in place -> send for every map, notifies the event
//!   service, and receives reference images sent by planners.
//! * [`GroundPublisher`]: the obstacle grid and ground plane on a node of their own, for the
//!   thread that renders the obstacle grid (the service's ground thread writes the cells straight
//!   into the loan); the main publisher is then created without those two ports.
//! * [`camera`]: the camera input service: [`camera::CameraWriter`] for driver processes and
//!   [`camera::ShmSource`], an `ingest::Source` that reads from it.
//!
//! iceoryx2 ports are not `Send` (they hold `Rc`): create a [`Publisher`] on the thread that uses it.

pub mod camera;
pub mod cgen;
pub mod fake;
pub mod ground;
pub mod layout;
pub mod payload;
pub mod publisher;
pub mod services;

pub use ground::GroundPublisher;
pub use payload::{
    CameraFrameHeader, FrameHeader, GridHeader, GroundPlane, ReferenceHeader, ShmImuSample, Status,
    TraversabilityImageHeader,
};
pub use publisher::{GridGeometry, GridKind, MapLoan, Publisher, ReceivedReference};

use serde::{Deserialize, Serialize};

use crate::config::{check_range, ConfigError};

/// The generated C header (`mosts_payloads.h`), as `build.rs` wrote it.
pub const C_HEADER: &str = include_str!(concat!(env!("OUT_DIR"), "/mosts_payloads.h"));

/// Errors of the publishing side (and of the camera input). Each names the iceoryx2 service (or
/// root path) and carries the iceoryx2 error.
#[derive(Debug, thiserror::Error)]
pub enum PublishError {
    /// A configured name or path is not valid for iceoryx2.
    #[error("invalid iceoryx2 {what} {value:?}: {reason}")]
    InvalidName {
        /// `service name`, `root path` or `node name`.
        what: &'static str,
        /// The offending value.
        value: String,
        /// Why.
        reason: String,
    },
    /// The node could not be created (root path not writable, resources exhausted, ...).
    #[error("cannot create iceoryx2 node under root {root}: {source}")]
    Node {
        /// The configured root path.
        root: String,
        /// iceoryx2's error.
        source: iceoryx2::node::NodeCreationFailure,
    },
    /// An iceoryx2 operation on a service failed.
    #[error("iceoryx2 service {service}: {op} failed: {source}")]
    Ipc {
        /// Full service name.
        service: String,
        /// What was attempted (`open_or_create`, `loan`, `send`, ...).
        op: &'static str,
        /// iceoryx2's error.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A map is larger than the service accepts.
    #[error("iceoryx2 service {service}: {what} {got} exceeds the maximum {max}")]
    TooLarge {
        /// Full service name.
        service: String,
        /// What is too large.
        what: &'static str,
        /// The requested value.
        got: usize,
        /// The limit.
        max: usize,
    },
    /// This publisher does not serve the service (another thread's publisher does).
    #[error("iceoryx2 service {service} is served by another publisher of this process")]
    NotServed {
        /// Full service name.
        service: String,
    },
}

impl PublishError {
    /// Wrap an iceoryx2 error of operation `op` on `service`.
    pub fn ipc<'a, E: std::error::Error + Send + Sync + 'static>(
        service: &'a str,
        op: &'static str,
    ) -> impl FnOnce(E) -> PublishError + 'a {
        move |e| PublishError::Ipc {
            service: service.to_string(),
            op,
            source: Box::new(e),
        }
    }
}

/// Queue sizes of one publish-subscribe service. Every process that opens the service (the service,
/// planners, drivers) must use the same values: iceoryx2 refuses to open a service whose limits
/// are smaller than what the opener asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServiceQos {
    /// Samples a late-joining subscriber receives at once (the latest ones).
    pub history_size: usize,
    /// Samples queued per subscriber; when full the oldest is overwritten (the publisher never
    /// blocks).
    pub buffer_size: usize,
    /// Samples one subscriber may hold (borrow) at the same time.
    pub max_borrowed: usize,
}

impl ServiceQos {
    /// The defaults of an output map: a late joiner gets the last sample, two queued, two held.
    pub const MAP: ServiceQos = ServiceQos {
        history_size: 1,
        buffer_size: 2,
        max_borrowed: 2,
    };
    /// The defaults of an input (reference, camera): no history (a stale frame or an old
    /// reference must not be replayed to a restarted service), two queued, two held (the reader
    /// keeps the newest while it looks for a newer one).
    pub const INPUT: ServiceQos = ServiceQos {
        history_size: 0,
        buffer_size: 2,
        max_borrowed: 2,
    };

    fn validate(&self, section: &str) -> Result<(), ConfigError> {
        check_range(
            &format!("publish.{section}.history_size"),
            self.history_size,
            0,
            64,
        )?;
        check_range(
            &format!("publish.{section}.buffer_size"),
            self.buffer_size,
            1,
            64,
        )?;
        check_range(
            &format!("publish.{section}.max_borrowed"),
            self.max_borrowed,
            1,
            16,
        )?;
        Ok(())
    }
}

impl Default for ServiceQos {
    fn default() -> Self {
        Self::MAP
    }
}

/// The `[publish]` section: where the services live and how they queue.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PublishConfig {
    /// Prefix of every service name (`<prefix>traversability/image`, ...). Default `mosts/`.
    pub prefix: String,
    /// iceoryx2 root directory for its metadata (node and service files); the shared memory itself
    /// lives in `/dev/shm`. Default `/tmp/mosts-iceoryx2` for development; use `/run/mosts` for the
    /// systemd service (`RuntimeDirectory=mosts`), since `PrivateTmp` hides `/tmp` and tmp
    /// cleaners may delete files under a running service. All processes must use the same path
    /// and run as the same user.
    pub root_path: String,
    /// Subscribers each output service accepts (planners, loggers, ...).
    pub max_subscribers: usize,
    /// Processes that may open one service at the same time.
    pub max_nodes: usize,
    /// Planners that may send reference images.
    pub max_reference_senders: usize,
    /// Largest traversability image width the publisher preallocates shared memory for, pixels
    /// (at most the layout's 1280; the reference and camera inputs always accept 1280x720).
    pub max_image_width: u32,
    /// Largest traversability image height the publisher preallocates.
    pub max_image_height: u32,
    /// Largest grid side (cells) the publisher preallocates.
    pub max_grid_side: u32,
    /// Traversability image queues.
    pub traversability_image: ServiceQos,
    /// Bird's-eye traversability grid queues.
    pub traversability_grid: ServiceQos,
    /// Obstacle grid queues.
    pub obstacle_grid: ServiceQos,
    /// Ground plane queues.
    pub ground_plane: ServiceQos,
    /// Status queues.
    pub status: ServiceQos,
    /// Reference input queues.
    pub reference: ServiceQos,
    /// Camera input queues.
    pub camera: ServiceQos,
}

impl Default for PublishConfig {
    fn default() -> Self {
        Self {
            prefix: "mosts/".into(),
            root_path: "/tmp/mosts-iceoryx2".into(),
            max_subscribers: 8,
            max_nodes: 16,
            max_reference_senders: 4,
            max_image_width: layout::MAX_IMAGE_WIDTH,
            max_image_height: layout::MAX_IMAGE_HEIGHT,
            max_grid_side: 400,
            traversability_image: ServiceQos::MAP,
            traversability_grid: ServiceQos::MAP,
            obstacle_grid: ServiceQos::MAP,
            ground_plane: ServiceQos::MAP,
            status: ServiceQos::MAP,
            reference: ServiceQos::INPUT,
            camera: ServiceQos::INPUT,
        }
    }
}

impl PublishConfig {
    /// A configuration with a given prefix and root (tests, examples); everything else default.
    pub fn with_prefix_and_root(prefix: &str, root_path: &str) -> Self {
        Self {
            prefix: prefix.into(),
            root_path: root_path.into(),
            ..Self::default()
        }
    }

    /// Check names and ranges.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.prefix.is_empty()
            || self.prefix.len() > 128
            || !self.prefix.is_ascii()
            || self.prefix.chars().any(|c| c.is_ascii_control())
        {
            return Err(ConfigError::OutOfRange {
                field: "publish.prefix".into(),
                value: self.prefix.clone(),
                expected: "1 to 128 printable ASCII characters".into(),
            });
        }
        if !self.root_path.starts_with('/') || self.root_path.len() > 200 {
            return Err(ConfigError::OutOfRange {
                field: "publish.root_path".into(),
                value: self.root_path.clone(),
                expected: "an absolute path of at most 200 characters".into(),
            });
        }
        check_range("publish.max_subscribers", self.max_subscribers, 1, 64)?;
        check_range("publish.max_nodes", self.max_nodes, 2, 256)?;
        check_range(
            "publish.max_reference_senders",
            self.max_reference_senders,
            1,
            16,
        )?;
        check_range(
            "publish.max_image_width",
            self.max_image_width,
            1,
            layout::MAX_IMAGE_WIDTH,
        )?;
        check_range(
            "publish.max_image_height",
            self.max_image_height,
            1,
            layout::MAX_IMAGE_HEIGHT,
        )?;
        check_range(
            "publish.max_grid_side",
            self.max_grid_side,
            1,
            layout::MAX_GRID_SIDE,
        )?;
        self.traversability_image.validate("traversability_image")?;
        self.traversability_grid.validate("traversability_grid")?;
        self.obstacle_grid.validate("obstacle_grid")?;
        self.ground_plane.validate("ground_plane")?;
        self.status.validate("status")?;
        self.reference.validate("reference")?;
        self.camera.validate("camera")?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_validates() {
        PublishConfig::default().validate().expect("valid");
    }

    #[test]
    fn bad_values_are_named() {
        let mut c = PublishConfig {
            root_path: "relative".into(),
            ..PublishConfig::default()
        };
        let e = c.validate().expect_err("relative root rejected");
        assert!(e.to_string().contains("publish.root_path"), "{e}");
        c.root_path = "/tmp/x".into();
        c.camera.buffer_size = 0;
        let e = c.validate().expect_err("zero buffer rejected");
        assert!(e.to_string().contains("publish.camera.buffer_size"), "{e}");
    }

    #[test]
    fn header_is_generated_from_the_table() {
        assert_eq!(C_HEADER, cgen::c_header());
    }
}
