//! Loading a MOSTS model from a safetensors file with the authors' `state_dict` names.
//!
//! [`WeightStore`] holds every float32 tensor of the file by name. Model construction `take`s the
//! tensors it needs with their expected PyTorch shapes; missing and mis-shaped names are collected
//! (not failed on the first) and [`WeightStore::finish`] reports them all at once, together with any
//! tensor the model did not use. `num_batches_tracked` entries carry nothing for inference and may be
//! present or absent. BatchNorm folding ([`fold_bn`]) happens here, at load, in f64.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use safetensors::{Dtype, SafeTensors};

use super::NnError;

/// BatchNorm epsilon of the authors' network (PyTorch's default).
pub const BN_EPS: f64 = 1e-5;

/// The backbone a model file declares (`mosts.backbone` metadata).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BackboneKind {
    /// MobileNetV3-Large, the authors' backbone (the default when metadata is absent).
    MobileNetV3Large,
    /// torchvision MobileNetV2.
    MobileNetV2,
    /// EfficientNet-Lite0.
    EfficientNetLite0,
}

impl BackboneKind {
    /// The metadata spelling.
    pub fn name(self) -> &'static str {
        match self {
            Self::MobileNetV3Large => "mobilenetv3-large",
            Self::MobileNetV2 => "mobilenetv2",
            Self::EfficientNetLite0 => "efficientnet-lite0",
        }
    }

    /// Parse the metadata spelling.
    pub fn parse(s: &str) -> Option<Self> {
        [
            Self::MobileNetV3Large,
            Self::MobileNetV2,
            Self::EfficientNetLite0,
        ]
        .into_iter()
        .find(|k| k.name() == s)
    }
}

/// What a file holds (`mosts.kind` metadata).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FileKind {
    /// A whole MOSTS model (backbone + head).
    Model,
    /// Only an ImageNet backbone (its own names, no head).
    Backbone,
}

/// The model-level facts a file's metadata declares.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelMeta {
    /// Whole model or backbone only.
    pub kind: FileKind,
    /// Which backbone.
    pub backbone: BackboneKind,
    /// Square input side in pixels.
    pub input_size: usize,
    /// Per-channel mean subtracted after dividing by 255 (RGB order); zeros when absent.
    pub mean: [f32; 3],
    /// Per-channel std divided by after the mean; ones when absent.
    pub std: [f32; 3],
    /// The model's operating threshold (`mosts.drivable_threshold`: the probability at or above
    /// which a ground pixel counts as drivable, chosen on validation data when the model was
    /// made); `None` when the file does not say.
    pub drivable_threshold: Option<f32>,
    /// The baseline residual (`mosts.baseline_residual`): a scale `s` with which the engine adds
    /// `s * (c - mean(c))` to the logits, `c` the training-free baseline's similarity map (cosine
    /// of the query's and the pooled reference's stride-32 backbone features, upsampled to the
    /// input size). `None` (the authors' network): the network alone.
    pub baseline_residual: Option<f32>,
    /// The int8 calibration (`mosts.int8`, written by `mosts quantize`): input ranges of the
    /// layers `--precision int8` runs in int8. `None`: the file runs in fp32 only.
    pub int8: Option<super::calibrate::Int8Calibration>,
}

impl Default for ModelMeta {
    /// The authors' convention: MobileNetV3-Large MOSTS model at 256, RGB/255 without mean/std.
    fn default() -> Self {
        Self {
            kind: FileKind::Model,
            backbone: BackboneKind::MobileNetV3Large,
            input_size: 256,
            mean: [0.0; 3],
            std: [1.0; 3],
            drivable_threshold: None,
            baseline_residual: None,
            int8: None,
        }
    }
}

/// A float32 tensor from the file: PyTorch shape and row-major data.
#[derive(Debug, Clone, PartialEq)]
pub struct RawTensor {
    /// PyTorch shape.
    pub shape: Vec<usize>,
    /// Elements in row-major order.
    pub data: Vec<f32>,
}

