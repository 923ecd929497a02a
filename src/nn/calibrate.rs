//! Calibration of the int8 path: while a recording is on ([`Recording::start`]), every 1x1
//! convolution that int8 can run adds the range of its input (min and max over the rows it is
//! given) to a process-wide table under its weight name, so `mosts quantize` can run the fp32
//! engine over calibration images and read the ranges back. Off, an observation costs one relaxed
//! load (as [`super::profile`]). The ranges are stored in a model file's metadata
//! ([`INT8_KEY`]) and turned into quantised layers by [`apply`].

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

use super::layers::Conv2d;
use super::NnError;

/// Metadata key of a model's int8 calibration: a JSON object `{"version": 1, "images": N,
/// "ranges": {"<conv weight name>": [min, max], ...}}`.
pub const INT8_KEY: &str = "mosts.int8";

/// The calibration of a model file: the input range of every layer int8 runs.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Int8Calibration {
    /// Format version (1).
    pub version: u32,
    /// Calibration images the ranges were measured on.
    pub images: usize,
    /// Input range `[min, max]` of each quantised layer, by weight tensor name.
    pub ranges: BTreeMap<String, [f32; 2]>,
}

impl Int8Calibration {
    /// Parse and check the metadata value of `path` (finite ranges with `min <= max`).
    pub fn parse(path: &Path, value: &str) -> Result<Self, NnError> {
        let bad = |expected: String| NnError::Metadata {
            path: path.to_path_buf(),
            key: INT8_KEY.into(),
            value: value.chars().take(120).collect(),
            expected,
        };
        let c: Self = serde_json::from_str(value).map_err(|e| {
            bad(format!(
                "a JSON object {{\"version\": 1, \"images\": N, \"ranges\": {{name: [min, max]}}}} ({e})"
            ))
        })?;
        if c.version != 1 {
            return Err(bad(format!("version 1, not {}", c.version)));
        }
        for (name, [lo, hi]) in &c.ranges {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err(bad(format!(
                    "finite ranges with min <= max ({name}: [{lo}, {hi}])"
                )));
            }
        }
        Ok(c)
    }

    /// The metadata value.
    pub fn to_json(&self) -> String {
        // A struct of strings, numbers and a map serialises without error.
        serde_json::to_string(self).unwrap_or_default()
    }
}

static ON: AtomicBool = AtomicBool::new(false);
static TABLE: Mutex<BTreeMap<String, [f32; 2]>> = Mutex::new(BTreeMap::new());

/// A calibration recording: on from [`start`](Self::start) until [`finish`](Self::finish) (or
/// drop). One at a time per process.
#[derive(Debug)]
pub struct Recording(());

impl Recording {
    /// Clear the table and start recording.
    pub fn start() -> Self {
        TABLE.lock().unwrap_or_else(|p| p.into_inner()).clear();
        ON.store(true, Ordering::Relaxed);
        Recording(())
    }

    /// Stop and return the ranges seen, by layer name.
    pub fn finish(self) -> BTreeMap<String, [f32; 2]> {
        ON.store(false, Ordering::Relaxed);
        std::mem::take(&mut *TABLE.lock().unwrap_or_else(|p| p.into_inner()))
    }
}

impl Drop for Recording {
    fn drop(&mut self) {
        ON.store(false, Ordering::Relaxed);
    }
}

/// Record the range of `rows` rows of `k` values at stride `ld` as layer `name`'s input
/// (nothing unless a recording is on and the layer has a name). NaN values are skipped.
#[inline]
pub fn observe(name: &str, x: &[f32], rows: usize, k: usize, ld: usize) {
    if !ON.load(Ordering::Relaxed) || name.is_empty() {
        return;
    }
    let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
    for r in 0..rows {
        let Some(row) = x.get(r * ld..r * ld + k) else {
            break;
        };
        for &v in row {
            lo = lo.min(v);
            hi = hi.max(v);
        }
    }
    if lo > hi {
        return;
    }
    let mut t = TABLE.lock().unwrap_or_else(|p| p.into_inner());
    let e = t
        .entry(name.to_string())
        .or_insert([f32::INFINITY, f32::NEG_INFINITY]);
    e[0] = e[0].min(lo);
    e[1] = e[1].max(hi);
}

/// What [`apply`] did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct QuantReport {
    /// Layers now running in int8.
    pub int8: Vec<String>,
    /// Layers int8 could run that the calibration has no range for (they stay fp32).
    pub uncalibrated: Vec<String>,
}

/// Quantise every layer of `convs` that int8 runs and `cal` has a range for.
pub fn apply<'a>(
    path: &Path,
    cal: &Int8Calibration,
    convs: impl IntoIterator<Item = &'a mut Conv2d>,
) -> Result<QuantReport, NnError> {
    let mut report = QuantReport::default();
    for conv in convs {
        if !conv.supports_int8() {
            continue;
        }
        match cal.ranges.get(conv.name()) {
            Some(&[lo, hi]) => {
                conv.quantize(lo, hi).map_err(|e| NnError::Metadata {
                    path: path.to_path_buf(),
                    key: INT8_KEY.into(),
                    value: format!("{}: [{lo}, {hi}]", conv.name()),
                    expected: format!("a range the layer can be quantised with ({e})"),
                })?;
                report.int8.push(conv.name().to_string());
            }
            None => report.uncalibrated.push(conv.name().to_string()),
        }
    }
    Ok(report)
}
