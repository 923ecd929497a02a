//! The one description of the shared-memory payload layouts, and the C header generator.
//!
//! This file is compiled twice: as the library module `mosts::publish::layout` and, through
//! `#[path]`, inside `build.rs`, which calls `cgen::c_header` to write `mosts_payloads.h`. It
//! therefore uses `std` only. The constants below are the single source of truth for both languages; the
//! struct tables describe the `#[repr(C)]` types of `payload.rs` field by field, and a unit test in
//! `payload.rs` proves table and Rust structs agree (field names, order, types, offsets and sizes,
//! exhaustively). `tests/c_header.rs` then compiles the header with gcc and compares C's `offsetof`
//! with Rust's `offset_of!`.
//!
//! Layout rules that keep C and Rust identical without packing pragmas: every field is a fixed-width
//! integer, an `f32`, an array of those, or a described struct; every struct is padded explicitly
//! (`reserved*` fields) so it has no implicit padding at all.

/// Version of every payload layout; bumped whenever a struct, a constant's meaning or a service's
/// element type changes. It is the first field of every payload and is also part of every iceoryx2
/// type name (`mosts/v3/...`), so a process with another layout gets `IncompatibleTypes` on open.
///
/// History: 1 first release; 2 `Status` gained `frames_rejected` and `publish_errors`; 3 `Status`
/// gained `network_fallbacks`, flags `FLAG_NETWORK_VETO_FRONT`, `FLAG_NETWORK_DEGENERATE` and
/// `FLAG_GEOMETRY_FALLBACK`.
pub const LAYOUT_VERSION: u32 = 3;

// ---- Status flags (FrameHeader::status_flags) ----------------------------------------------------

/// No floor plane was found in this frame (the ground-plane payload holds the last good plane).
pub const FLAG_NO_PLANE: u32 = 1 << 0;
/// Too few valid depth points to fit a plane.
pub const FLAG_TOO_FEW_POINTS: u32 = 1 << 1;
/// The newest IMU sample is older than the configured limit; the attitude is extrapolated.
pub const FLAG_IMU_STALE: u32 = 1 << 2;
/// The frame carried no IMU samples at all; the cloud was not levelled by the IMU.
pub const FLAG_IMU_MISSING: u32 = 1 << 3;
/// The depth image had no valid measurement (all zero).
pub const FLAG_NO_DEPTH: u32 = 1 << 4;
/// The reference image changed with this frame (the first frame using a new reference).
pub const FLAG_REFERENCE_CHANGED: u32 = 1 << 5;
/// An IMU sample was not finite (NaN / infinity) and was ignored.
pub const FLAG_IMU_INVALID: u32 = 1 << 6;
/// An input frame was rejected: malformed on the camera input service (payload length or layout
/// version contradicting its header, impossible sizes) or of another size than the first frame.
/// Set on the status report sent at once and on the next frame's outputs; counted in
/// `Status::frames_rejected`.
pub const FLAG_INPUT_INVALID: u32 = 1 << 7;
/// The texture network did not run on this frame; classes come from geometry alone.
pub const FLAG_NO_TEXTURE: u32 = 1 << 8;
/// At least one frame was dropped between the previous published frame and this one.
pub const FLAG_FRAMES_DROPPED: u32 = 1 << 9;
/// The network vetoed more than `network.fail_safe.max_front_veto_fraction` of the ground pixels
/// in the front region (bottom centre of the image); the frame falls back to geometry
/// (`FLAG_GEOMETRY_FALLBACK`).
pub const FLAG_NETWORK_VETO_FRONT: u32 = 1 << 10;
/// The network's output over the ground pixels was degenerate: almost all near 0 (the frame falls
/// back to geometry, `FLAG_GEOMETRY_FALLBACK`) or almost all near 1 (uninformative; flagged only,
/// the network's map is kept). Without `FLAG_GEOMETRY_FALLBACK` it is the near-1 case.
pub const FLAG_NETWORK_DEGENERATE: u32 = 1 << 11;
/// This frame's drivable map is geometry only: every ground pixel is drivable, no texture
/// obstacles. Set when the fail-safe replaced the network's verdict (`FLAG_NETWORK_VETO_FRONT` or
/// `FLAG_NETWORK_DEGENERATE`; counted in `Status::network_fallbacks`) and when the network did not
/// run (`FLAG_NO_TEXTURE`).
pub const FLAG_GEOMETRY_FALLBACK: u32 = 1 << 12;

