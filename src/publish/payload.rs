//! The `#[repr(C)]` payload types that travel through iceoryx2 shared memory.
//!
//! Two shapes:
//! * **Slice services** (maps and images): the payload is a slice of `u8` / `i8` elements of exactly
//!   the size of this frame's map, and the metadata is an iceoryx2 *user header* (a struct below
//!   that starts with [`FrameHeader`]). Slices instead of fixed-capacity arrays because the maps
//!   vary in size (848x480 vs 1280x720, 200x200 vs larger grids) and because a slice of plain
//!   integers can be written in place without ever materialising an uninitialised struct.
//! * **Fixed services** (ground plane, status): one small struct that starts with [`FrameHeader`].
//!
//! No pointers, no `bool`, no enums: only fixed-width integers, `f32` and arrays of those, with
//! explicit `reserved` fields so no struct has implicit padding (C and Rust then agree by
//! construction; `layout.rs` describes every field and the tests below check it exhaustively).
//! Type names carry the layout version (`mosts/v3/...`), see [`super::layout`].

use iceoryx2::prelude::*;

use super::layout;

/// First member of every payload: layout version, counters, stamps (CLOCK_MONOTONIC ns), flags and
/// the reference image in use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("mosts/v3/FrameHeader")]
pub struct FrameHeader {
    /// [`layout::LAYOUT_VERSION`] of the writer.
    pub layout_version: u32,
    /// `layout::FLAG_*` bits.
    pub status_flags: u32,
    /// Per-service counter, +1 per sample this publisher run sent.
    pub sequence: u64,
    /// Sequence number of the camera frame the sample was computed from.
    pub source_frame_id: u64,
    /// Capture stamp of that camera frame, ns.
    pub capture_ns: u64,
    /// Stamp taken just before sending, ns.
    pub publish_ns: u64,
    /// Id of the reference image used (0: the embedded default).
    pub reference_id: u64,
    /// FNV-1a 64 hash of the reference image's RGB8 bytes.
    pub reference_hash: u64,
}

impl FrameHeader {
    /// A header of the current layout version for camera frame `source_frame_id`.
    pub fn new(source_frame_id: u64, capture_ns: u64) -> Self {
        Self {
            layout_version: layout::LAYOUT_VERSION,
            source_frame_id,
            capture_ns,
            ..Self::default()
        }
    }

    /// Whether a flag bit (`layout::FLAG_*`) is set.
    pub fn has_flag(&self, flag: u32) -> bool {
        self.status_flags & flag != 0
    }
}

/// User header of the traversability image service. The payload holds `width * height` class
/// bytes (`layout::CLASS_*`) and then, when `prob_width > 0`, `prob_width * prob_height`
/// probability bytes (`p = value / 255`) starting at `prob_offset`.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("mosts/v3/TraversabilityImageHeader")]
pub struct TraversabilityImageHeader {
    /// Common header.
    pub header: FrameHeader,
    /// Class image width, pixels.
    pub width: u32,
    /// Class image height, pixels.
    pub height: u32,
    /// Probability map width, pixels (0: absent).
    pub prob_width: u32,
    /// Probability map height, pixels (0: absent).
    pub prob_height: u32,
    /// Byte offset of the probability map in the payload.
    pub prob_offset: u32,
    /// Probability at or above which a floor pixel counts as drivable.
    pub probability_threshold: f32,
}

/// User header of the bird's-eye grids (nav_msgs/OccupancyGrid semantics). The payload holds
/// `width * height` cells, row-major (row = y index, column = x index), values `layout::CELL_*`.
///
/// Grid frame: the levelled robot frame (x forward, y left, z up, origin on the floor below the
/// camera), rotated by `origin_yaw_rad` about z and shifted so that `(origin_x_m, origin_y_m)` is
/// the outer corner of cell (0, 0). Cell `(col, row)` covers
/// `[col, col+1) x [row, row+1)` times `resolution_m` in grid coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("mosts/v3/GridHeader")]
pub struct GridHeader {
    /// Common header.
    pub header: FrameHeader,
    /// Cells along x.
    pub width: u32,
    /// Cells along y.
    pub height: u32,
    /// Cell side, metres.
    pub resolution_m: f32,
    /// x of the corner of cell (0,0), levelled robot frame, metres.
    pub origin_x_m: f32,
    /// y of the corner of cell (0,0), levelled robot frame, metres.
    pub origin_y_m: f32,
    /// Rotation of the grid axes about z, radians.
    pub origin_yaw_rad: f32,
}