/// Every tensor of a model file, consumed by model construction.
#[derive(Debug)]
pub struct WeightStore {
    path: PathBuf,
    tensors: BTreeMap<String, RawTensor>,
    taken: BTreeSet<String>,
    missing: Vec<String>,
    mismatched: Vec<String>,
    requested: Vec<(String, Vec<usize>)>,
    /// The file's declared model facts (defaults where metadata is absent).
    pub meta: ModelMeta,
    /// BatchNorm epsilon used by [`take_bn`](Self::take_bn) folds; the builder of each part sets
    /// its network's value (1e-5 for MobileNets and the head, 1e-3 for EfficientNet-Lite).
    pub bn_eps: f64,
}

fn meta_err(path: &Path, key: &str, value: &str, expected: &str) -> NnError {
    NnError::Metadata {
        path: path.to_path_buf(),
        key: key.to_string(),
        value: value.to_string(),
        expected: expected.to_string(),
    }
}

fn parse_triple(path: &Path, key: &str, value: &str) -> Result<[f32; 3], NnError> {
    let parts: Vec<f32> = value
        .split(',')
        .map(|s| s.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .map_err(|_| meta_err(path, key, value, "three comma-separated floats r,g,b"))?;
    match parts.as_slice() {
        [r, g, b] if parts.iter().all(|v| v.is_finite()) => Ok([*r, *g, *b]),
        _ => Err(meta_err(
            path,
            key,
            value,
            "three comma-separated finite floats r,g,b",
        )),
    }
}

/// Metadata key of a model's operating threshold ([`ModelMeta::drivable_threshold`]).
pub const THRESHOLD_KEY: &str = "mosts.drivable_threshold";

/// Metadata key of a model's baseline residual ([`ModelMeta::baseline_residual`]).
pub const RESIDUAL_KEY: &str = "mosts.baseline_residual";
/// The largest baseline residual a file may declare (a cosine difference of 1 then moves a logit
/// by 1000: far past saturation).
pub const RESIDUAL_MAX: f32 = 1000.0;

fn parse_meta(
    path: &Path,
    md: Option<&std::collections::HashMap<String, String>>,
) -> Result<ModelMeta, NnError> {
    let mut meta = ModelMeta::default();
    let Some(md) = md else { return Ok(meta) };
    if let Some(v) = md.get("mosts.kind") {
        meta.kind = match v.as_str() {
            "model" => FileKind::Model,
            "backbone" => FileKind::Backbone,
            _ => return Err(meta_err(path, "mosts.kind", v, "model or backbone")),
        };
    }
    if let Some(v) = md.get("mosts.backbone") {
        meta.backbone = BackboneKind::parse(v).ok_or_else(|| {
            meta_err(
                path,
                "mosts.backbone",
                v,
                "mobilenetv3-large, mobilenetv2 or efficientnet-lite0",
            )
        })?;
    }
    if let Some(v) = md.get("mosts.input_size") {
        meta.input_size = match v.trim().parse::<usize>() {
            Ok(n) if n >= 32 && n % 32 == 0 && n <= 4096 => n,
            _ => {
                return Err(meta_err(
                    path,
                    "mosts.input_size",
                    v,
                    "a multiple of 32 in 32..=4096",
                ))
            }
        };
    }
    if let Some(v) = md.get("mosts.mean") {
        meta.mean = parse_triple(path, "mosts.mean", v)?;
    }
    if let Some(v) = md.get("mosts.std") {
        meta.std = parse_triple(path, "mosts.std", v)?;
        if meta.std.iter().any(|s| *s <= 0.0) {
            return Err(meta_err(path, "mosts.std", v, "positive values"));
        }
    }
    if let Some(v) = md.get(THRESHOLD_KEY) {
        meta.drivable_threshold = match v.trim().parse::<f32>() {
            Ok(t) if (0.0..=1.0).contains(&t) => Some(t),
            _ => return Err(meta_err(path, THRESHOLD_KEY, v, "a probability in [0, 1]")),
        };
    }
    if let Some(v) = md.get(RESIDUAL_KEY) {
        meta.baseline_residual = match v.trim().parse::<f32>() {
            Ok(s) if s > 0.0 && s <= RESIDUAL_MAX => Some(s),
            _ => {
                return Err(meta_err(
                    path,
                    RESIDUAL_KEY,
                    v,
                    "a scale in (0, 1000] (remove the key for the network alone)",
                ))
            }
        };
    }
    if let Some(v) = md.get(super::calibrate::INT8_KEY) {
        meta.int8 = Some(super::calibrate::Int8Calibration::parse(path, v)?);
    }
    Ok(meta)
}

impl WeightStore {
    /// Read a safetensors file.
    pub fn load(path: &Path) -> Result<Self, NnError> {
        let bytes = std::fs::read(path).map_err(|source| NnError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_bytes(&bytes, path)
    }

    /// Parse safetensors bytes (`path` names the source in errors).
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self, NnError> {
        let st_err = |e: safetensors::SafeTensorError| NnError::Safetensors {
            path: path.to_path_buf(),
            message: e.to_string(),
        };
        let (_, metadata) = SafeTensors::read_metadata(bytes).map_err(st_err)?;
        let meta = parse_meta(path, metadata.metadata().as_ref())?;
        let st = SafeTensors::deserialize(bytes).map_err(st_err)?;
        let mut tensors = BTreeMap::new();
        for (name, view) in st.iter() {
            if name.ends_with("num_batches_tracked") {
                continue;
            }
            if view.dtype() != Dtype::F32 {
                return Err(NnError::Dtype {
                    path: path.to_path_buf(),
                    name: name.to_string(),
                    dtype: format!("{:?}", view.dtype()),
                });
            }
            let data = view
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            tensors.insert(
                name.to_string(),
                RawTensor {
                    shape: view.shape().to_vec(),
                    data,
                },
            );
        }
        Ok(Self::from_tensors(tensors, meta, path))
    }

    /// Wrap tensors already in memory (tests, synthetic models).
    pub fn from_tensors(
        tensors: BTreeMap<String, RawTensor>,
        meta: ModelMeta,
        path: &Path,
    ) -> Self {
        Self {
            path: path.to_path_buf(),
            tensors,
            taken: BTreeSet::new(),
            missing: Vec::new(),
            mismatched: Vec::new(),
            requested: Vec::new(),
            meta,
            bn_eps: BN_EPS,
        }
    }

    /// The file this store came from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Take tensor `name` with PyTorch shape `shape`. A missing or mis-shaped tensor is recorded for
    /// [`finish`](Self::finish) and zeros of the expected shape are returned, so that construction
    /// can go on and report every problem at once.
    pub fn take(&mut self, name: &str, shape: &[usize]) -> Vec<f32> {
        let count: usize = shape.iter().product();
        self.requested.push((name.to_string(), shape.to_vec()));
        match self.tensors.get(name) {
            None => {
                self.missing.push(name.to_string());
                vec![0.0; count]
            }
            Some(t) if t.shape != shape => {
                self.mismatched
                    .push(format!("{name}: expected {shape:?}, found {:?}", t.shape));
                self.taken.insert(name.to_string());
                vec![0.0; count]
            }
            Some(t) => {
                self.taken.insert(name.to_string());
                t.data.clone()
            }
        }
    }

    /// Take a BatchNorm's four tensors under `prefix` (`prefix.weight`, `.bias`, `.running_mean`,
    /// `.running_var`) with `c` channels.
    pub fn take_bn(&mut self, prefix: &str, c: usize) -> BatchNorm {
        BatchNorm {
            eps: self.bn_eps,
            gamma: self.take(&format!("{prefix}.weight"), &[c]),
            beta: self.take(&format!("{prefix}.bias"), &[c]),
            mean: self.take(&format!("{prefix}.running_mean"), &[c]),
            var: self.take(&format!("{prefix}.running_var"), &[c]),
        }
    }

    /// Every (name, shape) taken so far, in order: the model's expected tensor list.
    pub fn requested(&self) -> &[(String, Vec<usize>)] {
        &self.requested
    }

    /// Report missing, mis-shaped and unused tensors, in that order of precedence.
    pub fn finish(self) -> Result<ModelMeta, NnError> {
        if !self.missing.is_empty() {
            return Err(NnError::MissingTensors {
                path: self.path,
                names: self.missing,
            });
        }
        if !self.mismatched.is_empty() {
            return Err(NnError::ShapeMismatch {
                path: self.path,
                mismatches: self.mismatched,
            });
        }
        let unused: Vec<String> = self
            .tensors
            .keys()
            .filter(|k| !self.taken.contains(*k))
            .cloned()
            .collect();
        if !unused.is_empty() {
            return Err(NnError::UnexpectedTensors {
                path: self.path,
                names: unused,
            });
        }
        Ok(self.meta)
    }
}

/// BatchNorm parameters in eval mode.
#[derive(Debug, Clone, PartialEq)]
pub struct BatchNorm {
    /// Epsilon added to the variance.
    pub eps: f64,
    /// Scale (`weight`).
    pub gamma: Vec<f32>,
    /// Shift (`bias`).
    pub beta: Vec<f32>,
    /// Running mean.
    pub mean: Vec<f32>,
    /// Running variance.
    pub var: Vec<f32>,
}

/// Fold a BatchNorm into the preceding convolution in place. `weight` is in PyTorch layout with
/// output channel outermost (`[cout, ...]`); `bias` is the conv's bias (zeros when it has none).
/// w' = w * gamma / sqrt(var + eps), b' = beta + (b - mean) * gamma / sqrt(var + eps), computed in
/// f64 and rounded once.
pub fn fold_bn(weight: &mut [f32], bias: &mut [f32], bn: &BatchNorm) {
    let cout = bias.len();
    let per_out = weight.len() / cout.max(1);
    for o in 0..cout {
        let scale = bn.gamma[o] as f64 / (bn.var[o] as f64 + bn.eps).sqrt();
        for w in &mut weight[o * per_out..(o + 1) * per_out] {
            *w = (*w as f64 * scale) as f32;
        }
        bias[o] = (bn.beta[o] as f64 + (bias[o] as f64 - bn.mean[o] as f64) * scale) as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn store(names: &[(&str, Vec<usize>)]) -> WeightStore {
        let tensors = names
            .iter()
            .map(|(n, s)| {
                let count = s.iter().product();
                (
                    n.to_string(),
                    RawTensor {
                        shape: s.clone(),
                        data: vec![1.0; count],
                    },
                )
            })
            .collect();
        WeightStore::from_tensors(tensors, ModelMeta::default(), Path::new("m.safetensors"))
    }

    #[test]
    fn reports_missing_mis_shaped_and_unexpected_by_name() {
        let mut s = store(&[("a", vec![2, 3]), ("b", vec![4])]);
        s.take("a", &[2, 3]);
        s.take("zz", &[1]);
        let err = s.finish().expect_err("missing");
        assert!(
            err.to_string().contains("zz") && err.to_string().contains("m.safetensors"),
            "{err}"
        );

        let mut s = store(&[("a", vec![2, 3])]);
        s.take("a", &[3, 2]);
        let err = s.finish().expect_err("mis-shaped").to_string();
        assert!(err.contains("a: expected [3, 2], found [2, 3]"), "{err}");

        let mut s = store(&[("a", vec![2]), ("extra", vec![1])]);
        s.take("a", &[2]);
        let err = s.finish().expect_err("unexpected").to_string();
        assert!(err.contains("extra"), "{err}");
    }

    #[test]
    fn fold_matches_batchnorm_of_conv() {
        // y = gamma * (w x + b - mean) / sqrt(var + eps) + beta for x = 2.
        let mut w = vec![0.5f32, -1.0];
        let mut b = vec![0.1f32, 0.0];
        let bn = BatchNorm {
            eps: BN_EPS,
            gamma: vec![2.0, 0.5],
            beta: vec![0.3, -0.2],
            mean: vec![0.05, 1.0],
            var: vec![0.8, 1.5],
        };
        let expect: Vec<f64> = (0..2)
            .map(|o| {
                let y = [0.5f64, -1.0][o] * 2.0 + [0.1, 0.0][o];
                bn.gamma[o] as f64 * (y - bn.mean[o] as f64) / (bn.var[o] as f64 + BN_EPS).sqrt()
                    + bn.beta[o] as f64
            })
            .collect();
        fold_bn(&mut w, &mut b, &bn);
        for o in 0..2 {
            let got = w[o] as f64 * 2.0 + b[o] as f64;
            assert!((got - expect[o]).abs() < 1e-6, "{got} vs {}", expect[o]);
        }
    }

    #[test]
    fn metadata_parses_and_rejects() {
        let mut md = std::collections::HashMap::new();
        md.insert("mosts.backbone".to_string(), "mobilenetv2".to_string());
        md.insert("mosts.mean".to_string(), "0.485,0.456,0.406".to_string());
        let m = parse_meta(Path::new("f"), Some(&md)).expect("valid");
        assert_eq!(m.backbone, BackboneKind::MobileNetV2);
        assert_eq!(m.mean, [0.485, 0.456, 0.406]);
        md.insert("mosts.input_size".to_string(), "250".to_string());
        let err = parse_meta(Path::new("f"), Some(&md))
            .expect_err("not /32")
            .to_string();
        assert!(
            err.contains("mosts.input_size") && err.contains("250"),
            "{err}"
        );
    }

    #[test]
    fn baseline_residual_metadata() {
        let mut md = std::collections::HashMap::new();
        let parse = |md: &std::collections::HashMap<String, String>| {
            parse_meta(Path::new("m.safetensors"), Some(md)).map(|m| m.baseline_residual)
        };
        assert_eq!(parse(&md).expect("absent"), None);
        md.insert(RESIDUAL_KEY.to_string(), " 12.5".to_string());
        assert_eq!(parse(&md).expect("valid"), Some(12.5));
        for bad in ["0", "-1", "NaN", "inf", "1000.5", "x"] {
            md.insert(RESIDUAL_KEY.to_string(), bad.to_string());
            let err = parse(&md).expect_err(bad).to_string();
            assert!(
                err.contains("m.safetensors") && err.contains(RESIDUAL_KEY) && err.contains(bad),
                "{err}"
            );
        }
    }

    #[test]
    fn drivable_threshold_metadata_and_its_precedence() {
        let mut md = std::collections::HashMap::new();
        assert_eq!(
            parse_meta(Path::new("f"), Some(&md))
                .unwrap()
                .drivable_threshold,
            None
        );
        md.insert(THRESHOLD_KEY.to_string(), "0.25".to_string());
        let m = parse_meta(Path::new("f"), Some(&md)).unwrap();
        assert_eq!(m.drivable_threshold, Some(0.25));
        let mut cfg = crate::nn::NetworkConfig::default();
        assert_eq!(cfg.threshold_for(&m).0, 0.25);
        assert_eq!(cfg.threshold_for(&ModelMeta::default()).0, 0.5);
        cfg.drivable_threshold = Some(0.7);
        assert_eq!(cfg.threshold_for(&m).0, 0.7);
        md.insert(THRESHOLD_KEY.to_string(), "1.5".to_string());
        let err = parse_meta(Path::new("f"), Some(&md))
            .unwrap_err()
            .to_string();
        assert!(err.contains(THRESHOLD_KEY) && err.contains("1.5"), "{err}");
    }
}