// ---- Per-pixel classes of the traversability image ---------------------------------------------

/// No depth at this pixel: nothing is known.
pub const CLASS_UNKNOWN: u8 = 0;
/// Floor geometry and the reference texture: drivable.
pub const CLASS_DRIVABLE: u8 = 1;
/// Floor geometry but another texture (cables, socks, spills): a small obstacle.
pub const CLASS_TEXTURE_OBSTACLE: u8 = 2;
/// Not on the floor plane: an obstacle seen by depth.
pub const CLASS_GEOMETRIC_OBSTACLE: u8 = 3;

// ---- Occupancy values (nav_msgs/OccupancyGrid semantics) ----------------------------------------

/// Cell not observed.
pub const CELL_UNKNOWN: i8 = -1;
/// Cell observed free.
pub const CELL_FREE: i8 = 0;
/// Cell observed occupied.
pub const CELL_OCCUPIED: i8 = 100;

// ---- Capacities ---------------------------------------------------------------------------------

/// Largest image width a service accepts (traversability image, reference, camera input), pixels.
pub const MAX_IMAGE_WIDTH: u32 = 1280;
/// Largest image height a service accepts, pixels.
pub const MAX_IMAGE_HEIGHT: u32 = 720;
/// Largest side of the optional probability map, pixels.
pub const MAX_PROB_SIDE: u32 = 256;
/// Largest grid side (cells) of the bird's-eye grids.
pub const MAX_GRID_SIDE: u32 = 1024;
/// IMU samples a camera input frame can carry.
pub const MAX_IMU_SAMPLES: u32 = 64;
/// Pipeline stages reported in the status payload.
pub const STAGE_COUNT: u32 = 6;

// ---- Stage indices of the status arrays -----------------------------------------------------------

/// Camera / IMU source (time to obtain a frame).
pub const STAGE_SOURCE: u32 = 0;
/// Ground-plane stage.
pub const STAGE_GROUND: u32 = 1;
/// MOSTS network stage.
pub const STAGE_NETWORK: u32 = 2;
/// Traversability fusion and bird's-eye projection.
pub const STAGE_FUSION: u32 = 3;
/// Publishing (loan, write, send).
pub const STAGE_PUBLISH: u32 = 4;
/// Camera capture to publish, end to end.
pub const STAGE_END_TO_END: u32 = 5;

// ---- Event ids on the `events` service (one per output service) ---------------------------------

/// A traversability image was published.
pub const EVENT_TRAVERSABILITY_IMAGE: u32 = 1;
/// A bird's-eye traversability grid was published.
pub const EVENT_TRAVERSABILITY_GRID: u32 = 2;
/// An obstacle grid was published.
pub const EVENT_OBSTACLE_GRID: u32 = 3;
/// A ground plane was published.
pub const EVENT_GROUND_PLANE: u32 = 4;
/// A status report was published.
pub const EVENT_STATUS: u32 = 5;
/// A reference image was sent (on `reference/events`).
pub const EVENT_REFERENCE: u32 = 6;
/// A camera frame was sent (on `camera/events`).
pub const EVENT_CAMERA_FRAME: u32 = 7;
/// Largest event id used (the event services are created with this maximum).
pub const EVENT_ID_MAX: u32 = 7;

// ---- Service names, appended to the configured prefix (default `mosts/`) ------------------------

