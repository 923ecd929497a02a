//! Frame conversion from camera SDK buffers into [`Frame`] parts: pure functions, compiled
//! without any SDK, tested against recorded frames.
//!
//! Inputs: a [`RawPlane`] (the SDK's pointer, size, width, height and row stride in bytes, seen as
//! a byte slice) and its pixel format. Outputs: our RGB8 colour ([`RgbImage`]) and u16 depth with a
//! metres-per-unit scale ([`DepthImage`]), written into caller-owned buffers (resized in place,
//! so a steady stream of equal frames allocates nothing), and pinhole [`Intrinsics`].
//!
//! Depth values are copied unchanged and the unit goes into `DepthImage::scale_m`: OpenNI's
//! `DEPTH_1_MM` is 0.001 m per unit, `DEPTH_100_UM` 0.0001 m, RealSense `Z16` whatever
//! `rs2_get_depth_scale` says (0.001 by default on a D455). 0 stays "no measurement" in all of
//! them. Multi-byte samples are native-endian, as both SDKs hand them out.
//!
//! Pixel-format codes are those of OpenNI 2.2's `OniCEnums.h` (`OniPixelFormat`) and
//! librealsense2's `rs_sensor.h` (`rs2_format`); the `from_*` functions map them, so the bindings
//! only pass integers through.

use thiserror::Error;

use crate::ingest::{DepthImage, Intrinsics, RgbImage};

/// A conversion that cannot be done: the values say what was handed over.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ConvertError {
    /// Width or height is zero (or negative in the SDK's `int`).
    #[error("{what}: empty image {width}x{height}")]
    Empty {
        /// Which plane.
        what: &'static str,
        /// Width, pixels, as the SDK gave it.
        width: i64,
        /// Height, pixels, as the SDK gave it.
        height: i64,
    },
    /// A row stride shorter than one row of pixels.
    #[error(
        "{what}: stride {stride} bytes is shorter than a row of {row_bytes} bytes ({width} px)"
    )]
    StrideTooSmall {
        /// Which plane.
        what: &'static str,
        /// Stride the SDK reported, bytes.
        stride: usize,
        /// Bytes one row needs.
        row_bytes: usize,
        /// Width, pixels.
        width: u32,
    },
    /// The buffer ends before the last row does.
    #[error("{what}: buffer of {got} bytes, {width}x{height} with stride {stride} needs {needed}")]
    BufferTooShort {
        /// Which plane.
        what: &'static str,
        /// Bytes needed.
        needed: usize,
        /// Bytes handed over.
        got: usize,
        /// Width, pixels.
        width: u32,
        /// Height, pixels.
        height: u32,
        /// Stride, bytes.
        stride: usize,
    },
    /// A pixel format this bridge does not convert.
    #[error("{what}: unsupported pixel format {format}")]
    UnsupportedFormat {
        /// Which plane or SDK.
        what: &'static str,
        /// The format (SDK name and code).
        format: String,
    },
    /// Intrinsics or field of view that describe no camera.
    #[error("intrinsics: {0}")]
    Intrinsics(String),
    /// A depth scale that is not a positive finite number.
    #[error("depth scale {0} m/unit must be positive and finite")]
    DepthScale(f32),
}

/// One image plane as an SDK hands it out: bytes, size and row stride.
#[derive(Debug, Clone, Copy)]
pub struct RawPlane<'a> {
    /// The bytes, from the first pixel of the first row to at least the end of the last row.
    pub data: &'a [u8],
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Bytes from the start of one row to the start of the next (>= one row of pixels).
    pub stride_bytes: usize,
}

impl<'a> RawPlane<'a> {
    /// A plane from an SDK's signed sizes (`int` in both C APIs); negative or zero sizes are an
    /// error naming `what`.
    pub fn from_sdk(
        what: &'static str,
        data: &'a [u8],
        width: i64,
        height: i64,
        stride_bytes: i64,
    ) -> Result<Self, ConvertError> {
        if width <= 0 || height <= 0 || width > u32::MAX as i64 || height > u32::MAX as i64 {
            return Err(ConvertError::Empty {
                what,
                width,
                height,
            });
        }
        Ok(Self {
            data,
            width: width as u32,
            height: height as u32,
            stride_bytes: stride_bytes.max(0) as usize,
        })
    }