/// The floor plane in the camera optical frame (`normal . p + d_m = 0`, normal pointing from the
/// floor towards the camera) and the IMU attitude. Holds the last good plane when
/// `layout::FLAG_NO_PLANE` is set.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("mosts/v3/GroundPlane")]
pub struct GroundPlane {
    /// Common header.
    pub header: FrameHeader,
    /// Unit plane normal, camera optical frame.
    pub normal: [f32; 3],
    /// Plane offset, metres.
    pub d_m: f32,
    /// Camera pitch from the IMU, radians.
    pub pitch_rad: f32,
    /// Camera roll from the IMU, radians.
    pub roll_rad: f32,
    /// Camera height above the plane, metres.
    pub camera_height_m: f32,
    /// Points on the plane.
    pub inliers: u32,
    /// Points considered (after the voxel filter).
    pub points: u32,
    /// Zero.
    pub reserved: u32,
}

/// Number of pipeline stages in [`Status`] arrays.
pub const STAGES: usize = layout::STAGE_COUNT as usize;

/// Pipeline health. Arrays are indexed by `layout::STAGE_*`.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("mosts/v3/Status")]
pub struct Status {
    /// Common header (`status_flags`: the flags of the last frame).
    pub header: FrameHeader,
    /// Published frames per second over the last report interval.
    pub fps: f32,
    /// [`layout::STAGE_COUNT`].
    pub stage_count: u32,
    /// Median stage latency, milliseconds.
    pub latency_p50_ms: [f32; STAGES],
    /// 99th percentile stage latency, milliseconds.
    pub latency_p99_ms: [f32; STAGES],
    /// Frames read from the source since start.
    pub frames_in: u64,
    /// Frames published since start.
    pub frames_published: u64,
    /// Frames dropped in front of each stage since start.
    pub drops: [u64; STAGES],
    /// Input frames rejected since start (malformed camera input, wrong size): each raised
    /// `layout::FLAG_INPUT_INVALID`.
    pub frames_rejected: u64,
    /// Samples that could not be loaned or sent since start (logged, never fatal).
    pub publish_errors: u64,
    /// Frames whose network verdict the fail-safe replaced by the geometry-only map since start
    /// (`layout::FLAG_GEOMETRY_FALLBACK` with the network run; `[network.fail_safe]`).
    pub network_fallbacks: u64,
}

/// User header of a reference image sent by a planner; the payload is `width * height * 3` RGB8
/// bytes. `header.reference_id` is the sender's id, `header.reference_hash` the FNV-1a 64 of the
/// payload.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("mosts/v3/ReferenceHeader")]
pub struct ReferenceHeader {
    /// Common header.
    pub header: FrameHeader,
    /// Pixels.
    pub width: u32,
    /// Pixels.
    pub height: u32,
}

/// One IMU reading in the camera optical frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("mosts/v3/ImuSample")]
pub struct ShmImuSample {
    /// CLOCK_MONOTONIC, ns.
    pub stamp_ns: u64,
    /// Specific force, m/s^2 (points up at rest).
    pub accel_mps2: [f32; 3],
    /// Angular rate, rad/s.
    pub gyro_radps: [f32; 3],
}

/// Capacity of [`CameraFrameHeader::imu`].
pub const IMU_CAPACITY: usize = layout::MAX_IMU_SAMPLES as usize;

/// User header of a camera input frame. The payload holds the RGB8 color image at offset 0 and the
/// native-endian `u16` depth image at byte offset `depth_offset`.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("mosts/v3/CameraFrameHeader")]
pub struct CameraFrameHeader {
    /// Common header (`source_frame_id`: the driver's frame counter; `capture_ns`: its stamp).
    pub header: FrameHeader,
    /// Valid entries of `imu`.
    pub imu_count: u32,
    /// Pixels.
    pub color_width: u32,
    /// Pixels.
    pub color_height: u32,
    /// Pixels.
    pub depth_width: u32,
    /// Pixels.
    pub depth_height: u32,
    /// Metres per depth unit.
    pub depth_scale_m: f32,
    /// Byte offset of the depth image in the payload (even).
    pub depth_offset: u32,
    /// fx, fy, cx, cy of the depth image, pixels.
    pub depth_intrinsics: [f32; 4],
    /// fx, fy, cx, cy of the color image, pixels.
    pub color_intrinsics: [f32; 4],
    /// Row-major `color_from_depth` rotation (identity when registered).
    pub color_from_depth_rotation: [f32; 9],
    /// `color_from_depth` translation, metres.
    pub color_from_depth_translation_m: [f32; 3],
    /// Zero.
    pub reserved: u32,
    /// IMU samples since the previous frame, oldest first.
    pub imu: [ShmImuSample; IMU_CAPACITY],
}

