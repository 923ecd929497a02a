//! Weight averaging ("model soup", Wortsman et al. 2022; over one run's trajectory it is
//! stochastic weight averaging, Izmailov et al. 2018): the element-wise mean of several model
//! files of one architecture, as one model file.
//!
//! Models fine-tuned from one starting point (here: checkpoints of one training lineage, which
//! share the frozen backbone and the head's initialisation) lie in one basin of the loss, and
//! their average tends to generalise better than each of them. Tensors that are bit for bit the
//! same in every input (the frozen backbone) are copied, so they stay exact; the others are
//! averaged in f64 and rounded to f32 once. BatchNorm running statistics are averaged like the
//! weights (an approximation of the statistics of the averaged network, which is the usual
//! practice for soups of fine-tuned models with a frozen feature extractor).
//!
//! The operating threshold (`mosts.drivable_threshold`) is not carried over: it belongs to one
//! model's probabilities, so the average's must be chosen again on validation data
//! (`mosts eval-das`, then `mosts threshold --set`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::calibrate::INT8_KEY;
use super::checkpoint::{read_safetensors, CheckpointError, DType, SafetensorsFile, Tensor};
use super::weights::{RESIDUAL_KEY, THRESHOLD_KEY};

/// Metadata keys that may differ between the inputs (they describe one file, not the
/// architecture): the provenance, the operating threshold and the baseline residual (both
/// chosen on validation data for one set of weights, so the soup drops them), and the int8
/// calibration (measured on one set of weights: the soup must be calibrated again).
const PER_FILE_KEYS: [&str; 4] = ["mosts.source", THRESHOLD_KEY, RESIDUAL_KEY, INT8_KEY];

/// Everything that can go wrong averaging model files. Each variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum SoupError {
    /// Fewer than two inputs.
    #[error("a weight average needs at least two model files, got {0}")]
    TooFew(usize),
    /// An input could not be read.
    #[error(transparent)]
    Read(#[from] CheckpointError),
    /// An input does not have the first input's architecture or description.
    #[error("{file}: does not match {first}: {what}")]
    Mismatch {
        /// The input that differs.
        file: String,
        /// The first input (the reference for the layout).
        first: String,
        /// What differs.
        what: String,
    },
}

/// The result of [`soup`]: the averaged file and what was done to its tensors.
#[derive(Debug, Clone)]
pub struct Soup {
    /// The averaged model (tensors and metadata), ready for `write_safetensors`.
    pub file: SafetensorsFile,
    /// Number of input models.
    pub models: usize,
    /// Tensors that differed between the inputs and were averaged.
    pub averaged: usize,
    /// Tensors that were bit for bit the same in every input and were copied.
    pub copied: usize,
}

