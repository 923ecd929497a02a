//! The obstacle grid and ground-plane outputs on a publisher of their own, for the ground-plane
//! thread of the service.
//!
//! iceoryx2 ports are not `Send`, and the obstacle grid is rendered from state that lives on the
//! ground-plane thread (hit / floor counts, fused log-odds). A [`GroundPublisher`] created on that
//! thread lets the stage write the grid cells straight into the loaned sample (loan, write in
//! place, send: no map is copied on the way) and send the plane, without handing either to the
//! publisher thread. It has its own node and notifier on the same `events` service, so planners
//! see no difference: same services, same event ids.
//!
//! The main [`Publisher`](super::Publisher) is then created with
//! [`create_without_ground`](super::Publisher::create_without_ground) so each service has one
//! publisher port (a restarted service overlapping briefly with a dying one needs the second).

use iceoryx2::node::Node;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::update_connections::UpdateConnections;

use super::payload::{GridHeader, GroundPlane};
use super::publisher::{
    fixed_out, grid_header, loan_slice, send_fixed_on, slice_out, FixedOut, GridGeometry, MapLoan,
    SliceOut,
};
use super::services::{self, EventService, Ipc};
use super::{layout, PublishConfig, PublishError};

/// The obstacle grid and ground plane ports (shared with [`super::Publisher::create`]).
pub(super) fn ground_outputs(
    node: &Node<Ipc>,
    cfg: &PublishConfig,
) -> Result<(SliceOut<i8, GridHeader>, FixedOut<GroundPlane>), PublishError> {
    let grid_max = cfg.max_grid_side as usize * cfg.max_grid_side as usize;
    let grid = slice_out(
        node,
        cfg,
        layout::SERVICE_OBSTACLE_GRID,
        &cfg.obstacle_grid,
        grid_max,
        layout::EVENT_OBSTACLE_GRID,
    )?;
    let plane = fixed_out(
        node,
        cfg,
        layout::SERVICE_GROUND_PLANE,
        &cfg.ground_plane,
        layout::EVENT_GROUND_PLANE,
    )?;
    Ok((grid, plane))
}

/// Hand late-joining subscribers of both services their history.
pub(super) fn update_ground_connections(
    grid: &SliceOut<i8, GridHeader>,
    plane: &FixedOut<GroundPlane>,
) -> Result<(), PublishError> {
    grid.port
        .update_connections()
        .map_err(PublishError::ipc(&grid.name, "update_connections"))?;
    plane
        .port
        .update_connections()
        .map_err(PublishError::ipc(&plane.name, "update_connections"))
}

/// Publisher of `obstacles/grid` and `ground/plane`. Not `Send`: create it on the thread that
/// renders the obstacle grid.
pub struct GroundPublisher {
    cfg: PublishConfig,
    _node: Node<Ipc>,
    grid: SliceOut<i8, GridHeader>,
    plane: FixedOut<GroundPlane>,
    events_name: String,
    _events: EventService,
    notifier: Notifier<Ipc>,
}

impl GroundPublisher {
    /// Create a node of its own and the two ports (the services are opened or created).
    pub fn create(cfg: &PublishConfig) -> Result<Self, PublishError> {
        let node = services::create_node(cfg, &format!("mosts-ground-{}", std::process::id()))?;
        let (grid, plane) = ground_outputs(&node, cfg)?;
        let (events_name, events) =
            services::open_event_service(&node, cfg, layout::SERVICE_EVENTS)?;
        let notifier = events
            .notifier_builder()
            .create()
            .map_err(PublishError::ipc(&events_name, "create notifier"))?;
        Ok(Self {
            cfg: cfg.clone(),
            _node: node,
            grid,
            plane,
            events_name,
            _events: events,
            notifier,
        })
    }

    /// Loan an obstacle grid of `geometry`: write every cell (`layout::CELL_*`) in place, then
    /// send.
    pub fn loan_obstacle_grid(
        &self,
        geometry: &GridGeometry,
    ) -> Result<MapLoan<'_, i8, GridHeader>, PublishError> {
        let (header, cells) = grid_header(&self.grid, geometry, self.cfg.max_grid_side)?;
        loan_slice(&self.grid, &self.notifier, &self.events_name, cells, header)
    }

    /// Publish the ground plane (small: written by value).
    pub fn publish_ground_plane(&self, plane: &GroundPlane) -> Result<usize, PublishError> {
        send_fixed_on(&self.plane, &self.notifier, &self.events_name, plane)
    }

    /// Connect subscribers that joined since the last send (see
    /// [`Publisher::update_connections`](super::Publisher::update_connections)).
    pub fn update_connections(&self) -> Result<(), PublishError> {
        update_ground_connections(&self.grid, &self.plane)
    }
}
