//! Hand-written bindings of the few librealsense2 C API calls the driver uses. Signatures and
//! enum values as in librealsense's `include/librealsense2/h/rs_types.h`, `rs_context.h`,
//! `rs_device.h`, `rs_sensor.h`, `rs_frame.h`, `rs_processing.h`, `rs_pipeline.h` and
//! `rs_config.h` (2.5x; read from the upstream headers, not compiled against them here: the
//! library is not packaged for Debian). Every call takes a trailing `rs2_error**`.
//! Nothing here is safe to call by itself; `super` wraps it.
#![allow(non_camel_case_types)]

use std::ffi::{c_char, c_float, c_int, c_uint, c_void};

macro_rules! opaque {
    ($($name:ident),*) => {$(
        #[repr(C)]
        pub struct $name {
            _private: [u8; 0],
        }
    )*};
}
opaque!(
    rs2_error,
    rs2_context,
    rs2_device,
    rs2_sensor,
    rs2_sensor_list,
    rs2_pipeline,
    rs2_pipeline_profile,
    rs2_config,
    rs2_frame,
    rs2_frame_queue,
    rs2_processing_block,
    rs2_stream_profile,
    rs2_stream_profile_list
);

/// C enums passed by value: `int` on every platform librealsense supports.
pub type rs2_stream = c_int;
pub type rs2_format = c_int;
pub type rs2_extension = c_int;
pub type rs2_camera_info = c_int;
pub type rs2_timestamp_domain = c_int;
pub type rs2_distortion = c_int;
/// `rs2_time_t`: milliseconds.
pub type rs2_time_t = f64;
/// `rs2_frame_callback_ptr`.
pub type rs2_frame_callback_ptr = Option<unsafe extern "C" fn(*mut rs2_frame, *mut c_void)>;

/// The API version passed to `rs2_create_context` (`RS2_API_VERSION` = major * 10000 + minor *
/// 100 + patch): 2.50.0, the oldest release these declarations are meant for. librealsense
/// refuses a context when the caller's version is newer than the library's, so any installed
/// 2.50 or later accepts it.
pub const RS2_API_VERSION: c_int = 2 * 10000 + 50 * 100;

// rs2_stream
pub const RS2_STREAM_DEPTH: rs2_stream = 1;
pub const RS2_STREAM_COLOR: rs2_stream = 2;
pub const RS2_STREAM_GYRO: rs2_stream = 5;
pub const RS2_STREAM_ACCEL: rs2_stream = 6;
// rs2_extension
pub const RS2_EXTENSION_DEPTH_SENSOR: rs2_extension = 7;
pub const RS2_EXTENSION_COMPOSITE_FRAME: rs2_extension = 10;
// rs2_camera_info
pub const RS2_CAMERA_INFO_NAME: rs2_camera_info = 0;
pub const RS2_CAMERA_INFO_SERIAL_NUMBER: rs2_camera_info = 1;
pub const RS2_CAMERA_INFO_FIRMWARE_VERSION: rs2_camera_info = 2;

/// `rs2_intrinsics`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct rs2_intrinsics {
    pub width: c_int,
    pub height: c_int,
    pub ppx: c_float,
    pub ppy: c_float,
    pub fx: c_float,
    pub fy: c_float,
    pub model: rs2_distortion,
    pub coeffs: [c_float; 5],
}

/// `rs2_extrinsics`: column-major rotation, translation in metres.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct rs2_extrinsics {
    pub rotation: [c_float; 9],
    pub translation: [c_float; 3],
}

