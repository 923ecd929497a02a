//! Readers for real RGB-D frames in the encodings of public datasets (TUM RGB-D, SUN RGB-D,
//! NYU Depth v2, Open3D's sample sequence) into a [`Frame`].
//!
//! Depth encodings (all images 16-bit single channel, 0 = no measurement):
//! * TUM: PNG, metres = raw / 5000 (kept as is, scale 0.0002 m).
//! * SUN RGB-D: PNG whose bits are rotated: millimetres = `(raw >> 3) | (raw << 13)` (16-bit).
//! * NYU Depth v2 (raw Kinect): 16-bit binary PGM of disparity whose samples are LITTLE-endian
//!   (against the PGM convention); `z = 351.3 / (1092.5 - raw)` metres, invalid when <= 0 or
//!   beyond [`NYU_MAX_RANGE_M`]; stored as millimetres.
//! * Sequence (Open3D living room) and generic millimetre PNGs: metres = raw / 1000.
//! * Raw with a caller-given scale.
//!
//! Color: PNG, JPEG or binary PPM, converted to RGB8. Errors name the file and what is wrong;
//! nothing here panics on bad input.

use std::path::{Path, PathBuf};
use std::str::FromStr;

use super::{DepthImage, Frame, IngestError, Intrinsics, RgbImage};

/// NYU disparity converted beyond this range is treated as no measurement, metres.
pub const NYU_MAX_RANGE_M: f32 = 10.0;

/// How a depth file encodes distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DepthFormat {
    /// 16-bit values times a scale in metres per unit.
    Raw {
        /// Metres per unit.
        scale_m: f32,
    },
    /// TUM RGB-D: raw / 5000 m.
    Tum,
    /// SUN RGB-D: bits rotated right by 3, millimetres.
    Sun,
    /// NYU Depth v2: little-endian PGM disparity.
    Nyu,
    /// Millimetres (Open3D's sample sequence).
    Sequence,
}

impl FromStr for DepthFormat {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "tum" => Ok(Self::Tum),
            "sun" => Ok(Self::Sun),
            "nyu" => Ok(Self::Nyu),
            "sequence" | "mm" => Ok(Self::Sequence),
            other => Err(format!(
                "unknown depth format '{other}' (expected tum, sun, nyu or sequence)"
            )),
        }
    }
}

impl DepthFormat {
    /// Metres per unit of the [`DepthImage`] this format decodes to.
    pub fn scale_m(&self) -> f32 {
        match self {
            Self::Raw { scale_m } => *scale_m,
            Self::Tum => 1.0 / 5000.0,
            Self::Sun | Self::Nyu | Self::Sequence => 0.001,
        }
    }
}

/// The intrinsics Open3D uses for all its sample frames (PrimeSense / Kinect v1 at 640x480).
pub fn primesense_intrinsics() -> Intrinsics {
    Intrinsics {
        fx: 525.0,
        fy: 525.0,
        cx: 319.5,
        cy: 239.5,
        width: 640,
        height: 480,
    }
}