    /// Check that the plane holds `height` rows of `row_bytes` each at its stride; returns the
    /// rows (each exactly `row_bytes` long).
    fn rows(
        &self,
        what: &'static str,
        row_bytes: usize,
    ) -> Result<impl Iterator<Item = &'a [u8]> + 'a, ConvertError> {
        let (w, h) = (self.width, self.height);
        if w == 0 || h == 0 {
            return Err(ConvertError::Empty {
                what,
                width: w as i64,
                height: h as i64,
            });
        }
        if self.stride_bytes < row_bytes {
            return Err(ConvertError::StrideTooSmall {
                what,
                stride: self.stride_bytes,
                row_bytes,
                width: w,
            });
        }
        // The last row needs only its pixels, not a full stride (SDKs may omit the padding).
        let needed = (h as usize - 1) * self.stride_bytes + row_bytes;
        if self.data.len() < needed {
            return Err(ConvertError::BufferTooShort {
                what,
                needed,
                got: self.data.len(),
                width: w,
                height: h,
                stride: self.stride_bytes,
            });
        }
        let (data, stride) = (self.data, self.stride_bytes);
        Ok((0..h as usize).map(move |y| &data[y * stride..y * stride + row_bytes]))
    }
}

/// Colour layouts the bridge converts to RGB8.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColorFormat {
    /// R, G, B bytes (OpenNI `RGB888`, RealSense `RGB8`).
    Rgb8,
    /// B, G, R bytes (RealSense `BGR8`).
    Bgr8,
    /// R, G, B, A bytes (RealSense `RGBA8`).
    Rgba8,
    /// B, G, R, A bytes (RealSense `BGRA8`).
    Bgra8,
    /// Y0 U Y1 V per two pixels (OpenNI `YUYV`, RealSense `YUYV`).
    Yuyv,
    /// U Y0 V Y1 per two pixels (OpenNI `YUV422`, whose `OniYUV422DoublePixel` is u, y1, v, y2;
    /// RealSense `UYVY`).
    Uyvy,
}

/// OpenNI 2.2 `OniPixelFormat` codes (`OniCEnums.h`).
pub mod oni_format {
    /// `ONI_PIXEL_FORMAT_DEPTH_1_MM`.
    pub const DEPTH_1_MM: i32 = 100;
    /// `ONI_PIXEL_FORMAT_DEPTH_100_UM`.
    pub const DEPTH_100_UM: i32 = 101;
    /// `ONI_PIXEL_FORMAT_SHIFT_9_2` (raw disparity shifts; not converted).
    pub const SHIFT_9_2: i32 = 102;
    /// `ONI_PIXEL_FORMAT_SHIFT_9_3` (raw disparity shifts; not converted).
    pub const SHIFT_9_3: i32 = 103;
    /// `ONI_PIXEL_FORMAT_RGB888`.
    pub const RGB888: i32 = 200;
    /// `ONI_PIXEL_FORMAT_YUV422` (UYVY byte order).
    pub const YUV422: i32 = 201;
    /// `ONI_PIXEL_FORMAT_GRAY8`.
    pub const GRAY8: i32 = 202;
    /// `ONI_PIXEL_FORMAT_GRAY16`.
    pub const GRAY16: i32 = 203;
    /// `ONI_PIXEL_FORMAT_JPEG`.
    pub const JPEG: i32 = 204;
    /// `ONI_PIXEL_FORMAT_YUYV`.
    pub const YUYV: i32 = 205;
}

/// librealsense2 `rs2_format` codes (`rs_sensor.h`; the enum counts from 0 and only grows at
/// its end, so these values hold for every 2.x release).
pub mod rs2_format {
    /// `RS2_FORMAT_ANY`.
    pub const ANY: i32 = 0;
    /// `RS2_FORMAT_Z16`: 16-bit depth, metres = value x depth scale.
    pub const Z16: i32 = 1;
    /// `RS2_FORMAT_YUYV`.
    pub const YUYV: i32 = 4;
    /// `RS2_FORMAT_RGB8`.
    pub const RGB8: i32 = 5;
    /// `RS2_FORMAT_BGR8`.
    pub const BGR8: i32 = 6;
    /// `RS2_FORMAT_RGBA8`.
    pub const RGBA8: i32 = 7;
    /// `RS2_FORMAT_BGRA8`.
    pub const BGRA8: i32 = 8;
    /// `RS2_FORMAT_UYVY`.
    pub const UYVY: i32 = 14;
    /// `RS2_FORMAT_MOTION_XYZ32F`: three `f32` (x, y, z).
    pub const MOTION_XYZ32F: i32 = 16;
}

