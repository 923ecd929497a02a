//! The training-free baseline: does the query look like the reference in an ImageNet backbone's
//! feature space?
//!
//! Per query position, the cosine similarity between the query's backbone feature vector and the
//! reference's feature map average-pooled to one vector (the same comparison the MOSTS head makes,
//! on raw backbone features instead of learned embeddings), upsampled bilinearly
//! (align_corners = false) from the feature grid to the output size, then thresholded:
//! * [`BaselineFeatures`]: the stride-32 map (960 or 1280 channels, 8x8 at 256 px), the stride-16
//!   map (112 or 96 channels, 16x16), or the mean of both upsampled maps;
//! * [`ThresholdRule`]: a fixed cosine value, Otsu's threshold of each image's similarity map, or
//!   each map's mean.
//!
//! It needs only a backbone: a backbone file (`mosts.kind = backbone`, names without prefix, as
//! `deploy/fetch-backbones.sh` writes) or a whole MOSTS model (its `encode.` backbone; the head
//! is read and checked, then ignored). Inputs are prepared as the engine does (bilinear resize to
//! the input size, /255, the file's mean and std).

use std::path::Path;

use crate::nn::backbone::BackboneDesc;
use crate::nn::features::{Features, Shape};
use crate::nn::head::Head;
use crate::nn::ops::{bilinear_taps, cosine_map, global_avg, Ctx, PAR_MIN_MACS};
use crate::nn::weights::{FileKind, ModelMeta, WeightStore};
use crate::nn::{GemmChoice, NnError};

use super::predictor::resize_map;
use super::EvalError;

/// Epsilon of the cosine similarity (PyTorch's `CosineSimilarity` default, as in the head).
const COS_EPS: f32 = 1e-8;
/// Bins of the Otsu histogram.
const OTSU_BINS: usize = 256;

/// Which backbone features are compared.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BaselineFeatures {
    /// The stride-32 map (the one the MOSTS head embeds).
    #[default]
    Stride32,
    /// The stride-16 map.
    Stride16,
    /// The mean of the two upsampled similarity maps.
    Both,
}

impl std::str::FromStr for BaselineFeatures {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "s32" | "stride32" => Ok(Self::Stride32),
            "s16" | "stride16" => Ok(Self::Stride16),
            "both" => Ok(Self::Both),
            _ => Err(format!(
                "unknown baseline features {s:?}: expected s32, s16 or both"
            )),
        }
    }
}

impl std::fmt::Display for BaselineFeatures {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Stride32 => "s32",
            Self::Stride16 => "s16",
            Self::Both => "both",
        })
    }
}

/// How the similarity map becomes a decision.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ThresholdRule {
    /// Target where the cosine similarity is at least this value.
    Fixed(f32),
    /// Otsu's threshold of each image's upsampled similarity map (256-bin histogram between its
    /// minimum and maximum).
    Otsu,
    /// Each map's mean.
    Mean,
}

impl Default for ThresholdRule {
    /// The mean of each map: on the ambientCG hold-out set it scored as well as Otsu on Voronoi
    /// collages and better on Perlin ones, and a fixed value tuned on other classes did not carry
    /// over to Perlin collages (figures in the README).
    fn default() -> Self {
        Self::Mean
    }
}

impl std::str::FromStr for ThresholdRule {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "otsu" => Ok(Self::Otsu),
            "mean" => Ok(Self::Mean),
            v => match v.parse::<f32>() {
                Ok(t) if (-1.0..=1.0).contains(&t) => Ok(Self::Fixed(t)),
                _ => Err(format!(
                    "unknown threshold {s:?}: expected otsu, mean or a cosine value in [-1, 1]"
                )),
            },
        }
    }
}

impl std::fmt::Display for ThresholdRule {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Fixed(t) => write!(f, "{t}"),
            Self::Otsu => f.write_str("otsu"),
            Self::Mean => f.write_str("mean"),
        }
    }
}

/// Options of the baseline.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BaselineConfig {
    /// Which features are compared.
    pub features: BaselineFeatures,
    /// How the map is thresholded.
    pub threshold: ThresholdRule,
}

/// The baseline with its backbone and buffers.
#[derive(Debug, Clone)]
pub struct Baseline {
    cfg: BaselineConfig,
    meta: ModelMeta,
    source: String,
    features: Features,
    ctx: Ctx,
    input: Vec<f32>,
    /// Pooled reference vectors of the stride-16 and stride-32 maps.
    refs: [Vec<f32>; 2],
    has_reference: bool,
    /// Similarity maps on the feature grids.
    cos: [Vec<f32>; 2],
    /// Scratch for the second upsampled map.
    scratch: Vec<f32>,
}

impl Baseline {
    /// Load a backbone or MOSTS model file.
    pub fn load(path: &Path, cfg: BaselineConfig, threads: usize) -> Result<Self, EvalError> {
        Self::from_store(WeightStore::load(path)?, cfg, threads)
    }