fn format_err(path: &Path, reason: impl Into<String>) -> IngestError {
    IngestError::Format {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

fn read_bytes(path: &Path) -> Result<Vec<u8>, IngestError> {
    std::fs::read(path).map_err(|source| IngestError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Longest image side [`decode`] accepts. Camera frames and reference images are far smaller; the
/// limit refuses, before any pixel is decoded, a small file that declares a huge image (a 244-byte
/// progressive JPEG of 6924 x 65296 pixels found by the `color_image` fuzz target took seconds and
/// gigabytes to decode and convert).
pub const MAX_DECODE_SIDE_PX: u32 = 8192;

/// Decode an image by its content; `path` names it in errors.
fn decode(bytes: &[u8], path: &Path) -> Result<image::DynamicImage, IngestError> {
    decode_limited(image::ImageReader::new(std::io::Cursor::new(bytes)))
        .map_err(|e| format_err(path, format!("cannot decode image: {e}")))
}

/// The one decoding step of every image input: format by content, [`decode_limits`], and a
/// decoder panic turned into an error ([`guard_decoder`]).
fn decode_limited<R: std::io::BufRead + std::io::Seek>(
    reader: image::ImageReader<R>,
) -> Result<image::DynamicImage, String> {
    let mut reader = reader.with_guessed_format().map_err(|e| e.to_string())?;
    reader.limits(decode_limits());
    guard_decoder(|| reader.decode().map_err(|e| e.to_string()))
}

/// Run an image decoder, turning a panic inside it into an error. Decoder crates have bugs on
/// malformed input: zune-jpeg 0.5.15 (the newest release, through `image`) asserts in its AVX2
/// upsampler on a 683-byte JPEG the `texture_folder` fuzz target found
/// (`fuzz/regressions/texture_folder/`). A frame, reference or texture file is data from outside,
/// so such a file must give an error naming it, and the service must go on with the next frame.
/// (Under the fuzzer, whose panic hook aborts, the panic is still reported.)
pub fn guard_decoder<T>(decode: impl FnOnce() -> Result<T, String>) -> Result<T, String> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(decode)).unwrap_or_else(|p| {
        let what = panic_message(p.as_ref()).unwrap_or("no message");
        Err(format!(
            "the image decoder failed on malformed data ({what})"
        ))
    })
}

/// The message of a panic payload (`panic!` with a literal gives `&str`, with arguments
/// `String`), for [`guard_decoder`] and the binary's panic hook.
pub fn panic_message(payload: &(dyn std::any::Any + Send)) -> Option<&str> {
    payload
        .downcast_ref::<&str>()
        .copied()
        .or_else(|| payload.downcast_ref::<String>().map(String::as_str))
}

/// Open and decode an image file (format by content) under [`decode_limits`]; the error is the
/// reader's or decoder's message (callers name the file). For the tools' own image inputs
/// (`mosts segment`, evaluation labels, synthetic texture folders), so that no decoder in the
/// project sizes a buffer from an unchecked header.
pub fn open_limited(path: &Path) -> Result<image::DynamicImage, String> {
    decode_limited(image::ImageReader::open(path).map_err(|e| e.to_string())?)
}

/// The decoder limits of [`decode`]: sides up to [`MAX_DECODE_SIDE_PX`], the `image` crate's
/// default allocation limit.
pub fn decode_limits() -> image::Limits {
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_DECODE_SIDE_PX);
    limits.max_image_height = Some(MAX_DECODE_SIDE_PX);
    limits
}

/// Read a color image (PNG, JPEG, PPM) as RGB8.
pub fn read_color(path: &Path) -> Result<RgbImage, IngestError> {
    color_from_bytes(&read_bytes(path)?, path)
}

/// Decode a color image (PNG, JPEG, PPM, told apart by content) held in memory as RGB8; `path`
/// names its origin in errors.
pub fn color_from_bytes(bytes: &[u8], path: &Path) -> Result<RgbImage, IngestError> {
    let img = decode(bytes, path)?.to_rgb8();
    let (w, h) = img.dimensions();
    Ok(RgbImage {
        width: w,
        height: h,
        data: img.into_raw(),
    })
}

/// Read a depth image in `format`.
pub fn read_depth(path: &Path, format: DepthFormat) -> Result<DepthImage, IngestError> {
    depth_from_bytes(&read_bytes(path)?, format, path)
}

/// Decode a depth image in `format` held in memory; `path` names its origin in errors.
pub fn depth_from_bytes(
    bytes: &[u8],
    format: DepthFormat,
    path: &Path,
) -> Result<DepthImage, IngestError> {
    let scale_m = format.scale_m();
    if !(scale_m.is_finite() && scale_m > 0.0) {
        return Err(IngestError::Intrinsics(format!(
            "depth scale {scale_m} m/unit must be positive"
        )));
    }
    let (width, height, mut data) = if format == DepthFormat::Nyu {
        read_pgm16_le(bytes, path)?
    } else {
        match decode(bytes, path)? {
            image::DynamicImage::ImageLuma16(img) => {
                let (w, h) = img.dimensions();
                (w, h, img.into_raw())
            }
            other => {
                return Err(format_err(
                    path,
                    format!(
                        "depth must be a 16-bit single-channel image, found {:?}",
                        other.color()
                    ),
                ))
            }
        }
    };
    match format {
        DepthFormat::Sun => {
            for v in &mut data {
                *v = v.rotate_right(3);
            }
        }
        DepthFormat::Nyu => {
            for v in &mut data {
                let z = 351.3 / (1092.5 - *v as f32);
                *v = if z > 0.0 && z <= NYU_MAX_RANGE_M {
                    (z * 1000.0).round() as u16
                } else {
                    0
                };
            }
        }
        _ => {}
    }
    Ok(DepthImage {
        width,
        height,
        data,
        scale_m,
    })
}

/// A binary 16-bit PGM (P5, maxval > 255) with LITTLE-endian samples (NYU's raw dumps).
fn read_pgm16_le(bytes: &[u8], path: &Path) -> Result<(u32, u32, Vec<u16>), IngestError> {
    let mut pos = 0usize;
    let mut fields = [0u64; 3];
    let magic = bytes.get(..2).unwrap_or(&[]);
    if magic != b"P5" {
        return Err(format_err(path, "not a binary PGM (magic P5 missing)"));
    }
    pos += 2;
    for f in &mut fields {
        // Skip whitespace and comments.
        loop {
            match bytes.get(pos) {
                Some(b) if b.is_ascii_whitespace() => pos += 1,
                Some(b'#') => {
                    while bytes.get(pos).is_some_and(|&b| b != b'\n') {
                        pos += 1;
                    }
                }
                _ => break,
            }
        }
        let start = pos;
        while bytes.get(pos).is_some_and(|b| b.is_ascii_digit()) {
            pos += 1;
        }
        let text = std::str::from_utf8(&bytes[start..pos]).unwrap_or("");
        *f = text
            .parse()
            .map_err(|_| format_err(path, "PGM header: expected width, height and maxval"))?;
    }
    // Exactly one whitespace byte separates the header from the samples.
    pos += 1;
    let [w, h, maxval] = fields;
    if w == 0 || h == 0 || w > 65_536 || h > 65_536 {
        return Err(format_err(path, format!("PGM size {w}x{h} is not usable")));
    }
    if !(256..=65_535).contains(&maxval) {
        return Err(format_err(
            path,
            format!("PGM maxval {maxval}: expected 16-bit samples"),
        ));
    }
    let n = (w * h) as usize;
    let body = bytes.get(pos..).unwrap_or(&[]);
    if body.len() < 2 * n {
        return Err(format_err(
            path,
            format!(
                "truncated: {w}x{h} 16-bit samples need {} bytes, found {}",
                2 * n,
                body.len()
            ),
        ));
    }
    let data = body[..2 * n]
        .chunks_exact(2)
        .map(|c| u16::from_le_bytes([c[0], c[1]]))
        .collect();
    Ok((w as u32, h as u32, data))
}

/// Read a registered color + depth pair into a frame with the given pinhole intrinsics (`width`
/// and `height` are taken from the depth image). Errors on unreadable files, size mismatch and
/// invalid intrinsics.
pub fn read_pair(
    color_path: &Path,
    depth_path: &Path,
    format: DepthFormat,
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
) -> Result<Frame, IngestError> {
    let depth = read_depth(depth_path, format)?;
    let color = read_color(color_path)?;
    if color.width != depth.width || color.height != depth.height {
        return Err(IngestError::SizeMismatch {
            what: format!(
                "color {} vs depth {}",
                color_path.display(),
                depth_path.display()
            ),
            expected_w: depth.width,
            expected_h: depth.height,
            got_w: color.width,
            got_h: color.height,
        });
    }
    let intrinsics = Intrinsics {
        fx,
        fy,
        cx,
        cy,
        width: depth.width,
        height: depth.height,
    };
    intrinsics.validate()?;
    let frame = Frame {
        color,
        depth,
        intrinsics,
        color_intrinsics: intrinsics,
        ..Frame::default()
    };
    frame.validate()?;
    Ok(frame)
}

/// The frames of Open3D's sample data set found under `open3d_dir` (the `open3d/` folder of
/// `../shared/rgbd/`): name, color path, depth path, format. Missing files are left out.
pub fn open3d_samples(open3d_dir: &Path) -> Vec<(String, PathBuf, PathBuf, DepthFormat)> {
    let mut out = Vec::new();
    let singles = [
        ("TUM", "TUM_color.png", "TUM_depth.png", DepthFormat::Tum),
        ("SUN", "SUN_color.jpg", "SUN_depth.png", DepthFormat::Sun),
        ("NYU", "NYU_color.ppm", "NYU_depth.pgm", DepthFormat::Nyu),
    ];
    for (name, c, d, f) in singles {
        let (c, d) = (open3d_dir.join(c), open3d_dir.join(d));
        if c.is_file() && d.is_file() {
            out.push((name.to_string(), c, d, f));
        }
    }
    let seq = open3d_dir.join("sequence");
    if let Ok(rd) = std::fs::read_dir(seq.join("depth")) {
        let mut names: Vec<String> = rd
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".png"))
            .collect();
        names.sort();
        for n in names {
            let stem = n.trim_end_matches(".png");
            let c = seq.join("color").join(format!("{stem}.jpg"));
            if c.is_file() {
                out.push((
                    format!("sequence-{stem}"),
                    c,
                    seq.join("depth").join(&n),
                    DepthFormat::Sequence,
                ));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn open_limited_refuses_a_declared_huge_image_and_reads_a_normal_one() {
        let dir = tempfile::tempdir().expect("tmp");
        // A binary PPM header declaring 9000 x 10 pixels with no pixel data: refused by the
        // limit from the header, before any buffer is sized.
        let huge = dir.path().join("huge.ppm");
        std::fs::write(&huge, b"P6\n9000 10\n255\n").expect("write");
        let e = open_limited(&huge).expect_err("a 9000 px side is over the limit");
        assert!(e.to_lowercase().contains("limit"), "{e}");
        let ok = dir.path().join("ok.ppm");
        let mut bytes = b"P6\n2 1\n255\n".to_vec();
        bytes.extend_from_slice(&[1, 2, 3, 4, 5, 6]);
        std::fs::write(&ok, &bytes).expect("write");
        let img = open_limited(&ok).expect("a 2 x 1 image").to_rgb8();
        assert_eq!(img.into_raw(), vec![1, 2, 3, 4, 5, 6]);
        assert!(open_limited(&dir.path().join("missing.png")).is_err());
    }

    #[test]
    fn formats_parse_and_scale() {
        assert_eq!("TUM".parse::<DepthFormat>(), Ok(DepthFormat::Tum));
        assert!("xyz".parse::<DepthFormat>().is_err());
        assert_eq!(DepthFormat::Tum.scale_m(), 0.0002);
        // SUN: 1234 mm stored rotated left by 3.
        assert_eq!(1234u16.rotate_left(3).rotate_right(3), 1234);
    }

    #[test]
    fn pgm_little_endian_and_truncation() {
        let dir = tempfile::tempdir().expect("tmp");
        let p = dir.path().join("d.pgm");
        let mut bytes = b"P5\n# nyu\n2 1\n2047\n".to_vec();
        bytes.extend_from_slice(&900u16.to_le_bytes());
        bytes.extend_from_slice(&2047u16.to_le_bytes());
        std::fs::write(&p, &bytes).expect("write");
        let d = read_depth(&p, DepthFormat::Nyu).expect("read");
        let z0 = 351.3 / (1092.5 - 900.0);
        assert_eq!(d.data[0], (z0 * 1000.0f32).round() as u16);
        assert_eq!(d.data[1], 0, "raw 2047 is no return");
        std::fs::write(&p, &bytes[..bytes.len() - 1]).expect("write");
        let e = read_depth(&p, DepthFormat::Nyu).expect_err("truncated");
        assert!(e.to_string().contains("d.pgm") && e.to_string().contains("truncated"));
    }
}