impl ColorFormat {
    /// The colour format of an OpenNI pixel format code.
    pub fn from_openni(code: i32) -> Result<Self, ConvertError> {
        match code {
            oni_format::RGB888 => Ok(Self::Rgb8),
            oni_format::YUV422 => Ok(Self::Uyvy),
            oni_format::YUYV => Ok(Self::Yuyv),
            other => Err(ConvertError::UnsupportedFormat {
                what: "OpenNI colour",
                format: format!("OniPixelFormat {other}"),
            }),
        }
    }

    /// The colour format of a librealsense `rs2_format` code.
    pub fn from_realsense(code: i32) -> Result<Self, ConvertError> {
        match code {
            rs2_format::RGB8 => Ok(Self::Rgb8),
            rs2_format::BGR8 => Ok(Self::Bgr8),
            rs2_format::RGBA8 => Ok(Self::Rgba8),
            rs2_format::BGRA8 => Ok(Self::Bgra8),
            rs2_format::YUYV => Ok(Self::Yuyv),
            rs2_format::UYVY => Ok(Self::Uyvy),
            other => Err(ConvertError::UnsupportedFormat {
                what: "RealSense colour",
                format: format!("rs2_format {other}"),
            }),
        }
    }

    /// Bytes one row of `width` pixels takes (YUV 4:2:2 rows of odd width end in a whole
    /// macropixel).
    pub fn row_bytes(self, width: u32) -> usize {
        let w = width as usize;
        match self {
            Self::Rgb8 | Self::Bgr8 => w * 3,
            Self::Rgba8 | Self::Bgra8 => w * 4,
            Self::Yuyv | Self::Uyvy => w.div_ceil(2) * 4,
        }
    }
}

/// Metres per unit of an OpenNI depth pixel format.
pub fn openni_depth_scale_m(code: i32) -> Result<f32, ConvertError> {
    match code {
        oni_format::DEPTH_1_MM => Ok(0.001),
        oni_format::DEPTH_100_UM => Ok(0.0001),
        other => Err(ConvertError::UnsupportedFormat {
            what: "OpenNI depth",
            format: format!("OniPixelFormat {other} (expected DEPTH_1_MM or DEPTH_100_UM)"),
        }),
    }
}

/// Copy a 16-bit depth plane (OpenNI `DEPTH_1_MM` / `DEPTH_100_UM`, RealSense `Z16`) into
/// `dst`, with `scale_m` metres per unit. Values are kept as they are.
pub fn depth_into(plane: RawPlane, scale_m: f32, dst: &mut DepthImage) -> Result<(), ConvertError> {
    if !(scale_m.is_finite() && scale_m > 0.0) {
        return Err(ConvertError::DepthScale(scale_m));
    }
    let rows = plane.rows("depth", plane.width as usize * 2)?;
    dst.reshape(plane.width, plane.height);
    dst.scale_m = scale_m;
    let w = plane.width as usize;
    for (out, row) in dst.data.chunks_exact_mut(w).zip(rows) {
        for (d, b) in out.iter_mut().zip(row.chunks_exact(2)) {
            *d = u16::from_ne_bytes([b[0], b[1]]);
        }
    }
    Ok(())
}

/// Convert a colour plane of `format` into RGB8 in `dst`.
pub fn color_into(
    plane: RawPlane,
    format: ColorFormat,
    dst: &mut RgbImage,
) -> Result<(), ConvertError> {
    let rows = plane.rows("colour", format.row_bytes(plane.width))?;
    dst.reshape(plane.width, plane.height);
    let w = plane.width as usize;
    for (out, row) in dst.data.chunks_exact_mut(w * 3).zip(rows) {
        match format {
            ColorFormat::Rgb8 => out.copy_from_slice(row),
            ColorFormat::Bgr8 => swizzle(row, 3, out),
            ColorFormat::Rgba8 => {
                for (o, i) in out.chunks_exact_mut(3).zip(row.chunks_exact(4)) {
                    o.copy_from_slice(&i[..3]);
                }
            }
            ColorFormat::Bgra8 => swizzle(row, 4, out),
            ColorFormat::Yuyv => yuv422_row(row, [0, 1, 2, 3], out),
            ColorFormat::Uyvy => yuv422_row(row, [1, 0, 3, 2], out),
        }
    }
    Ok(())
}