/// Traversability image: `[u8]` classes (+ optional probability plane), `TraversabilityImageHeader`.
pub const SERVICE_TRAVERSABILITY_IMAGE: &str = "traversability/image";
/// Bird's-eye traversability grid: `[i8]` cells, `GridHeader`.
pub const SERVICE_TRAVERSABILITY_GRID: &str = "traversability/grid";
/// Obstacle grid (depth only): `[i8]` cells, `GridHeader`.
pub const SERVICE_OBSTACLE_GRID: &str = "obstacles/grid";
/// Ground plane and attitude: fixed `GroundPlane`.
pub const SERVICE_GROUND_PLANE: &str = "ground/plane";
/// Pipeline status: fixed `Status`.
pub const SERVICE_STATUS: &str = "status";
/// Wake-ups for all output services (event ids `EVENT_*`).
pub const SERVICE_EVENTS: &str = "events";
/// Reference image input from planners: `[u8]` RGB8, `ReferenceHeader`.
pub const SERVICE_REFERENCE_IMAGE: &str = "reference/image";
/// Wake-ups for the reference input.
pub const SERVICE_REFERENCE_EVENTS: &str = "reference/events";
/// Camera input from a driver process: `[u8]` color then depth, `CameraFrameHeader`.
pub const SERVICE_CAMERA_FRAME: &str = "camera/frame";
/// Wake-ups for the camera input.
pub const SERVICE_CAMERA_EVENTS: &str = "camera/events";

// ---- iceoryx2 type names (must match `#[type_name]` in payload.rs; a test checks) ---------------

/// Type name of `FrameHeader`.
pub const TYPE_FRAME_HEADER: &str = "mosts/v3/FrameHeader";
/// Type name of `TraversabilityImageHeader`.
pub const TYPE_TRAVERSABILITY_IMAGE_HEADER: &str = "mosts/v3/TraversabilityImageHeader";
/// Type name of `GridHeader`.
pub const TYPE_GRID_HEADER: &str = "mosts/v3/GridHeader";
/// Type name of `GroundPlane`.
pub const TYPE_GROUND_PLANE: &str = "mosts/v3/GroundPlane";
/// Type name of `Status`.
pub const TYPE_STATUS: &str = "mosts/v3/Status";
/// Type name of `ReferenceHeader`.
pub const TYPE_REFERENCE_HEADER: &str = "mosts/v3/ReferenceHeader";
/// Type name of `ShmImuSample`.
pub const TYPE_IMU_SAMPLE: &str = "mosts/v3/ImuSample";
/// Type name of `CameraFrameHeader`.
pub const TYPE_CAMERA_FRAME_HEADER: &str = "mosts/v3/CameraFrameHeader";
/// Type name iceoryx2 gives the `u8` slice element.
pub const TYPE_ELEMENT_U8: &str = "u8";
/// Type name iceoryx2 gives the `i8` slice element.
pub const TYPE_ELEMENT_I8: &str = "i8";

// ---- Struct tables ------------------------------------------------------------------------------

/// A field type in the C view.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CType {
    /// `uint8_t`
    U8,
    /// `int8_t`
    I8,
    /// `uint16_t`
    U16,
    /// `uint32_t`
    U32,
    /// `uint64_t`
    U64,
    /// `float` (IEEE 754 binary32)
    F32,
    /// A struct described in [`STRUCTS`], by its Rust name.
    Struct(&'static str),
}

/// One field of a described struct.
#[derive(Debug, Clone, Copy)]
pub struct CField {
    /// Field name (same in Rust and C).
    pub name: &'static str,
    /// Element type.
    pub ty: CType,
    /// Array length; 0 for a scalar.
    pub len: usize,
    /// Doc line with units and frame.
    pub doc: &'static str,
}

/// One described `#[repr(C)]` struct.
#[derive(Debug, Clone, Copy)]
pub struct CStruct {
    /// Rust name; the C name is `mosts_` + snake case.
    pub name: &'static str,
    /// iceoryx2 type name (empty for structs only used nested).
    pub type_name: &'static str,
    /// Doc comment.
    pub doc: &'static str,
    /// Fields in declaration order.
    pub fields: &'static [CField],
}

const fn f(name: &'static str, ty: CType, doc: &'static str) -> CField {
    CField {
        name,
        ty,
        len: 0,
        doc,
    }
}

const fn a(name: &'static str, ty: CType, len: usize, doc: &'static str) -> CField {
    CField { name, ty, len, doc }
}

use CType::{Struct, F32, U32, U64};