/// Average the model files `paths` (at least two, one architecture): see the module docs.
/// Files are read one at a time, so memory holds the running sums and one input.
pub fn soup(paths: &[PathBuf]) -> Result<Soup, SoupError> {
    if paths.len() < 2 {
        return Err(SoupError::TooFew(paths.len()));
    }
    let first_name = paths[0].display().to_string();
    let first = read_safetensors(&paths[0])?;
    check_float(&first, &paths[0])?;
    let mut sums: BTreeMap<&str, Vec<f64>> = BTreeMap::new();
    let mut same: BTreeMap<&str, bool> = first.tensors.keys().map(|k| (k.as_str(), true)).collect();
    for (name, t) in &first.tensors {
        sums.insert(name, f32_values(t).map(f64::from).collect());
    }
    for path in &paths[1..] {
        let other = read_safetensors(path)?;
        let mismatch = |what: String| SoupError::Mismatch {
            file: path.display().to_string(),
            first: first_name.clone(),
            what,
        };
        check_meta(&first.metadata, &other.metadata).map_err(mismatch)?;
        if let Some(n) = other
            .tensors
            .keys()
            .find(|n| !first.tensors.contains_key(*n))
        {
            return Err(mismatch(format!("tensor `{n}` is not in the first file")));
        }
        for (name, t) in &first.tensors {
            let Some(o) = other.tensors.get(name) else {
                return Err(mismatch(format!("tensor `{name}` is missing")));
            };
            if o.dtype != t.dtype || o.shape != t.shape {
                return Err(mismatch(format!(
                    "tensor `{name}` is {} {:?}, the first file's is {} {:?}",
                    o.dtype.name(),
                    o.shape,
                    t.dtype.name(),
                    t.shape
                )));
            }
            if o.data.len() != t.data.len() {
                return Err(mismatch(format!(
                    "tensor `{name}` holds {} bytes, its shape needs {}",
                    o.data.len(),
                    t.data.len()
                )));
            }
            if o.data != t.data {
                if let Some(flag) = same.get_mut(name.as_str()) {
                    *flag = false;
                }
            }
            if let Some(sum) = sums.get_mut(name.as_str()) {
                for (s, v) in sum.iter_mut().zip(f32_values(o)) {
                    *s += f64::from(v);
                }
            }
        }
    }
    let n = paths.len() as f64;
    let mut tensors = BTreeMap::new();
    let (mut averaged, mut copied) = (0, 0);
    for (name, t) in &first.tensors {
        let out = if same.get(name.as_str()).copied().unwrap_or(false) {
            copied += 1;
            t.clone()
        } else {
            averaged += 1;
            let mean: Vec<f32> = sums
                .get(name.as_str())
                .map(|s| s.iter().map(|v| (v / n) as f32).collect())
                .unwrap_or_default();
            Tensor {
                dtype: DType::F32,
                shape: t.shape.clone(),
                data: mean.iter().flat_map(|v| v.to_le_bytes()).collect(),
            }
        };
        tensors.insert(name.clone(), out);
    }
    let mut metadata = first.metadata.clone();
    metadata.remove(THRESHOLD_KEY);
    metadata.remove(RESIDUAL_KEY);
    metadata.remove(INT8_KEY);
    let names: Vec<String> = paths.iter().map(|p| p.display().to_string()).collect();
    metadata.insert(
        "mosts.source".into(),
        format!(
            "mosts soup: mean of {} models ({})",
            paths.len(),
            names.join(", ")
        ),
    );
    Ok(Soup {
        file: SafetensorsFile { tensors, metadata },
        models: paths.len(),
        averaged,
        copied,
    })
}

/// Every tensor of a model file is float32 (what `mosts train` and `mosts convert` write).
fn check_float(f: &SafetensorsFile, path: &Path) -> Result<(), SoupError> {
    for (name, t) in &f.tensors {
        if t.dtype != DType::F32 || t.data.len() != t.numel() * 4 {
            return Err(SoupError::Mismatch {
                file: path.display().to_string(),
                first: path.display().to_string(),
                what: format!(
                    "tensor `{name}` is {} {:?} ({} bytes): only float32 model files are averaged",
                    t.dtype.name(),
                    t.shape,
                    t.data.len()
                ),
            });
        }
    }
    Ok(())
}

/// The metadata that describes the architecture and input (kind, backbone, size, normalisation)
/// must be the same; the per-file keys may differ.
fn check_meta(a: &BTreeMap<String, String>, b: &BTreeMap<String, String>) -> Result<(), String> {
    let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    for k in keys {
        if PER_FILE_KEYS.contains(&k.as_str()) {
            continue;
        }
        match (a.get(k), b.get(k)) {
            (Some(x), Some(y)) if x == y => {}
            (x, y) => {
                return Err(format!(
                    "metadata `{k}` is {}, the first file's is {}",
                    y.map_or("absent".into(), |v| format!("`{v}`")),
                    x.map_or("absent".into(), |v| format!("`{v}`"))
                ))
            }
        }
    }
    Ok(())
}

