//! Hand-written bindings of the few OpenNI 2.2 C API calls the driver uses (`OniCAPI.h`,
//! `OniCTypes.h`, `OniCEnums.h`, `OniCProperties.h` of Debian's `libopenni2-dev` 2.2.0.33,
//! checked against those headers; sizes and offsets are pinned by the tests below).
//! Nothing here is safe to call by itself; `super` wraps it.
#![allow(non_camel_case_types, non_snake_case)]

use std::ffi::{c_char, c_int, c_void};

/// `OniStatus` (a C enum).
pub type OniStatus = c_int;
pub const ONI_STATUS_OK: OniStatus = 0;
pub const ONI_STATUS_TIME_OUT: OniStatus = 102;

/// `OniSensorType`.
pub type OniSensorType = c_int;
pub const ONI_SENSOR_COLOR: OniSensorType = 2;
pub const ONI_SENSOR_DEPTH: OniSensorType = 3;

/// `OniPixelFormat` (values in `convert::oni_format`).
pub type OniPixelFormat = c_int;

/// `OniBool`.
pub type OniBool = c_int;

/// `ONI_API_VERSION` of OpenNI 2.2: `ONI_CREATE_API_VERSION(2, 2)` = 2 * 1000 + 2.
pub const ONI_API_VERSION: c_int = 2002;
/// `ONI_MAX_STR`.
pub const ONI_MAX_STR: usize = 256;

/// `ONI_DEVICE_PROPERTY_IMAGE_REGISTRATION` (value: `OniImageRegistrationMode`).
pub const ONI_DEVICE_PROPERTY_IMAGE_REGISTRATION: c_int = 5;
/// `ONI_IMAGE_REGISTRATION_DEPTH_TO_COLOR`.
pub const ONI_IMAGE_REGISTRATION_DEPTH_TO_COLOR: c_int = 1;
/// `ONI_STREAM_PROPERTY_HORIZONTAL_FOV` (float, radians).
pub const ONI_STREAM_PROPERTY_HORIZONTAL_FOV: c_int = 1;
/// `ONI_STREAM_PROPERTY_VERTICAL_FOV` (float, radians).
pub const ONI_STREAM_PROPERTY_VERTICAL_FOV: c_int = 2;
/// `ONI_STREAM_PROPERTY_VIDEO_MODE` (`OniVideoMode`).
pub const ONI_STREAM_PROPERTY_VIDEO_MODE: c_int = 3;
/// `ONI_STREAM_PROPERTY_MIRRORING` (`OniBool`).
pub const ONI_STREAM_PROPERTY_MIRRORING: c_int = 7;

/// `OniVideoMode`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OniVideoMode {
    pub pixelFormat: OniPixelFormat,
    pub resolutionX: c_int,
    pub resolutionY: c_int,
    pub fps: c_int,
}

/// `OniSensorInfo`.
#[repr(C)]
pub struct OniSensorInfo {
    pub sensorType: OniSensorType,
    pub numSupportedVideoModes: c_int,
    pub pSupportedVideoModes: *mut OniVideoMode,
}

/// `OniDeviceInfo`.
#[repr(C)]
pub struct OniDeviceInfo {
    pub uri: [c_char; ONI_MAX_STR],
    pub vendor: [c_char; ONI_MAX_STR],
    pub name: [c_char; ONI_MAX_STR],
    pub usbVendorId: u16,
    pub usbProductId: u16,
}

/// `OniFrame`.
#[repr(C)]
pub struct OniFrame {
    pub dataSize: c_int,
    pub data: *mut c_void,
    pub sensorType: OniSensorType,
    pub timestamp: u64,
    pub frameIndex: c_int,
    pub width: c_int,
    pub height: c_int,
    pub videoMode: OniVideoMode,
    pub croppingEnabled: OniBool,
    pub cropOriginX: c_int,
    pub cropOriginY: c_int,
    pub stride: c_int,
}