    /// Build from tensors already read (a backbone store or a whole model store).
    pub fn from_store(
        mut ws: WeightStore,
        cfg: BaselineConfig,
        threads: usize,
    ) -> Result<Self, EvalError> {
        let meta = ws.meta.clone();
        let source = ws.path().display().to_string();
        let prefix = match meta.kind {
            FileKind::Backbone => "",
            FileKind::Model => "encode.",
        };
        let desc = BackboneDesc::load(&mut ws, meta.backbone, prefix);
        let features = Features::new(desc, meta.input_size);
        if meta.kind == FileKind::Model {
            Head::load(&mut ws, features.feature_shapes(), meta.input_size);
        }
        match ws.finish() {
            Ok(_) => {}
            // ImageNet checkpoints may keep their classifier; the baseline does not need it.
            Err(NnError::UnexpectedTensors { names, .. })
                if names
                    .iter()
                    .all(|n| n.starts_with("classifier.") || n.starts_with("_fc.")) => {}
            Err(e) => return Err(e.into()),
        }
        let shapes = features.feature_shapes();
        let n = meta.input_size;
        Ok(Self {
            cfg,
            source,
            ctx: Ctx {
                kernels: crate::kernels::best(),
                gemm: GemmChoice::Kernels,
                threads: threads.clamp(1, crate::nn::MAX_THREADS),
                par_min_macs: PAR_MIN_MACS,
            },
            input: vec![0.0; n * n * 3],
            refs: [vec![0.0; shapes[2].c], vec![0.0; shapes[3].c]],
            has_reference: false,
            cos: [vec![0.0; shapes[2].npix()], vec![0.0; shapes[3].npix()]],
            scratch: Vec::new(),
            features,
            meta,
        })
    }

    /// What reports call it: backbone, features, threshold and file.
    pub fn name(&self) -> String {
        format!(
            "baseline {} features={} threshold={} ({})",
            self.meta.backbone.name(),
            self.cfg.features,
            self.cfg.threshold,
            self.source
        )
    }

    /// The options.
    pub fn config(&self) -> BaselineConfig {
        self.cfg
    }

    /// The backbone file's facts.
    pub fn meta(&self) -> &ModelMeta {
        &self.meta
    }

    fn taps(&self) -> &'static [usize] {
        match self.cfg.features {
            BaselineFeatures::Stride32 => &[1],
            BaselineFeatures::Stride16 => &[0],
            BaselineFeatures::Both => &[0, 1],
        }
    }

    fn run_backbone(&mut self, rgb: &[u8], width: usize, height: usize) -> Result<(), EvalError> {
        prepare_rgb8(&self.meta, rgb, width, height, &mut self.input)?;
        self.features.forward(&self.ctx, &self.input)?;
        Ok(())
    }

    /// Compute the pooled reference vectors of an RGB8 image.
    pub fn set_reference(
        &mut self,
        rgb: &[u8],
        width: usize,
        height: usize,
    ) -> Result<(), EvalError> {
        self.has_reference = false;
        self.run_backbone(rgb, width, height)?;
        for (slot, tap) in [(0usize, 2usize), (1, 3)] {
            let (f, s): (&[f32], Shape) = self.features.feature(tap);
            global_avg(f, s.npix(), s.c, s.c, &mut self.refs[slot]);
        }
        self.has_reference = true;
        Ok(())
    }

    /// The similarity map of a query (RGB8) against the reference, upsampled to `out_w x out_h`
    /// (the mean of both maps with [`BaselineFeatures::Both`]).
    pub fn similarity(
        &mut self,
        rgb: &[u8],
        width: usize,
        height: usize,
        out_w: usize,
        out_h: usize,
        out: &mut [f32],
    ) -> Result<(), EvalError> {
        if !self.has_reference {
            return Err(NnError::NoReference.into());
        }
        self.run_backbone(rgb, width, height)?;
        let taps = self.taps();
        for &slot in taps {
            let (f, s) = self.features.feature(2 + slot);
            cosine_map(
                f,
                s.npix(),
                s.c,
                &self.refs[slot],
                COS_EPS,
                &mut self.cos[slot],
            );
        }
        let grid = |slot: usize| self.features.feature(2 + slot).1;
        let s0 = grid(taps[0]);
        resize_map(&self.cos[taps[0]], s0.w, s0.h, out, out_w, out_h);
        if taps.len() == 2 {
            let s1 = grid(taps[1]);
            self.scratch.resize(out_w * out_h, 0.0);
            resize_map(
                &self.cos[taps[1]],
                s1.w,
                s1.h,
                &mut self.scratch,
                out_w,
                out_h,
            );
            for (o, v) in out.iter_mut().zip(&self.scratch) {
                *o = 0.5 * (*o + v);
            }
        }
        Ok(())
    }

    /// Predict a query: 1 where the similarity reaches the threshold, else 0.
    pub fn predict(
        &mut self,
        rgb: &[u8],
        width: usize,
        height: usize,
        out_w: usize,
        out_h: usize,
        out: &mut [f32],
    ) -> Result<(), EvalError> {
        self.similarity(rgb, width, height, out_w, out_h, out)?;
        let t = match self.cfg.threshold {
            ThresholdRule::Fixed(t) => t,
            ThresholdRule::Otsu => otsu_threshold(out),
            ThresholdRule::Mean => {
                out.iter().map(|&v| v as f64).sum::<f64>() as f32 / out.len().max(1) as f32
            }
        };
        for v in out.iter_mut() {
            *v = if *v >= t { 1.0 } else { 0.0 };
        }
        Ok(())
    }
}

