//! The frame type: RGB8 color, u16 depth with a metres-per-unit scale, pinhole intrinsics, the
//! depth-to-color extrinsic, the IMU samples since the previous frame, a capture stamp and a sequence
//! number.
//!
//! Frames: the camera (optical) frame has x right, y down, z forward. Time stamps are monotonic
//! nanoseconds (`*_ns: u64`).

use glam::{Mat3, Vec3};

use super::IngestError;

/// Pinhole intrinsics in pixels, for an image of `width` x `height`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Intrinsics {
    /// Focal length along x, pixels.
    pub fx: f32,
    /// Focal length along y, pixels.
    pub fy: f32,
    /// Principal point x, pixels.
    pub cx: f32,
    /// Principal point y, pixels.
    pub cy: f32,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
}

impl Intrinsics {
    /// Reject NaN / infinite values, non-positive focal lengths and empty images.
    pub fn validate(&self) -> Result<(), IngestError> {
        let vals = [self.fx, self.fy, self.cx, self.cy];
        if vals.iter().any(|v| !v.is_finite()) {
            return Err(IngestError::Intrinsics(format!(
                "fx={} fy={} cx={} cy={} must be finite",
                self.fx, self.fy, self.cx, self.cy
            )));
        }
        if self.fx <= 0.0 || self.fy <= 0.0 {
            return Err(IngestError::Intrinsics(format!(
                "focal lengths fx={} fy={} must be positive",
                self.fx, self.fy
            )));
        }
        if self.width == 0 || self.height == 0 {
            return Err(IngestError::Intrinsics(format!(
                "image size {}x{} is empty",
                self.width, self.height
            )));
        }
        Ok(())
    }
}

/// Rigid transform `color_from_depth`: a point `p` in the depth camera frame is
/// `rotation * p + translation_m` in the color camera frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Extrinsics {
    /// Rotation part.
    pub rotation: Mat3,
    /// Translation, metres.
    pub translation_m: Vec3,
}

impl Extrinsics {
    /// Registered images: color and depth share one camera frame.
    pub const IDENTITY: Self = Self {
        rotation: Mat3::IDENTITY,
        translation_m: Vec3::ZERO,
    };

    /// Whether this is (exactly) the identity, i.e. the images are registered.
    pub fn is_identity(&self) -> bool {
        *self == Self::IDENTITY
    }
}

impl Default for Extrinsics {
    fn default() -> Self {
        Self::IDENTITY
    }
}

/// One IMU reading in the camera frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ImuSample {
    /// Monotonic time stamp, nanoseconds.
    pub stamp_ns: u64,
    /// Specific force (accelerometer), m/s^2. At rest this points *up* (opposite gravity).
    pub accel_mps2: Vec3,
    /// Angular rate (gyroscope), rad/s.
    pub gyro_radps: Vec3,
}

/// An 8-bit RGB image, row-major, 3 bytes a pixel, no padding.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RgbImage {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// `width * height * 3` bytes.
    pub data: Vec<u8>,
}

impl RgbImage {
    /// A black image.
    pub fn new(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            data: vec![0; width as usize * height as usize * 3],
        }
    }

    /// Resize the buffer (keeping its allocation when large enough) to `width` x `height`.
    pub fn reshape(&mut self, width: u32, height: u32) {
        self.width = width;
        self.height = height;
        self.data.resize(width as usize * height as usize * 3, 0);
    }
}

/// A 16-bit depth image, row-major; 0 means no measurement; metres = value * `scale_m`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DepthImage {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// `width * height` samples.
    pub data: Vec<u16>,
    /// Metres per depth unit (RealSense: 0.001; TUM: 0.0002).
    pub scale_m: f32,
}

impl DepthImage {
    /// An image with no measurements.
    pub fn new(width: u32, height: u32, scale_m: f32) -> Self {
        Self {
            width,
            height,
            data: vec![0; width as usize * height as usize],
            scale_m,
        }
    }

    /// Resize the buffer (keeping its allocation when large enough) to `width` x `height`.
    pub fn reshape(&mut self, width: u32, height: u32) {
        self.width = width;
        self.height = height;
        self.data.resize(width as usize * height as usize, 0);
    }
}

/// One RGB-D + IMU frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Frame {
    /// Sequence number, increasing by one per frame the source produced.
    pub seq: u64,
    /// Capture time stamp (monotonic), nanoseconds.
    pub capture_ns: u64,
    /// Color image.
    pub color: RgbImage,
    /// Depth image.
    pub depth: DepthImage,
    /// Intrinsics of the depth image.
    pub intrinsics: Intrinsics,
    /// Intrinsics of the color image (equal to `intrinsics` when registered).
    pub color_intrinsics: Intrinsics,
    /// `color_from_depth`; identity when registered.
    pub color_from_depth: Extrinsics,
    /// IMU samples since the previous frame, oldest first (may be empty: no IMU).
    pub imu: Vec<ImuSample>,
}

impl Default for Intrinsics {
    fn default() -> Self {
        // D455 depth stream at 848x480 (87 x 58 degree field of view).
        Self {
            fx: 424.0 / (43.5f32.to_radians().tan()),
            fy: 240.0 / (29.0f32.to_radians().tan()),
            cx: 424.0,
            cy: 240.0,
            width: 848,
            height: 480,
        }
    }
}

impl Frame {
    /// Check that color, depth and intrinsics agree; the error says which sizes differ.
    pub fn validate(&self) -> Result<(), IngestError> {
        self.intrinsics.validate()?;
        let (dw, dh) = (self.depth.width, self.depth.height);
        if dw != self.intrinsics.width || dh != self.intrinsics.height {
            return Err(IngestError::SizeMismatch {
                what: "depth image vs intrinsics".into(),
                expected_w: self.intrinsics.width,
                expected_h: self.intrinsics.height,
                got_w: dw,
                got_h: dh,
            });
        }
        if self.depth.data.len() != dw as usize * dh as usize {
            return Err(IngestError::SizeMismatch {
                what: "depth buffer length".into(),
                expected_w: dw,
                expected_h: dh,
                got_w: self.depth.data.len() as u32,
                got_h: 1,
            });
        }
        if self.color_from_depth.is_identity()
            && (self.color.width != dw || self.color.height != dh)
        {
            return Err(IngestError::SizeMismatch {
                what: "registered color vs depth".into(),
                expected_w: dw,
                expected_h: dh,
                got_w: self.color.width,
                got_h: self.color.height,
            });
        }
        if self.color.data.len() != self.color.width as usize * self.color.height as usize * 3 {
            return Err(IngestError::SizeMismatch {
                what: "color buffer length".into(),
                expected_w: self.color.width,
                expected_h: self.color.height,
                got_w: (self.color.data.len() / 3) as u32,
                got_h: 1,
            });
        }
        if !(self.depth.scale_m.is_finite() && self.depth.scale_m > 0.0) {
            return Err(IngestError::Intrinsics(format!(
                "depth scale {} m/unit must be positive",
                self.depth.scale_m
            )));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_intrinsics_match_d455_fov() {
        let k = Intrinsics::default();
        let hfov = 2.0 * (k.cx / k.fx).atan();
        assert!((hfov.to_degrees() - 87.0).abs() < 0.1);
        k.validate().expect("valid");
    }

    #[test]
    fn nan_intrinsics_rejected() {
        let k = Intrinsics {
            fx: f32::NAN,
            ..Intrinsics::default()
        };
        assert!(k.validate().is_err());
    }
}