/// `struct _OniDevice` (opaque).
#[repr(C)]
pub struct _OniDevice {
    _private: [u8; 0],
}
/// `struct _OniStream` (opaque).
#[repr(C)]
pub struct _OniStream {
    _private: [u8; 0],
}
pub type OniDeviceHandle = *mut _OniDevice;
pub type OniStreamHandle = *mut _OniStream;

#[link(name = "OpenNI2")]
extern "C" {
    pub fn oniInitialize(apiVersion: c_int) -> OniStatus;
    pub fn oniShutdown();
    pub fn oniGetDeviceList(
        pDevices: *mut *mut OniDeviceInfo,
        pNumDevices: *mut c_int,
    ) -> OniStatus;
    pub fn oniReleaseDeviceList(pDevices: *mut OniDeviceInfo) -> OniStatus;
    pub fn oniGetExtendedError() -> *const c_char;
    pub fn oniWaitForAnyStream(
        pStreams: *mut OniStreamHandle,
        numStreams: c_int,
        pStreamIndex: *mut c_int,
        timeout: c_int,
    ) -> OniStatus;

    pub fn oniDeviceOpen(uri: *const c_char, pDevice: *mut OniDeviceHandle) -> OniStatus;
    pub fn oniDeviceClose(device: OniDeviceHandle) -> OniStatus;
    pub fn oniDeviceGetSensorInfo(
        device: OniDeviceHandle,
        sensorType: OniSensorType,
    ) -> *const OniSensorInfo;
    pub fn oniDeviceCreateStream(
        device: OniDeviceHandle,
        sensorType: OniSensorType,
        pStream: *mut OniStreamHandle,
    ) -> OniStatus;
    pub fn oniDeviceEnableDepthColorSync(device: OniDeviceHandle) -> OniStatus;
    pub fn oniDeviceSetProperty(
        device: OniDeviceHandle,
        propertyId: c_int,
        data: *const c_void,
        dataSize: c_int,
    ) -> OniStatus;
    pub fn oniDeviceIsImageRegistrationModeSupported(
        device: OniDeviceHandle,
        mode: c_int,
    ) -> OniBool;

    pub fn oniStreamDestroy(stream: OniStreamHandle);
    pub fn oniStreamStart(stream: OniStreamHandle) -> OniStatus;
    pub fn oniStreamStop(stream: OniStreamHandle);
    pub fn oniStreamReadFrame(stream: OniStreamHandle, pFrame: *mut *mut OniFrame) -> OniStatus;
    pub fn oniStreamSetProperty(
        stream: OniStreamHandle,
        propertyId: c_int,
        data: *const c_void,
        dataSize: c_int,
    ) -> OniStatus;
    pub fn oniStreamGetProperty(
        stream: OniStreamHandle,
        propertyId: c_int,
        data: *mut c_void,
        pDataSize: *mut c_int,
    ) -> OniStatus;

    pub fn oniFrameRelease(pFrame: *mut OniFrame);
}

#[cfg(test)]
mod tests {
    use std::mem::{offset_of, size_of};

    use super::*;

    /// Layouts as gcc lays out the C structs of `OniCTypes.h` on x86_64 / aarch64 Linux
    /// (checked with `sizeof` / `offsetof` in a C++ program against the installed headers).
    #[test]
    fn struct_layouts_match_the_c_headers() {
        assert_eq!(size_of::<OniVideoMode>(), 16);
        assert_eq!(size_of::<OniSensorInfo>(), 16);
        assert_eq!(size_of::<OniDeviceInfo>(), 772);
        assert_eq!(offset_of!(OniDeviceInfo, usbProductId), 770);
        assert_eq!(size_of::<OniFrame>(), 80);
        assert_eq!(offset_of!(OniFrame, data), 8);
        assert_eq!(offset_of!(OniFrame, timestamp), 24);
        assert_eq!(offset_of!(OniFrame, videoMode), 44);
        assert_eq!(offset_of!(OniFrame, stride), 72);
    }
}