impl Default for CameraFrameHeader {
    fn default() -> Self {
        Self {
            header: FrameHeader::default(),
            imu_count: 0,
            color_width: 0,
            color_height: 0,
            depth_width: 0,
            depth_height: 0,
            depth_scale_m: 0.0,
            depth_offset: 0,
            depth_intrinsics: [0.0; 4],
            color_intrinsics: [0.0; 4],
            color_from_depth_rotation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            color_from_depth_translation_m: [0.0; 3],
            reserved: 0,
            imu: [ShmImuSample::default(); IMU_CAPACITY],
        }
    }
}

/// Access to the [`FrameHeader`] every payload starts with.
pub trait WithFrameHeader {
    /// The common header.
    fn frame_header(&self) -> &FrameHeader;
    /// The common header, writable.
    fn frame_header_mut(&mut self) -> &mut FrameHeader;
}

macro_rules! with_frame_header {
    ($($t:ty),*) => {$(
        impl WithFrameHeader for $t {
            fn frame_header(&self) -> &FrameHeader {
                &self.header
            }
            fn frame_header_mut(&mut self) -> &mut FrameHeader {
                &mut self.header
            }
        }
    )*};
}

with_frame_header!(
    TraversabilityImageHeader,
    GridHeader,
    GroundPlane,
    Status,
    ReferenceHeader,
    CameraFrameHeader
);

/// View payload bytes as native-endian `u16` samples (the camera depth plane), without copying.
/// `None` when `bytes` is not 2-byte aligned or has odd length.
pub fn bytes_as_u16(bytes: &[u8]) -> Option<&[u16]> {
    // SAFETY: every bit pattern is a valid `u16`; `align_to` splits off any unaligned head and
    // tail, and we only accept the case where both are empty.
    let (head, mid, tail) = unsafe { bytes.align_to::<u16>() };
    (head.is_empty() && tail.is_empty()).then_some(mid)
}

/// Mutable variant of [`bytes_as_u16`].
pub fn bytes_as_u16_mut(bytes: &mut [u8]) -> Option<&mut [u16]> {
    // SAFETY: as in `bytes_as_u16`; the returned slice borrows `bytes` exclusively.
    let (head, mid, tail) = unsafe { bytes.align_to_mut::<u16>() };
    (head.is_empty() && tail.is_empty()).then_some(mid)
}