/// Every payload struct, nested ones before their users.
pub const STRUCTS: &[CStruct] = &[
    CStruct {
        name: "FrameHeader",
        type_name: TYPE_FRAME_HEADER,
        doc: "First member of every payload. Stamps are CLOCK_MONOTONIC nanoseconds.",
        fields: &[
            f("layout_version", U32, "MOSTS_LAYOUT_VERSION of the writer"),
            f("status_flags", U32, "MOSTS_FLAG_* bits"),
            f(
                "sequence",
                U64,
                "per-service counter, +1 per sample sent by this publisher run",
            ),
            f(
                "source_frame_id",
                U64,
                "sequence number of the camera frame this was computed from",
            ),
            f("capture_ns", U64, "capture stamp of that camera frame, ns"),
            f("publish_ns", U64, "stamp taken just before sending, ns"),
            f(
                "reference_id",
                U64,
                "id of the reference image used (0: embedded default)",
            ),
            f(
                "reference_hash",
                U64,
                "FNV-1a 64 of the reference RGB8 bytes used",
            ),
        ],
    },
    CStruct {
        name: "TraversabilityImageHeader",
        type_name: TYPE_TRAVERSABILITY_IMAGE_HEADER,
        doc: "User header of the traversability image. Payload: uint8_t[width*height] classes \
              (MOSTS_CLASS_*, row-major, camera pixels) followed, when prob_width > 0, by \
              uint8_t[prob_width*prob_height] texture probability (value/255) at prob_offset.",
        fields: &[
            f("header", Struct("FrameHeader"), "common header"),
            f("width", U32, "class image width, pixels"),
            f("height", U32, "class image height, pixels"),
            f(
                "prob_width",
                U32,
                "probability map width, pixels (0: absent)",
            ),
            f(
                "prob_height",
                U32,
                "probability map height, pixels (0: absent)",
            ),
            f(
                "prob_offset",
                U32,
                "byte offset of the probability map in the payload",
            ),
            f(
                "probability_threshold",
                F32,
                "texture probability at or above which a floor pixel is drivable",
            ),
        ],
    },
    CStruct {
        name: "GridHeader",
        type_name: TYPE_GRID_HEADER,
        doc: "User header of the bird's-eye grids (nav_msgs/OccupancyGrid semantics). Payload: \
              int8_t[width*height], row-major, row index along +y, column index along +x of the \
              grid frame; values MOSTS_CELL_* (-1 unknown, 0 free, 100 occupied). Grid frame: the \
              levelled robot frame (x forward, y left, z up, origin below the camera on the floor) \
              rotated by origin_yaw_rad and shifted to (origin_x_m, origin_y_m), the corner of \
              cell (0,0).",
        fields: &[
            f("header", Struct("FrameHeader"), "common header"),
            f("width", U32, "cells along x"),
            f("height", U32, "cells along y"),
            f("resolution_m", F32, "cell side, metres"),
            f(
                "origin_x_m",
                F32,
                "x of the corner of cell (0,0) in the levelled robot frame, metres",
            ),
            f(
                "origin_y_m",
                F32,
                "y of the corner of cell (0,0) in the levelled robot frame, metres",
            ),
            f(
                "origin_yaw_rad",
                F32,
                "rotation of the grid axes about z, radians",
            ),
        ],
    },
    CStruct {
        name: "GroundPlane",
        type_name: TYPE_GROUND_PLANE,
        doc: "Floor plane and IMU attitude. Plane in the camera optical frame (x right, y down, \
              z forward): normal . p + d_m = 0, normal unit length pointing from the floor to the \
              camera. Invalid (last good plane) when MOSTS_FLAG_NO_PLANE is set.",
        fields: &[
            f("header", Struct("FrameHeader"), "common header"),
            a("normal", F32, 3, "unit plane normal, camera optical frame"),
            f("d_m", F32, "plane offset, metres"),
            f("pitch_rad", F32, "camera pitch from the IMU, radians"),
            f("roll_rad", F32, "camera roll from the IMU, radians"),
            f(
                "camera_height_m",
                F32,
                "camera height above the plane, metres",
            ),
            f("inliers", U32, "points on the plane"),
            f("points", U32, "points considered (after voxel filter)"),
            f("reserved", U32, "zero"),
        ],
    },
    CStruct {
        name: "Status",
        type_name: TYPE_STATUS,
        doc: "Pipeline health, published about once a second. Arrays are indexed by MOSTS_STAGE_*.",
        fields: &[
            f(
                "header",
                Struct("FrameHeader"),
                "common header (status_flags: flags of the last frame)",
            ),
            f(
                "fps",
                F32,
                "published frames per second over the last report interval",
            ),
            f("stage_count", U32, "MOSTS_STAGE_COUNT"),
            a(
                "latency_p50_ms",
                F32,
                STAGE_COUNT as usize,
                "median stage latency, milliseconds",
            ),
            a(
                "latency_p99_ms",
                F32,
                STAGE_COUNT as usize,
                "99th percentile stage latency, milliseconds",
            ),
            f("frames_in", U64, "frames read from the source since start"),
            f("frames_published", U64, "frames published since start"),
            a(
                "drops",
                U64,
                STAGE_COUNT as usize,
                "frames dropped in front of each stage since start",
            ),
            f(
                "frames_rejected",
                U64,
                "input frames rejected (MOSTS_FLAG_INPUT_INVALID) since start",
            ),
            f(
                "publish_errors",
                U64,
                "samples that could not be loaned or sent since start",
            ),
            f(
                "network_fallbacks",
                U64,
                "frames whose network verdict the fail-safe replaced by geometry \
                 (MOSTS_FLAG_GEOMETRY_FALLBACK with the network run) since start",
            ),
        ],
    },
    CStruct {
        name: "ReferenceHeader",
        type_name: TYPE_REFERENCE_HEADER,
        doc:
            "User header of a reference image sent by a planner. Payload: uint8_t[width*height*3] \
              RGB8, row-major. header.reference_id is the sender's id (non-zero), \
              header.reference_hash the FNV-1a 64 of the payload bytes.",
        fields: &[
            f("header", Struct("FrameHeader"), "common header"),
            f("width", U32, "pixels"),
            f("height", U32, "pixels"),
        ],
    },
    CStruct {
        name: "ShmImuSample",
        type_name: TYPE_IMU_SAMPLE,
        doc: "One IMU reading in the camera optical frame.",
        fields: &[
            f("stamp_ns", U64, "CLOCK_MONOTONIC, ns"),
            a(
                "accel_mps2",
                F32,
                3,
                "specific force, m/s^2 (points up at rest)",
            ),
            a("gyro_radps", F32, 3, "angular rate, rad/s"),
        ],
    },
    CStruct {
        name: "CameraFrameHeader",
        type_name: TYPE_CAMERA_FRAME_HEADER,
        doc: "User header of a camera input frame. Payload: uint8_t[color_width*color_height*3] \
              RGB8 at offset 0, then uint16_t[depth_width*depth_height] depth (native endian, \
              0 = no measurement, metres = value * depth_scale_m) at byte offset depth_offset. \
              header.source_frame_id is the driver's frame counter, header.capture_ns its stamp.",
        fields: &[
            f("header", Struct("FrameHeader"), "common header"),
            f("imu_count", U32, "valid entries of imu"),
            f("color_width", U32, "pixels"),
            f("color_height", U32, "pixels"),
            f("depth_width", U32, "pixels"),
            f("depth_height", U32, "pixels"),
            f("depth_scale_m", F32, "metres per depth unit"),
            f(
                "depth_offset",
                U32,
                "byte offset of the depth image in the payload (even)",
            ),
            a(
                "depth_intrinsics",
                F32,
                4,
                "fx, fy, cx, cy of the depth image, pixels",
            ),
            a(
                "color_intrinsics",
                F32,
                4,
                "fx, fy, cx, cy of the color image, pixels",
            ),
            a(
                "color_from_depth_rotation",
                F32,
                9,
                "row-major rotation, identity when registered",
            ),
            a(
                "color_from_depth_translation_m",
                F32,
                3,
                "translation, metres",
            ),
            f("reserved", U32, "zero"),
            a(
                "imu",
                Struct("ShmImuSample"),
                MAX_IMU_SAMPLES as usize,
                "samples since the previous frame, oldest first",
            ),
        ],
    },
];