/// B, G, R(, A) pixels of `step` bytes into R, G, B.
fn swizzle(row: &[u8], step: usize, out: &mut [u8]) {
    for (o, i) in out.chunks_exact_mut(3).zip(row.chunks_exact(step)) {
        o[0] = i[2];
        o[1] = i[1];
        o[2] = i[0];
    }
}

/// One row of 4:2:2 macropixels; `pos` gives the byte positions of y0, u, y1, v.
fn yuv422_row(row: &[u8], pos: [usize; 4], out: &mut [u8]) {
    // `out` has 3 * width bytes; an odd width uses only the first pixel of the last macropixel.
    for (o, m) in out.chunks_mut(6).zip(row.chunks_exact(4)) {
        let (y0, u, y1, v) = (m[pos[0]], m[pos[1]], m[pos[2]], m[pos[3]]);
        let (first, second) = o.split_at_mut(3);
        first.copy_from_slice(&yuv_to_rgb(y0, u, v));
        if second.len() == 3 {
            second.copy_from_slice(&yuv_to_rgb(y1, u, v));
        }
    }
}

/// ITU-R BT.601 limited range ("studio swing", Y 16-235, U/V 16-240, what UVC cameras deliver in
/// YUYV) to RGB, in the common integer form of YUY2 converters: `c = Y - 16`, `d = U - 128`,
/// `e = V - 128`, `R = (298c + 409e + 128) >> 8`, `G = (298c - 100d - 208e + 128) >> 8`,
/// `B = (298c + 516d + 128) >> 8`, clamped to 0-255.
pub fn yuv_to_rgb(y: u8, u: u8, v: u8) -> [u8; 3] {
    let c = y as i32 - 16;
    let d = u as i32 - 128;
    let e = v as i32 - 128;
    let clamp = |x: i32| (x >> 8).clamp(0, 255) as u8;
    [
        clamp(298 * c + 409 * e + 128),
        clamp(298 * c - 100 * d - 208 * e + 128),
        clamp(298 * c + 516 * d + 128),
    ]
}

/// Lens distortion models of librealsense's `rs2_distortion` (`rs_types.h`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Distortion {
    /// `RS2_DISTORTION_NONE` (0).
    None,
    /// `RS2_DISTORTION_MODIFIED_BROWN_CONRADY` (1).
    ModifiedBrownConrady,
    /// `RS2_DISTORTION_INVERSE_BROWN_CONRADY` (2).
    InverseBrownConrady,
    /// `RS2_DISTORTION_FTHETA` (3).
    FTheta,
    /// `RS2_DISTORTION_BROWN_CONRADY` (4).
    BrownConrady,
    /// `RS2_DISTORTION_KANNALA_BRANDT4` (5).
    KannalaBrandt4,
    /// A code this table does not know.
    Other(i32),
}

impl Distortion {
    /// The model of an `rs2_distortion` code.
    pub fn from_realsense(code: i32) -> Self {
        match code {
            0 => Self::None,
            1 => Self::ModifiedBrownConrady,
            2 => Self::InverseBrownConrady,
            3 => Self::FTheta,
            4 => Self::BrownConrady,
            5 => Self::KannalaBrandt4,
            other => Self::Other(other),
        }
    }
}

/// The fields of librealsense's `rs2_intrinsics`, without the SDK.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SdkIntrinsics {
    /// Image width, pixels.
    pub width: i32,
    /// Image height, pixels.
    pub height: i32,
    /// Principal point x, pixels from the left edge.
    pub ppx: f32,
    /// Principal point y, pixels from the top edge.
    pub ppy: f32,
    /// Focal length x, pixels.
    pub fx: f32,
    /// Focal length y, pixels.
    pub fy: f32,
    /// Distortion model.
    pub model: Distortion,
    /// Distortion coefficients (k1, k2, p1, p2, k3 for the Brown-Conrady models).
    pub coeffs: [f32; 5],
}