/// FNV-1a 64-bit hash, used for `reference_hash`.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Rust's view of a struct's layout: `(struct, [(field, offset, size)], size, align)`.
pub type RustLayout = (
    &'static str,
    Vec<(&'static str, usize, usize)>,
    usize,
    usize,
);

macro_rules! rust_layout {
    ($t:ident { $($field:ident),* $(,)? }) => {{
        // Exhaustiveness: destructuring without `..` fails to compile when a field is missing here.
        #[allow(dead_code)]
        fn exhaustive(v: $t) { let $t { $($field: _),* } = v; }
        fn size_of_field<T>(_: *const T) -> usize { core::mem::size_of::<T>() }
        let probe = core::mem::MaybeUninit::<$t>::uninit();
        let p = probe.as_ptr();
        (
            stringify!($t),
            vec![$((
                stringify!($field),
                core::mem::offset_of!($t, $field),
                // SAFETY: `addr_of!` on a field of a live (if uninitialised) allocation only
                // computes an address; nothing is read.
                size_of_field(unsafe { core::ptr::addr_of!((*p).$field) }),
            )),*],
            core::mem::size_of::<$t>(),
            core::mem::align_of::<$t>(),
        )
    }};
}

/// The real Rust layout of every payload struct, in the order of [`layout::STRUCTS`]. Used by the
/// unit tests below and by `tests/c_header.rs` to compare with what gcc computes.
pub fn rust_layouts() -> Vec<RustLayout> {
    vec![
        rust_layout!(FrameHeader {
            layout_version,
            status_flags,
            sequence,
            source_frame_id,
            capture_ns,
            publish_ns,
            reference_id,
            reference_hash
        }),
        rust_layout!(TraversabilityImageHeader {
            header,
            width,
            height,
            prob_width,
            prob_height,
            prob_offset,
            probability_threshold
        }),
        rust_layout!(GridHeader {
            header,
            width,
            height,
            resolution_m,
            origin_x_m,
            origin_y_m,
            origin_yaw_rad
        }),
        rust_layout!(GroundPlane {
            header,
            normal,
            d_m,
            pitch_rad,
            roll_rad,
            camera_height_m,
            inliers,
            points,
            reserved
        }),
        rust_layout!(Status {
            header,
            fps,
            stage_count,
            latency_p50_ms,
            latency_p99_ms,
            frames_in,
            frames_published,
            drops,
            frames_rejected,
            publish_errors,
            network_fallbacks
        }),
        rust_layout!(ReferenceHeader {
            header,
            width,
            height
        }),
        rust_layout!(ShmImuSample {
            stamp_ns,
            accel_mps2,
            gyro_radps
        }),
        rust_layout!(CameraFrameHeader {
            header,
            imu_count,
            color_width,
            color_height,
            depth_width,
            depth_height,
            depth_scale_m,
            depth_offset,
            depth_intrinsics,
            color_intrinsics,
            color_from_depth_rotation,
            color_from_depth_translation_m,
            reserved,
            imu
        }),
    ]
}

/// The iceoryx2 type names of the structs, in the order of [`layout::STRUCTS`].
pub fn rust_type_names() -> Vec<(&'static str, &'static str)> {
    // SAFETY: `type_name` is unsafe only because implementors promise layout equality across
    // languages; calling it just returns the string.
    unsafe {
        vec![
            ("FrameHeader", <FrameHeader as ZeroCopySend>::type_name()),
            (
                "TraversabilityImageHeader",
                <TraversabilityImageHeader as ZeroCopySend>::type_name(),
            ),
            ("GridHeader", <GridHeader as ZeroCopySend>::type_name()),
            ("GroundPlane", <GroundPlane as ZeroCopySend>::type_name()),
            ("Status", <Status as ZeroCopySend>::type_name()),
            (
                "ReferenceHeader",
                <ReferenceHeader as ZeroCopySend>::type_name(),
            ),
            ("ShmImuSample", <ShmImuSample as ZeroCopySend>::type_name()),
            (
                "CameraFrameHeader",
                <CameraFrameHeader as ZeroCopySend>::type_name(),
            ),
            ("u8", <u8 as ZeroCopySend>::type_name()),
            ("i8", <i8 as ZeroCopySend>::type_name()),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_matches_rust_structs_exactly() {
        let rust = rust_layouts();
        assert_eq!(
            rust.len(),
            layout::STRUCTS.len(),
            "every table struct is checked"
        );
        for ((name, fields, size, align), desc) in rust.iter().zip(layout::STRUCTS) {
            assert_eq!(*name, desc.name, "order of STRUCTS");
            let c = crate::publish::cgen::struct_layout(desc);
            assert_eq!(c.padding, 0, "{name} has implicit padding");
            assert_eq!(&c.fields, fields, "{name} fields (name, offset, size)");
            assert_eq!((c.size, c.align), (*size, *align), "{name} size/align");
        }
    }

    #[test]
    fn type_names_match_table() {
        let names = rust_type_names();
        for desc in layout::STRUCTS {
            let got = names.iter().find(|(n, _)| *n == desc.name).map(|(_, t)| *t);
            assert_eq!(got, Some(desc.type_name), "{}", desc.name);
        }
        assert!(names.contains(&("u8", layout::TYPE_ELEMENT_U8)));
        assert!(names.contains(&("i8", layout::TYPE_ELEMENT_I8)));
    }

    #[test]
    fn header_renders_every_struct_and_constant() {
        let h = crate::publish::cgen::c_header();
        for s in layout::STRUCTS {
            assert!(h.contains(&format!(
                "}} {};",
                crate::publish::cgen::c_struct_name(s.name)
            )));
        }
        assert!(h.contains("#define MOSTS_CELL_UNKNOWN (-1)"));
        assert!(h.contains("#define MOSTS_LAYOUT_VERSION 3u"));
    }

    #[test]
    fn u16_view_needs_alignment() {
        let words = [0x0102u16, 0x0304, 0x0506];
        // SAFETY: viewing initialised u16s as bytes is always valid.
        let bytes =
            unsafe { core::slice::from_raw_parts(words.as_ptr().cast::<u8>(), words.len() * 2) };
        assert_eq!(bytes_as_u16(bytes), Some(&words[..]));
        assert_eq!(bytes_as_u16(&bytes[1..5]), None);
        assert_eq!(bytes_as_u16(&bytes[..3]), None);
    }

    #[test]
    fn fnv_known_values() {
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
    }
}