/// The values of a float32 tensor whose length was checked.
fn f32_values(t: &Tensor) -> impl Iterator<Item = f32> + '_ {
    t.data
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::checkpoint::write_safetensors;

    fn write(dir: &Path, name: &str, tensors: &[(&str, Tensor)], meta: &[(&str, &str)]) -> PathBuf {
        let p = dir.join(name);
        let m: BTreeMap<String, String> = meta
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        write_safetensors(&p, tensors.iter().map(|(n, t)| (*n, t)), &m).unwrap();
        p
    }

    fn f(shape: &[usize], v: &[f32]) -> Tensor {
        Tensor::from_f32(shape.to_vec(), v).unwrap()
    }

    const META: [(&str, &str); 2] = [("mosts.kind", "model"), ("mosts.backbone", "x")];

    #[test]
    fn averages_what_differs_and_copies_what_is_shared() {
        let d = tempfile::tempdir().unwrap();
        let a = write(
            d.path(),
            "a.safetensors",
            &[("head.w", f(&[2], &[1.0, -2.0])), ("bb.w", f(&[1], &[0.1]))],
            &[
                META[0],
                META[1],
                (THRESHOLD_KEY, "0.3"),
                (INT8_KEY, "{}"),
                ("mosts.source", "a"),
            ],
        );
        let b = write(
            d.path(),
            "b.safetensors",
            &[("head.w", f(&[2], &[2.0, 0.0])), ("bb.w", f(&[1], &[0.1]))],
            &[META[0], META[1], ("mosts.source", "b")],
        );
        let c = write(
            d.path(),
            "c.safetensors",
            &[("head.w", f(&[2], &[3.0, 0.5])), ("bb.w", f(&[1], &[0.1]))],
            &META,
        );
        let s = soup(&[a, b, c]).unwrap();
        assert_eq!((s.models, s.averaged, s.copied), (3, 1, 1));
        let w = s.file.tensors["head.w"].to_f32().unwrap();
        // The mean taken in f64, rounded once: exact for these values.
        assert_eq!(w, vec![2.0, -0.5]);
        // The shared tensor is the first file's bytes (0.1 * 3 / 3 would not be).
        assert_eq!(s.file.tensors["bb.w"].to_f32().unwrap(), vec![0.1]);
        assert_eq!(s.file.metadata["mosts.kind"], "model");
        assert!(!s.file.metadata.contains_key(THRESHOLD_KEY));
        assert!(!s.file.metadata.contains_key(INT8_KEY));
        assert!(s.file.metadata["mosts.source"].contains("mean of 3 models"));
    }

    #[test]
    fn refuses_other_architectures_naming_the_file() {
        let d = tempfile::tempdir().unwrap();
        let a = write(
            d.path(),
            "a.safetensors",
            &[("w", f(&[2], &[1.0, 2.0]))],
            &META,
        );
        let shape = write(
            d.path(),
            "shape.safetensors",
            &[("w", f(&[1, 2], &[1.0, 2.0]))],
            &META,
        );
        let missing = write(
            d.path(),
            "missing.safetensors",
            &[("v", f(&[2], &[1.0, 2.0]))],
            &META,
        );
        let extra = write(
            d.path(),
            "extra.safetensors",
            &[("w", f(&[2], &[1.0, 2.0])), ("v", f(&[1], &[0.0]))],
            &META,
        );
        let meta = write(
            d.path(),
            "meta.safetensors",
            &[("w", f(&[2], &[1.0, 2.0]))],
            &[META[0], ("mosts.backbone", "y")],
        );
        for (p, what) in [
            (&shape, "[1, 2]"),
            (&missing, "`v` is not in the first file"),
            (&extra, "`v` is not in the first file"),
            (&meta, "metadata `mosts.backbone`"),
        ] {
            let e = soup(&[a.clone(), p.clone()]).unwrap_err().to_string();
            assert!(e.contains(&p.display().to_string()), "{e}");
            assert!(e.contains(what), "{e}");
        }
        assert!(matches!(
            soup(std::slice::from_ref(&a)),
            Err(SoupError::TooFew(1))
        ));
        let e = soup(&[a, d.path().join("absent.safetensors")]).unwrap_err();
        assert!(e.to_string().contains("absent.safetensors"), "{e}");
    }

    #[test]
    fn refuses_non_float_tensors() {
        let d = tempfile::tempdir().unwrap();
        let t = Tensor {
            dtype: DType::I64,
            shape: vec![1],
            data: 3i64.to_le_bytes().to_vec(),
        };
        let a = write(d.path(), "a.safetensors", &[("n", t.clone())], &META);
        let b = write(d.path(), "b.safetensors", &[("n", t)], &META);
        let e = soup(&[a, b]).unwrap_err().to_string();
        assert!(e.contains("only float32"), "{e}");
    }
}