impl SdkIntrinsics {
    /// Whether the model distorts at all (a model with all-zero coefficients does not).
    pub fn has_distortion(&self) -> bool {
        self.model != Distortion::None && self.coeffs.iter().any(|&c| c != 0.0)
    }
}

/// Our pinhole intrinsics from the SDK's. Distortion is not part of our camera model and is left
/// out: on a D455 the colour stream reports a Brown-Conrady model with small coefficients and the
/// depth stream none. After `rs2_create_align(RS2_STREAM_COLOR)` the depth image is resampled
/// into the colour camera, so the aligned frame's intrinsics are the *colour* stream's (for both
/// `Frame::intrinsics` and `Frame::color_intrinsics`); the driver logs once when the dropped
/// distortion is non-zero.
pub fn intrinsics_from_sdk(k: &SdkIntrinsics) -> Result<Intrinsics, ConvertError> {
    if k.width <= 0 || k.height <= 0 {
        return Err(ConvertError::Intrinsics(format!(
            "image size {}x{} is empty",
            k.width, k.height
        )));
    }
    let out = Intrinsics {
        fx: k.fx,
        fy: k.fy,
        cx: k.ppx,
        cy: k.ppy,
        width: k.width as u32,
        height: k.height as u32,
    };
    out.validate()
        .map_err(|e| ConvertError::Intrinsics(e.to_string()))?;
    Ok(out)
}