#[link(name = "realsense2")]
extern "C" {
    // rs_types.h
    pub fn rs2_get_error_message(error: *const rs2_error) -> *const c_char;
    pub fn rs2_get_failed_function(error: *const rs2_error) -> *const c_char;
    pub fn rs2_get_failed_args(error: *const rs2_error) -> *const c_char;
    pub fn rs2_free_error(error: *mut rs2_error);

    // rs_context.h
    pub fn rs2_create_context(api_version: c_int, error: *mut *mut rs2_error) -> *mut rs2_context;
    pub fn rs2_delete_context(context: *mut rs2_context);

    // rs_device.h
    pub fn rs2_delete_device(device: *mut rs2_device);
    pub fn rs2_get_device_info(
        device: *const rs2_device,
        info: rs2_camera_info,
        error: *mut *mut rs2_error,
    ) -> *const c_char;
    pub fn rs2_query_sensors(
        device: *const rs2_device,
        error: *mut *mut rs2_error,
    ) -> *mut rs2_sensor_list;

    // rs_sensor.h
    pub fn rs2_delete_sensor_list(info_list: *mut rs2_sensor_list);
    pub fn rs2_get_sensors_count(
        info_list: *const rs2_sensor_list,
        error: *mut *mut rs2_error,
    ) -> c_int;
    pub fn rs2_create_sensor(
        list: *const rs2_sensor_list,
        index: c_int,
        error: *mut *mut rs2_error,
    ) -> *mut rs2_sensor;
    pub fn rs2_delete_sensor(sensor: *mut rs2_sensor);
    pub fn rs2_is_sensor_extendable_to(
        sensor: *const rs2_sensor,
        extension: rs2_extension,
        error: *mut *mut rs2_error,
    ) -> c_int;
    pub fn rs2_get_depth_scale(sensor: *mut rs2_sensor, error: *mut *mut rs2_error) -> c_float;
    pub fn rs2_get_stream_profile(
        list: *const rs2_stream_profile_list,
        index: c_int,
        error: *mut *mut rs2_error,
    ) -> *const rs2_stream_profile;
    pub fn rs2_get_stream_profile_data(
        mode: *const rs2_stream_profile,
        stream: *mut rs2_stream,
        format: *mut rs2_format,
        index: *mut c_int,
        unique_id: *mut c_int,
        framerate: *mut c_int,
        error: *mut *mut rs2_error,
    );
    pub fn rs2_get_stream_profiles_count(
        list: *const rs2_stream_profile_list,
        error: *mut *mut rs2_error,
    ) -> c_int;
    pub fn rs2_delete_stream_profiles_list(list: *mut rs2_stream_profile_list);
    pub fn rs2_get_extrinsics(
        from: *const rs2_stream_profile,
        to: *const rs2_stream_profile,
        extrin: *mut rs2_extrinsics,
        error: *mut *mut rs2_error,
    );
    pub fn rs2_get_video_stream_intrinsics(
        mode: *const rs2_stream_profile,
        intrinsics: *mut rs2_intrinsics,
        error: *mut *mut rs2_error,
    );

    // rs_frame.h
    pub fn rs2_get_frame_timestamp_domain(
        frameset: *const rs2_frame,
        error: *mut *mut rs2_error,
    ) -> rs2_timestamp_domain;
    pub fn rs2_get_frame_timestamp(
        frame: *const rs2_frame,
        error: *mut *mut rs2_error,
    ) -> rs2_time_t;
    pub fn rs2_get_frame_data(frame: *const rs2_frame, error: *mut *mut rs2_error)
        -> *const c_void;
    pub fn rs2_get_frame_data_size(frame: *const rs2_frame, error: *mut *mut rs2_error) -> c_int;
    pub fn rs2_get_frame_width(frame: *const rs2_frame, error: *mut *mut rs2_error) -> c_int;
    pub fn rs2_get_frame_height(frame: *const rs2_frame, error: *mut *mut rs2_error) -> c_int;
    pub fn rs2_get_frame_stride_in_bytes(
        frame: *const rs2_frame,
        error: *mut *mut rs2_error,
    ) -> c_int;
    pub fn rs2_release_frame(frame: *mut rs2_frame);
    pub fn rs2_get_frame_stream_profile(
        frame: *const rs2_frame,
        error: *mut *mut rs2_error,
    ) -> *const rs2_stream_profile;
    pub fn rs2_is_frame_extendable_to(
        frame: *const rs2_frame,
        extension_type: rs2_extension,
        error: *mut *mut rs2_error,
    ) -> c_int;
    pub fn rs2_extract_frame(
        composite: *mut rs2_frame,
        index: c_int,
        error: *mut *mut rs2_error,
    ) -> *mut rs2_frame;
    pub fn rs2_embedded_frames_count(
        composite: *mut rs2_frame,
        error: *mut *mut rs2_error,
    ) -> c_int;

    // rs_processing.h
    pub fn rs2_create_align(
        align_to: rs2_stream,
        error: *mut *mut rs2_error,
    ) -> *mut rs2_processing_block;
    pub fn rs2_start_processing_queue(
        block: *mut rs2_processing_block,
        queue: *mut rs2_frame_queue,
        error: *mut *mut rs2_error,
    );
    pub fn rs2_process_frame(
        block: *mut rs2_processing_block,
        frame: *mut rs2_frame,
        error: *mut *mut rs2_error,
    );
    pub fn rs2_delete_processing_block(block: *mut rs2_processing_block);
    pub fn rs2_create_frame_queue(
        capacity: c_int,
        error: *mut *mut rs2_error,
    ) -> *mut rs2_frame_queue;
    pub fn rs2_delete_frame_queue(queue: *mut rs2_frame_queue);
    pub fn rs2_try_wait_for_frame(
        queue: *mut rs2_frame_queue,
        timeout_ms: c_uint,
        output_frame: *mut *mut rs2_frame,
        error: *mut *mut rs2_error,
    ) -> c_int;
    /// Has the shape of `rs2_frame_callback_ptr`: the pipeline hands each frame to the queue
    /// passed as `user` (ownership moves into the queue).
    pub fn rs2_enqueue_frame(frame: *mut rs2_frame, queue: *mut c_void);

    // rs_pipeline.h
    pub fn rs2_create_pipeline(
        ctx: *mut rs2_context,
        error: *mut *mut rs2_error,
    ) -> *mut rs2_pipeline;
    pub fn rs2_pipeline_stop(pipe: *mut rs2_pipeline, error: *mut *mut rs2_error);
    pub fn rs2_delete_pipeline(pipe: *mut rs2_pipeline);
    pub fn rs2_pipeline_start_with_config_and_callback(
        pipe: *mut rs2_pipeline,
        config: *mut rs2_config,
        on_frame: rs2_frame_callback_ptr,
        user: *mut c_void,
        error: *mut *mut rs2_error,
    ) -> *mut rs2_pipeline_profile;
    pub fn rs2_pipeline_profile_get_device(
        profile: *mut rs2_pipeline_profile,
        error: *mut *mut rs2_error,
    ) -> *mut rs2_device;
    pub fn rs2_pipeline_profile_get_streams(
        profile: *mut rs2_pipeline_profile,
        error: *mut *mut rs2_error,
    ) -> *mut rs2_stream_profile_list;
    pub fn rs2_delete_pipeline_profile(profile: *mut rs2_pipeline_profile);

    // rs_config.h
    pub fn rs2_create_config(error: *mut *mut rs2_error) -> *mut rs2_config;
    pub fn rs2_delete_config(config: *mut rs2_config);
    pub fn rs2_config_enable_stream(
        config: *mut rs2_config,
        stream: rs2_stream,
        index: c_int,
        width: c_int,
        height: c_int,
        format: rs2_format,
        framerate: c_int,
        error: *mut *mut rs2_error,
    );
    pub fn rs2_config_enable_device(
        config: *mut rs2_config,
        serial: *const c_char,
        error: *mut *mut rs2_error,
    );
}

#[cfg(test)]
mod tests {
    use std::mem::size_of;

    use super::*;

    #[test]
    fn struct_sizes_match_the_c_headers() {
        // int, int, 4 floats, an enum, 5 floats; 9 + 3 floats.
        assert_eq!(size_of::<rs2_intrinsics>(), 48);
        assert_eq!(size_of::<rs2_extrinsics>(), 48);
    }
}