/// A service as the C header describes it.
#[derive(Debug, Clone, Copy)]
pub struct CService {
    /// Macro suffix, e.g. `TRAVERSABILITY_IMAGE`.
    pub macro_name: &'static str,
    /// Name suffix after the prefix.
    pub suffix: &'static str,
    /// Payload type name (slice element or fixed struct).
    pub payload_type: &'static str,
    /// Whether the payload is a slice (iceoryx2 dynamic type variant).
    pub slice: bool,
    /// User header type name (empty: none).
    pub user_header_type: &'static str,
}

/// The publish-subscribe services.
pub const SERVICES: &[CService] = &[
    CService {
        macro_name: "TRAVERSABILITY_IMAGE",
        suffix: SERVICE_TRAVERSABILITY_IMAGE,
        payload_type: TYPE_ELEMENT_U8,
        slice: true,
        user_header_type: TYPE_TRAVERSABILITY_IMAGE_HEADER,
    },
    CService {
        macro_name: "TRAVERSABILITY_GRID",
        suffix: SERVICE_TRAVERSABILITY_GRID,
        payload_type: TYPE_ELEMENT_I8,
        slice: true,
        user_header_type: TYPE_GRID_HEADER,
    },
    CService {
        macro_name: "OBSTACLE_GRID",
        suffix: SERVICE_OBSTACLE_GRID,
        payload_type: TYPE_ELEMENT_I8,
        slice: true,
        user_header_type: TYPE_GRID_HEADER,
    },
    CService {
        macro_name: "GROUND_PLANE",
        suffix: SERVICE_GROUND_PLANE,
        payload_type: TYPE_GROUND_PLANE,
        slice: false,
        user_header_type: "",
    },
    CService {
        macro_name: "STATUS",
        suffix: SERVICE_STATUS,
        payload_type: TYPE_STATUS,
        slice: false,
        user_header_type: "",
    },
    CService {
        macro_name: "REFERENCE_IMAGE",
        suffix: SERVICE_REFERENCE_IMAGE,
        payload_type: TYPE_ELEMENT_U8,
        slice: true,
        user_header_type: TYPE_REFERENCE_HEADER,
    },
    CService {
        macro_name: "CAMERA_FRAME",
        suffix: SERVICE_CAMERA_FRAME,
        payload_type: TYPE_ELEMENT_U8,
        slice: true,
        user_header_type: TYPE_CAMERA_FRAME_HEADER,
    },
];