/// Pinhole intrinsics from OpenNI's field of view (`ONI_STREAM_PROPERTY_HORIZONTAL_FOV` /
/// `VERTICAL_FOV`, radians), as OpenNI's own coordinate converter uses them:
/// `x / z = (u / width - 0.5) * 2 tan(hfov / 2)`, i.e. `fx = width / (2 tan(hfov / 2))` and
/// `cx = width / 2` (likewise for y). OpenNI reports no principal point or distortion.
pub fn intrinsics_from_fov(
    hfov_rad: f32,
    vfov_rad: f32,
    width: u32,
    height: u32,
) -> Result<Intrinsics, ConvertError> {
    let ok = |f: f32| f.is_finite() && f > 0.0 && f < std::f32::consts::PI;
    if !ok(hfov_rad) || !ok(vfov_rad) {
        return Err(ConvertError::Intrinsics(format!(
            "field of view {hfov_rad} x {vfov_rad} rad must be in (0, pi)"
        )));
    }
    let out = Intrinsics {
        fx: width as f32 / (2.0 * (hfov_rad / 2.0).tan()),
        fy: height as f32 / (2.0 * (vfov_rad / 2.0).tan()),
        cx: width as f32 / 2.0,
        cy: height as f32 / 2.0,
        width,
        height,
    };
    out.validate()
        .map_err(|e| ConvertError::Intrinsics(e.to_string()))?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plane(data: &[u8], w: u32, h: u32, stride: usize) -> RawPlane<'_> {
        RawPlane {
            data,
            width: w,
            height: h,
            stride_bytes: stride,
        }
    }

    #[test]
    fn yuv_known_values() {
        // Black, white and mid grey of the limited range; saturated primaries.
        assert_eq!(yuv_to_rgb(16, 128, 128), [0, 0, 0]);
        assert_eq!(yuv_to_rgb(235, 128, 128), [255, 255, 255]);
        assert_eq!(yuv_to_rgb(126, 128, 128), [128, 128, 128]);
        // Below black and above white clamp.
        assert_eq!(yuv_to_rgb(0, 128, 128), [0, 0, 0]);
        assert_eq!(yuv_to_rgb(255, 128, 128), [255, 255, 255]);
        // BT.601 red (Y 81, U 90, V 240) and blue (Y 41, U 240, V 110).
        let r = yuv_to_rgb(81, 90, 240);
        assert!(r[0] >= 254 && r[1] <= 1 && r[2] <= 1, "{r:?}");
        let b = yuv_to_rgb(41, 240, 110);
        assert!(b[0] <= 1 && b[1] <= 1 && b[2] >= 254, "{b:?}");
    }

    #[test]
    fn yuyv_and_uyvy_orders() {
        // Two pixels: black then white, neutral chroma.
        let yuyv = [16u8, 128, 235, 128];
        let uyvy = [128u8, 16, 128, 235];
        let mut out = RgbImage::default();
        color_into(plane(&yuyv, 2, 1, 4), ColorFormat::Yuyv, &mut out).unwrap();
        assert_eq!(out.data, [0, 0, 0, 255, 255, 255]);
        color_into(plane(&uyvy, 2, 1, 4), ColorFormat::Uyvy, &mut out).unwrap();
        assert_eq!(out.data, [0, 0, 0, 255, 255, 255]);
    }

    #[test]
    fn yuyv_odd_width_uses_the_first_pixel_of_the_last_macropixel() {
        // Width 3: two macropixels per row (8 bytes), stride 10, two rows.
        let mut data = vec![0u8; 10 + 8];
        for (row, base) in [(0usize, 0usize), (1, 10)] {
            let y = 16 + row as u8 * 100;
            data[base..base + 8].copy_from_slice(&[y, 128, y + 10, 128, y + 20, 128, 99, 128]);
        }
        let mut out = RgbImage::default();
        color_into(plane(&data, 3, 2, 10), ColorFormat::Yuyv, &mut out).unwrap();
        assert_eq!((out.width, out.height, out.data.len()), (3, 2, 18));
        for row in 0..2u8 {
            for x in 0..3u8 {
                let y = 16 + row * 100 + x * 10;
                let px = &out.data[(row as usize * 3 + x as usize) * 3..][..3];
                assert_eq!(px, yuv_to_rgb(y, 128, 128), "row {row} x {x}");
            }
        }
    }

    #[test]
    fn bgr_bgra_rgba_with_padded_odd_rows() {
        let (w, h, stride) = (3u32, 2u32, 16usize);
        let mut bgr = vec![0xEEu8; stride * h as usize];
        let mut bgra = vec![0xEEu8; stride * h as usize];
        let mut rgba = vec![0xEEu8; stride * h as usize];
        let mut expect = Vec::new();
        for y in 0..h as usize {
            for x in 0..w as usize {
                let (r, g, b) = ((10 * x + y) as u8, (50 + x) as u8, (200 - y) as u8);
                expect.extend([r, g, b]);
                bgr[y * stride + 3 * x..][..3].copy_from_slice(&[b, g, r]);
                bgra[y * stride + 4 * x..][..4].copy_from_slice(&[b, g, r, 255]);
                rgba[y * stride + 4 * x..][..4].copy_from_slice(&[r, g, b, 255]);
            }
        }
        let mut out = RgbImage::default();
        for (data, f) in [
            (&bgr, ColorFormat::Bgr8),
            (&bgra, ColorFormat::Bgra8),
            (&rgba, ColorFormat::Rgba8),
        ] {
            color_into(plane(data, w, h, stride), f, &mut out).unwrap();
            assert_eq!(out.data, expect, "{f:?}");
        }
    }

    #[test]
    fn short_buffers_and_strides_are_errors() {
        let data = [0u8; 11];
        let mut out = RgbImage::default();
        // 2x2 RGB8 at stride 6 needs 6 + 6 = 12 bytes.
        let e = color_into(plane(&data, 2, 2, 6), ColorFormat::Rgb8, &mut out).unwrap_err();
        assert!(
            matches!(
                e,
                ConvertError::BufferTooShort {
                    needed: 12,
                    got: 11,
                    ..
                }
            ),
            "{e}"
        );
        let e = color_into(plane(&data, 2, 1, 5), ColorFormat::Rgb8, &mut out).unwrap_err();
        assert!(matches!(e, ConvertError::StrideTooSmall { .. }), "{e}");
        // The last row needs no padding: 2x2 at stride 8 fits in 8 + 6 = 14 bytes.
        let data = [0u8; 14];
        color_into(plane(&data, 2, 2, 8), ColorFormat::Rgb8, &mut out).unwrap();
        let mut depth = DepthImage::default();
        let e = depth_into(plane(&data, 4, 2, 8), 0.001, &mut depth).unwrap_err();
        assert!(matches!(e, ConvertError::BufferTooShort { .. }), "{e}");
        let e = depth_into(plane(&data, 2, 2, 4), f32::NAN, &mut depth).unwrap_err();
        assert!(matches!(e, ConvertError::DepthScale(_)), "{e}");
        let e = RawPlane::from_sdk("depth", &data, -1, 2, 4).unwrap_err();
        assert!(matches!(e, ConvertError::Empty { width: -1, .. }), "{e}");
        let e = depth_into(plane(&data, 0, 2, 4), 0.001, &mut depth).unwrap_err();
        assert!(matches!(e, ConvertError::Empty { .. }), "{e}");
    }

    #[test]
    fn depth_keeps_values_and_skips_padding() {
        let (w, h, stride) = (3u32, 2u32, 8usize);
        let mut data = vec![0xFFu8; stride * h as usize];
        let vals = [[0u16, 1, 65535], [1000, 4242, 7]];
        for (y, row) in vals.iter().enumerate() {
            for (x, v) in row.iter().enumerate() {
                data[y * stride + 2 * x..][..2].copy_from_slice(&v.to_ne_bytes());
            }
        }
        let mut depth = DepthImage::default();
        depth_into(plane(&data, w, h, stride), 0.0001, &mut depth).unwrap();
        assert_eq!(depth.data, [0, 1, 65535, 1000, 4242, 7]);
        assert_eq!((depth.width, depth.height, depth.scale_m), (3, 2, 0.0001));
    }

    #[test]
    fn format_codes_map() {
        assert_eq!(openni_depth_scale_m(oni_format::DEPTH_1_MM), Ok(0.001));
        assert_eq!(openni_depth_scale_m(oni_format::DEPTH_100_UM), Ok(0.0001));
        assert!(openni_depth_scale_m(oni_format::SHIFT_9_2).is_err());
        assert_eq!(ColorFormat::from_openni(200), Ok(ColorFormat::Rgb8));
        assert_eq!(ColorFormat::from_openni(201), Ok(ColorFormat::Uyvy));
        assert_eq!(ColorFormat::from_openni(205), Ok(ColorFormat::Yuyv));
        assert!(ColorFormat::from_openni(oni_format::JPEG).is_err());
        assert_eq!(ColorFormat::from_realsense(5), Ok(ColorFormat::Rgb8));
        assert_eq!(ColorFormat::from_realsense(6), Ok(ColorFormat::Bgr8));
        assert_eq!(ColorFormat::from_realsense(4), Ok(ColorFormat::Yuyv));
        assert_eq!(ColorFormat::from_realsense(14), Ok(ColorFormat::Uyvy));
        assert!(ColorFormat::from_realsense(rs2_format::Z16).is_err());
        assert_eq!(Distortion::from_realsense(4), Distortion::BrownConrady);
        assert_eq!(Distortion::from_realsense(9), Distortion::Other(9));
    }

    #[test]
    fn fov_intrinsics_match_openni_conversion() {
        // Kinect v1 depth: 58.5 x 45.6 degrees at 640x480.
        let k = intrinsics_from_fov(58.5f32.to_radians(), 45.6f32.to_radians(), 640, 480).unwrap();
        assert!((k.fx - 571.4).abs() < 0.1, "{}", k.fx);
        assert_eq!((k.cx, k.cy), (320.0, 240.0));
        // A pixel at u deprojects as OpenNI does: x/z = (u/w - 0.5) * 2 tan(h/2).
        let u = 100.0f32;
        let openni = (u / 640.0 - 0.5) * 2.0 * (58.5f32.to_radians() / 2.0).tan();
        assert!(((u - k.cx) / k.fx - openni).abs() < 1e-6);
        assert!(intrinsics_from_fov(0.0, 1.0, 640, 480).is_err());
        assert!(intrinsics_from_fov(f32::NAN, 1.0, 640, 480).is_err());
    }

    #[test]
    fn sdk_intrinsics_copy_and_reject() {
        let mut k = SdkIntrinsics {
            width: 848,
            height: 480,
            ppx: 421.5,
            ppy: 243.25,
            fx: 430.0,
            fy: 429.5,
            model: Distortion::InverseBrownConrady,
            coeffs: [0.0; 5],
        };
        let p = intrinsics_from_sdk(&k).unwrap();
        assert_eq!(
            (p.fx, p.fy, p.cx, p.cy, p.width, p.height),
            (430.0, 429.5, 421.5, 243.25, 848, 480)
        );
        assert!(!k.has_distortion());
        k.coeffs[0] = -0.05;
        assert!(k.has_distortion());
        k.fx = 0.0;
        assert!(intrinsics_from_sdk(&k).is_err());
        k.fx = 430.0;
        k.width = 0;
        assert!(intrinsics_from_sdk(&k).is_err());
    }
}