/// Otsu's threshold of `values`: the bin edge of a 256-bin histogram over [min, max] that
/// maximises the between-class variance; a value `v >= t` is in the upper class. A constant map
/// gives its value (everything in the upper class).
pub fn otsu_threshold(values: &[f32]) -> f32 {
    let (lo, hi) = values
        .iter()
        .filter(|v| v.is_finite())
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    // Also catches an empty or all-NaN map (lo = +inf, hi = -inf).
    if hi - lo <= 1e-12 || !(lo.is_finite() && hi.is_finite()) {
        return if lo.is_finite() { lo } else { 0.0 };
    }
    let width = (hi - lo) / OTSU_BINS as f32;
    let mut hist = [0u64; OTSU_BINS];
    for &v in values.iter().filter(|v| v.is_finite()) {
        let b = (((v - lo) / width) as usize).min(OTSU_BINS - 1);
        hist[b] += 1;
    }
    let total: u64 = hist.iter().sum();
    let sum_all: f64 = hist
        .iter()
        .enumerate()
        .map(|(i, &c)| i as f64 * c as f64)
        .sum();
    let (mut w0, mut sum0) = (0u64, 0f64);
    let (mut best, mut best_k) = (-1.0f64, 0usize);
    for (k, &c) in hist.iter().enumerate().take(OTSU_BINS - 1) {
        w0 += c;
        sum0 += k as f64 * c as f64;
        let w1 = total - w0;
        if w0 == 0 || w1 == 0 {
            continue;
        }
        let m0 = sum0 / w0 as f64;
        let m1 = (sum_all - sum0) / w1 as f64;
        let between = w0 as f64 * w1 as f64 * (m0 - m1) * (m0 - m1);
        if between > best {
            best = between;
            best_k = k;
        }
    }
    lo + (best_k + 1) as f32 * width
}

/// The engine's input preparation ([`crate::nn::Engine::prepare_rgb8`]) for a backbone without
/// an engine: bilinear resize (align_corners = false) to the input size, /255, mean and std.
fn prepare_rgb8(
    meta: &ModelMeta,
    rgb: &[u8],
    width: usize,
    height: usize,
    out: &mut [f32],
) -> Result<(), NnError> {
    let n = meta.input_size;
    if rgb.len() != width * height * 3 || width == 0 || height == 0 {
        return Err(NnError::InputShape {
            what: "rgb8 image".into(),
            found: vec![rgb.len()],
            expected: vec![height, width, 3],
        });
    }
    if out.len() != n * n * 3 {
        return Err(NnError::InputShape {
            what: "prepared image".into(),
            found: vec![out.len()],
            expected: vec![n, n, 3],
        });
    }
    for oy in 0..n {
        let (y0, y1, wy0, wy1) = bilinear_taps(height, n, oy);
        for ox in 0..n {
            let (x0, x1, wx0, wx1) = bilinear_taps(width, n, ox);
            for c in 0..3 {
                let px = |y: usize, x: usize| rgb[(y * width + x) * 3 + c] as f32 / 255.0;
                let v = wy0 * (wx0 * px(y0, x0) + wx1 * px(y0, x1))
                    + wy1 * (wx0 * px(y1, x0) + wx1 * px(y1, x1));
                out[(oy * n + ox) * 3 + c] = (v - meta.mean[c]) / meta.std[c];
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn otsu_splits_two_modes() {
        let mut v = vec![0.1f32; 60];
        v.extend(std::iter::repeat_n(0.9f32, 40));
        let t = otsu_threshold(&v);
        assert!(t > 0.1 && t <= 0.9, "threshold {t}");
        assert_eq!(v.iter().filter(|&&x| x >= t).count(), 40);
        assert_eq!(otsu_threshold(&[0.3; 5]), 0.3);
    }

    #[test]
    fn rules_parse() {
        assert_eq!("otsu".parse::<ThresholdRule>(), Ok(ThresholdRule::Otsu));
        assert_eq!(
            "0.7".parse::<ThresholdRule>(),
            Ok(ThresholdRule::Fixed(0.7))
        );
        assert!("2".parse::<ThresholdRule>().is_err());
        assert_eq!(
            "s16".parse::<BaselineFeatures>(),
            Ok(BaselineFeatures::Stride16)
        );
        assert!("s8".parse::<BaselineFeatures>().is_err());
    }
}