/// Integer constants exported to C: (macro suffix, value, C type, doc).
pub const CONSTANTS: &[(&str, i64, &str, &str)] = &[
    (
        "LAYOUT_VERSION",
        LAYOUT_VERSION as i64,
        "u",
        "layout version of every payload",
    ),
    (
        "FLAG_NO_PLANE",
        FLAG_NO_PLANE as i64,
        "u",
        "no floor plane found",
    ),
    (
        "FLAG_TOO_FEW_POINTS",
        FLAG_TOO_FEW_POINTS as i64,
        "u",
        "too few depth points",
    ),
    (
        "FLAG_IMU_STALE",
        FLAG_IMU_STALE as i64,
        "u",
        "IMU samples too old",
    ),
    (
        "FLAG_IMU_MISSING",
        FLAG_IMU_MISSING as i64,
        "u",
        "no IMU samples",
    ),
    (
        "FLAG_NO_DEPTH",
        FLAG_NO_DEPTH as i64,
        "u",
        "depth image empty",
    ),
    (
        "FLAG_REFERENCE_CHANGED",
        FLAG_REFERENCE_CHANGED as i64,
        "u",
        "first frame with a new reference",
    ),
    (
        "FLAG_IMU_INVALID",
        FLAG_IMU_INVALID as i64,
        "u",
        "non-finite IMU sample ignored",
    ),
    (
        "FLAG_INPUT_INVALID",
        FLAG_INPUT_INVALID as i64,
        "u",
        "input frame rejected",
    ),
    (
        "FLAG_NO_TEXTURE",
        FLAG_NO_TEXTURE as i64,
        "u",
        "network did not run",
    ),
    (
        "FLAG_FRAMES_DROPPED",
        FLAG_FRAMES_DROPPED as i64,
        "u",
        "frames dropped since the previous output",
    ),
    (
        "FLAG_NETWORK_VETO_FRONT",
        FLAG_NETWORK_VETO_FRONT as i64,
        "u",
        "network vetoed the floor in front of the robot",
    ),
    (
        "FLAG_NETWORK_DEGENERATE",
        FLAG_NETWORK_DEGENERATE as i64,
        "u",
        "network output almost all near 0 or near 1",
    ),
    (
        "FLAG_GEOMETRY_FALLBACK",
        FLAG_GEOMETRY_FALLBACK as i64,
        "u",
        "drivable map is geometry only",
    ),
    ("CLASS_UNKNOWN", CLASS_UNKNOWN as i64, "u", "no depth"),
    (
        "CLASS_DRIVABLE",
        CLASS_DRIVABLE as i64,
        "u",
        "floor with the reference texture",
    ),
    (
        "CLASS_TEXTURE_OBSTACLE",
        CLASS_TEXTURE_OBSTACLE as i64,
        "u",
        "floor with another texture",
    ),
    (
        "CLASS_GEOMETRIC_OBSTACLE",
        CLASS_GEOMETRIC_OBSTACLE as i64,
        "u",
        "off the floor plane",
    ),
    (
        "CELL_UNKNOWN",
        CELL_UNKNOWN as i64,
        "",
        "grid cell not observed",
    ),
    ("CELL_FREE", CELL_FREE as i64, "", "grid cell free"),
    (
        "CELL_OCCUPIED",
        CELL_OCCUPIED as i64,
        "",
        "grid cell occupied",
    ),
    ("MAX_IMAGE_WIDTH", MAX_IMAGE_WIDTH as i64, "u", "pixels"),
    ("MAX_IMAGE_HEIGHT", MAX_IMAGE_HEIGHT as i64, "u", "pixels"),
    ("MAX_PROB_SIDE", MAX_PROB_SIDE as i64, "u", "pixels"),
    ("MAX_GRID_SIDE", MAX_GRID_SIDE as i64, "u", "cells"),
    (
        "MAX_IMU_SAMPLES",
        MAX_IMU_SAMPLES as i64,
        "u",
        "per camera frame",
    ),
    (
        "STAGE_COUNT",
        STAGE_COUNT as i64,
        "u",
        "entries of the status arrays",
    ),
    (
        "STAGE_SOURCE",
        STAGE_SOURCE as i64,
        "u",
        "status array index",
    ),
    (
        "STAGE_GROUND",
        STAGE_GROUND as i64,
        "u",
        "status array index",
    ),
    (
        "STAGE_NETWORK",
        STAGE_NETWORK as i64,
        "u",
        "status array index",
    ),
    (
        "STAGE_FUSION",
        STAGE_FUSION as i64,
        "u",
        "status array index",
    ),
    (
        "STAGE_PUBLISH",
        STAGE_PUBLISH as i64,
        "u",
        "status array index",
    ),
    (
        "STAGE_END_TO_END",
        STAGE_END_TO_END as i64,
        "u",
        "status array index",
    ),
    (
        "EVENT_TRAVERSABILITY_IMAGE",
        EVENT_TRAVERSABILITY_IMAGE as i64,
        "u",
        "event id",
    ),
    (
        "EVENT_TRAVERSABILITY_GRID",
        EVENT_TRAVERSABILITY_GRID as i64,
        "u",
        "event id",
    ),
    (
        "EVENT_OBSTACLE_GRID",
        EVENT_OBSTACLE_GRID as i64,
        "u",
        "event id",
    ),
    (
        "EVENT_GROUND_PLANE",
        EVENT_GROUND_PLANE as i64,
        "u",
        "event id",
    ),
    ("EVENT_STATUS", EVENT_STATUS as i64, "u", "event id"),
    ("EVENT_REFERENCE", EVENT_REFERENCE as i64, "u", "event id"),
    (
        "EVENT_CAMERA_FRAME",
        EVENT_CAMERA_FRAME as i64,
        "u",
        "event id",
    ),
    (
        "EVENT_ID_MAX",
        EVENT_ID_MAX as i64,
        "u",
        "event_id_max_value of the event services",
    ),
];
