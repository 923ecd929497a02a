//! The MOSTS engine: a backbone and the head with every buffer planned at load.
//!
//! Two modes:
//! * Siamese, as in the paper: [`Engine::forward`] runs the backbone and reference embedding on the
//!   reference, then the query branch.
//! * Cached: [`Engine::set_reference`] (or [`Engine::set_references`] for several) computes the
//!   pooled 1024-vector once; [`Engine::forward_query`] runs only the query branch.
//!
//! Inputs are NHWC (interleaved RGB) float32 images of `input_size^2 * 3` values already in the
//! model's normalisation ([`Engine::prepare_rgb8`] makes one from 8-bit RGB of any size). The
//! output is `input_size^2` probabilities, row-major.

use std::path::Path;

use super::backbone::BackboneDesc;
use super::features::{Features, Shape};
use super::head::{Head, EMBED_DIM};
use super::ops::{self, Ctx};
use super::weights::{FileKind, ModelMeta, WeightStore};
use super::{EngineOptions, NnError};
use crate::kernels::pool::{self, ThreadPool};

/// The network with its buffers.
#[derive(Debug, Clone)]
pub struct Engine {
    meta: ModelMeta,
    features: Features,
    /// A second backbone plan for the reference branch, present with 2+ threads: the Siamese
    /// forward then runs the reference and query backbones concurrently.
    features_ref: Option<Features>,
    head: Head,
    refs: Vec<f32>,
    /// The references' average-pooled stride-32 backbone features (`raw_c` each), kept only for a
    /// model with a baseline residual.
    raw_refs: Vec<f32>,
    raw_c: usize,
    n_refs: usize,
    max_refs: usize,
    prob: Vec<f32>,
    ctx: Ctx,
    threads: usize,
    /// The intra-op workers (`threads - 1`), started once here.
    pool: ThreadPool,
    precision: super::Precision,
    int8_layers: usize,
}

impl Engine {
    /// Load a MOSTS model file with default options.
    pub fn load(path: &Path) -> Result<Self, NnError> {
        Self::load_with(path, &EngineOptions::default())
    }

    /// Load a MOSTS model file.
    pub fn load_with(path: &Path, options: &EngineOptions) -> Result<Self, NnError> {
        Self::from_store(WeightStore::load(path)?, options)
    }

    /// Build from tensors already read.
    pub fn from_store(mut ws: WeightStore, options: &EngineOptions) -> Result<Self, NnError> {
        // `auto` is the process-wide choice, which honours `MOSTS_KERNELS`.
        let kernels = match options.kernels {
            super::KernelChoice::Auto => crate::kernels::best(),
            k => crate::kernels::select(k.name()).map_err(|e| NnError::KernelsUnavailable {
                requested: k.name().to_string(),
                available: e.to_string(),
            })?,
        };
        let max_references = options.max_references;
        let meta = ws.meta.clone();
        if meta.kind != FileKind::Model {
            return Err(NnError::Metadata {
                path: ws.path().to_path_buf(),
                key: "mosts.kind".into(),
                value: "backbone".into(),
                expected: "a whole MOSTS model (model)".into(),
            });
        }
        let desc = BackboneDesc::load(&mut ws, meta.backbone, "encode.");
        let mut features = Features::new(desc, meta.input_size);
        let mut head = Head::load(&mut ws, features.feature_shapes(), meta.input_size);
        let path = ws.path().to_path_buf();
        ws.finish()?;
        let int8_layers = match options.precision {
            super::Precision::Fp32 => 0,
            super::Precision::Int8 => {
                let Some(cal) = &meta.int8 else {
                    return Err(NnError::NotCalibrated { path });
                };
                let convs = features
                    .desc
                    .convs_mut()
                    .into_iter()
                    .chain(head.convs_mut());
                let report = super::calibrate::apply(&path, cal, convs)?;
                if !report.uncalibrated.is_empty() {
                    log::warn!(
                        "{}: {} layer(s) int8 could run have no calibrated range and stay fp32: {}",
                        path.display(),
                        report.uncalibrated.len(),
                        report.uncalibrated.join(", ")
                    );
                }
                report.int8.len()
            }
        };
        let features_ref = (options.threads >= 2).then(|| features.clone());
        let max_refs = max_references.max(1);
        let raw_c = if meta.baseline_residual.is_some() {
            features.feature_shapes()[3].c
        } else {
            0
        };
        let threads = options.threads.clamp(1, super::MAX_THREADS);
        let pool =
            ThreadPool::new(threads).map_err(|source| NnError::Threads { threads, source })?;
        Ok(Self {
            prob: vec![0.0; meta.input_size * meta.input_size],
            meta,
            features,
            features_ref,
            head,
            refs: vec![0.0; max_refs * EMBED_DIM],
            raw_refs: vec![0.0; max_refs * raw_c],
            raw_c,
            n_refs: 0,
            max_refs,
            ctx: Ctx {
                kernels,
                gemm: options.gemm,
                threads,
                par_min_macs: par_min_macs(),
            },
            threads,
            pool,
            precision: options.precision,
            int8_layers,
        })
    }

    /// The layer arithmetic the engine was built with.
    pub fn precision(&self) -> super::Precision {
        self.precision
    }

    /// How many layers run in int8 (0 in fp32).
    pub fn int8_layers(&self) -> usize {
        self.int8_layers
    }

    /// The model facts (backbone, input size, normalisation).
    pub fn meta(&self) -> &ModelMeta {
        &self.meta
    }

    /// The kernel set in use (`scalar`, `avx2`, `avx2-vnni`, `avx512`, `avx512-vnni`).
    pub fn kernels_name(&self) -> &'static str {
        self.ctx.kernels.name()
    }

    /// The GEMM backend in use.
    pub fn gemm(&self) -> super::GemmChoice {
        self.ctx.gemm
    }

    /// Intra-op threads.
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Input side in pixels.
    pub fn input_size(&self) -> usize {
        self.meta.input_size
    }

    fn check_input(&self, what: &str, x: &[f32]) -> Result<(), NnError> {
        let n = self.meta.input_size;
        if x.len() != n * n * 3 {
            return Err(NnError::InputShape {
                what: what.into(),
                found: vec![x.len()],
                expected: vec![n, n, 3],
            });
        }
        Ok(())
    }

    /// Run the backbone alone on an input (features readable with [`feature`](Self::feature)).
    pub fn forward_backbone(&mut self, x: &[f32]) -> Result<(), NnError> {
        self.check_input("image", x)?;
        let (features, ctx) = (&mut self.features, &self.ctx);
        self.pool.install(|| features.forward(ctx, x))
    }

    /// The pooled reference embedding of `reference` into `out` (`EMBED_DIM` floats).
    pub fn reference_embedding(
        &mut self,
        reference: &[f32],
        out: &mut [f32],
    ) -> Result<(), NnError> {
        self.check_input("reference", reference)?;
        let (features, head, ctx) = (&mut self.features, &mut self.head, &self.ctx);
        self.pool.install(|| {
            features.forward(ctx, reference)?;
            head.reference_embedding(ctx, features.feature(3).0, out)
        })
    }

    /// Cache one reference (replaces any others).
    pub fn set_reference(&mut self, reference: &[f32]) -> Result<(), NnError> {
        self.set_references(&[reference])
    }

    /// Cache several references (at most `max_references` from load); the query is then compared
    /// with each and the per-pixel maximum similarity is used.
    pub fn set_references(&mut self, references: &[&[f32]]) -> Result<(), NnError> {
        if references.is_empty() || references.len() > self.max_refs {
            return Err(NnError::InputShape {
                what: "references".into(),
                found: vec![references.len()],
                expected: vec![self.max_refs],
            });
        }
        let mut r = std::mem::take(&mut self.refs);
        let c = self.raw_c;
        let result = references.iter().enumerate().try_for_each(|(i, x)| {
            self.reference_embedding(x, &mut r[i * EMBED_DIM..(i + 1) * EMBED_DIM])?;
            // The backbone still holds the reference's features.
            let (f4, s4) = self.features.feature(3);
            ops::global_avg(
                f4,
                s4.npix(),
                s4.c,
                c,
                &mut self.raw_refs[i * c..(i + 1) * c],
            );
            Ok(())
        });
        self.refs = r;
        self.n_refs = if result.is_ok() { references.len() } else { 0 };
        result
    }

    /// Cache pooled reference embeddings computed elsewhere (each `EMBED_DIM` floats). A model
    /// with a baseline residual also needs each reference's backbone features, which an embedding
    /// does not carry: it refuses ([`NnError::NeedsReferenceImage`]); use
    /// [`set_references`](Self::set_references).
    pub fn set_reference_embeddings(&mut self, embeddings: &[&[f32]]) -> Result<(), NnError> {
        if self.raw_c > 0 {
            return Err(NnError::NeedsReferenceImage);
        }
        if embeddings.is_empty() || embeddings.len() > self.max_refs {
            return Err(NnError::InputShape {
                what: "reference embeddings".into(),
                found: vec![embeddings.len()],
                expected: vec![self.max_refs],
            });
        }
        for (i, e) in embeddings.iter().enumerate() {
            if e.len() != EMBED_DIM {
                return Err(NnError::InputShape {
                    what: "reference embedding".into(),
                    found: vec![e.len()],
                    expected: vec![EMBED_DIM],
                });
            }
            self.refs[i * EMBED_DIM..(i + 1) * EMBED_DIM].copy_from_slice(e);
        }
        self.n_refs = embeddings.len();
        Ok(())
    }

    /// The cached pooled reference embeddings.
    pub fn reference_embeddings(&self) -> impl Iterator<Item = &[f32]> {
        self.refs[..self.n_refs * EMBED_DIM].chunks_exact(EMBED_DIM)
    }

    /// Query-only forward against the cached references; returns the probability map.
    pub fn forward_query(&mut self, query: &[f32]) -> Result<&[f32], NnError> {
        self.check_input("query", query)?;
        if self.n_refs == 0 {
            return Err(NnError::NoReference);
        }
        let (features, head, ctx) = (&mut self.features, &mut self.head, &self.ctx);
        let (refs, prob) = (&self.refs[..self.n_refs * EMBED_DIM], &mut self.prob);
        let raw_refs = &self.raw_refs[..self.n_refs * self.raw_c];
        self.pool.install(|| {
            features.forward(ctx, query)?;
            let feats = [0, 1, 2, 3].map(|i| features.feature(i).0);
            head.forward(ctx, feats, refs, raw_refs, prob)
        })?;
        Ok(&self.prob)
    }

    /// The paper's Siamese forward: reference and query each call. Replaces cached references.
    /// With 2+ threads the query backbone and the reference branch (backbone and embedding) run
    /// concurrently on the two halves of the pool, then the head uses all threads.
    pub fn forward(&mut self, query: &[f32], reference: &[f32]) -> Result<&[f32], NnError> {
        self.check_input("query", query)?;
        self.check_input("reference", reference)?;
        let Some(features_ref) = self.features_ref.as_mut() else {
            self.set_reference(reference)?;
            return self.forward_query(query);
        };
        let half_a = Ctx {
            threads: (self.ctx.threads / 2).max(1),
            ..self.ctx
        };
        let half_b = Ctx {
            threads: (self.ctx.threads - self.ctx.threads / 2).max(1),
            ..self.ctx
        };
        let (fq, head, ctx) = (&mut self.features, &mut self.head, &self.ctx);
        let (refs, prob) = (&mut self.refs[..EMBED_DIM], &mut self.prob);
        let raw_refs = &mut self.raw_refs[..self.raw_c];
        self.n_refs = 0;
        self.pool.install(|| {
            let (rq, rr) = pool::join(
                || fq.forward(&half_a, query),
                || {
                    features_ref.forward(&half_b, reference)?;
                    let (f4, s4) = features_ref.feature(3);
                    ops::global_avg(f4, s4.npix(), s4.c, raw_refs.len(), raw_refs);
                    head.reference_embedding(&half_b, f4, refs)
                },
            );
            rq?;
            rr?;
            let feats = [0, 1, 2, 3].map(|i| fq.feature(i).0);
            head.forward(ctx, feats, refs, raw_refs, prob)
        })?;
        self.n_refs = 1;
        Ok(&self.prob)
    }

    /// The similarity map of the last query forward (stride-32 grid, row-major; the maximum over
    /// the cached references).
    pub fn similarity(&self) -> &[f32] {
        self.head.similarity()
    }

    /// The last probability map.
    pub fn probabilities(&self) -> &[f32] {
        &self.prob
    }

    /// Backbone feature `i` (stride 4, 8, 16, 32) of the last image run, NHWC, with its shape.
    pub fn feature(&self, i: usize) -> (&[f32], Shape) {
        self.features.feature(i)
    }

    /// Convert 8-bit interleaved RGB of any size (`width x height`) to a network input: bilinear
    /// resize (align_corners = false, no antialiasing) to `input_size`, /255, then the model's mean
    /// and std. `out` must hold `input_size^2 * 3` floats.
    pub fn prepare_rgb8(
        &self,
        rgb: &[u8],
        width: usize,
        height: usize,
        out: &mut [f32],
    ) -> Result<(), NnError> {
        if rgb.len() != width * height * 3 || width == 0 || height == 0 {
            return Err(NnError::InputShape {
                what: "rgb8 image".into(),
                found: vec![rgb.len()],
                expected: vec![height, width, 3],
            });
        }
        self.check_input("prepared image", out)?;
        let n = self.meta.input_size;
        let (mean, std) = (self.meta.mean, self.meta.std);
        for oy in 0..n {
            let (y0, y1, wy0, wy1) = ops::bilinear_taps(height, n, oy);
            for ox in 0..n {
                let (x0, x1, wx0, wx1) = ops::bilinear_taps(width, n, ox);
                for c in 0..3 {
                    let px = |y: usize, x: usize| rgb[(y * width + x) * 3 + c] as f32 / 255.0;
                    let v = wy0 * (wx0 * px(y0, x0) + wx1 * px(y0, x1))
                        + wy1 * (wx0 * px(y1, x0) + wx1 * px(y1, x1));
                    out[(oy * n + ox) * 3 + c] = (v - mean[c]) / std[c];
                }
            }
        }
        Ok(())
    }
}

impl Drop for Engine {
    fn drop(&mut self) {
        if super::profile::enabled() {
            eprint!("{}", super::profile::report());
        }
    }
}

/// The smallest layer (multiply-accumulates) split over the pool: `MOSTS_PAR_MIN_MACS` if set
/// to a number (for tuning on a target machine), else [`ops::POOL_MIN_MACS`]. Read at build.
fn par_min_macs() -> usize {
    match std::env::var("MOSTS_PAR_MIN_MACS").map(|v| v.trim().parse::<usize>()) {
        Ok(Ok(n)) => n,
        Ok(Err(e)) => {
            log::warn!("MOSTS_PAR_MIN_MACS: {e}; using {}", ops::POOL_MIN_MACS);
            ops::POOL_MIN_MACS
        }
        Err(_) => ops::POOL_MIN_MACS,
    }
}

/// Convert a planar CHW image (`3 x n x n`, as in the PyTorch fixtures) to NHWC.
pub fn chw_to_hwc(chw: &[f32], c: usize, h: usize, w: usize) -> Vec<f32> {
    let mut out = vec![0.0; chw.len()];
    for ch in 0..c {
        for p in 0..h * w {
            out[p * c + ch] = chw[ch * h * w + p];
        }
    }
    out
}

/// The (name, PyTorch shape) list of every tensor a MOSTS model with `meta`'s backbone and input
/// size reads, in load order (for writers of model files and for synthetic models).
pub fn expected_tensors(meta: &ModelMeta) -> Vec<(String, Vec<usize>)> {
    let mut ws =
        WeightStore::from_tensors(Default::default(), meta.clone(), Path::new("<expected>"));
    let desc = BackboneDesc::load(&mut ws, meta.backbone, "encode.");
    let features = Features::new(desc, meta.input_size);
    Head::load(&mut ws, features.feature_shapes(), meta.input_size);
    ws.requested().to_vec()
}

/// A model with random weights in the style of the parity fixture (conv weights N(0, 1.5 / fan_in),
/// Linear N(0, 1 / fan_in), BN gamma N(1, 0.25^2), beta and mean N(0, 0.1^2), var U[0.5, 2]),
/// seeded; for tests and benches that must run without the shared fixture.
pub fn random_store(meta: &ModelMeta, seed: u64) -> WeightStore {
    let mut rng = crate::util::rng::Rng::new(seed);
    let mut tensors = std::collections::BTreeMap::new();
    for (name, shape) in expected_tensors(meta) {
        let data = random_tensor(&name, &shape, &mut rng);
        tensors.insert(name, super::weights::RawTensor { shape, data });
    }
    WeightStore::from_tensors(tensors, meta.clone(), Path::new("<random>"))
}

/// Random values for one tensor named as in a checkpoint: BN running variance in [0.5, 2),
/// running means and biases small, BN scales near 1, weights scaled by their fan-in (He-like), so
/// activations stay finite through a whole random network (tests, benches, parity-style fixtures).
pub fn random_tensor(name: &str, shape: &[usize], rng: &mut crate::util::rng::Rng) -> Vec<f32> {
    let count: usize = shape.iter().product();
    let fan_in: usize = shape.iter().skip(1).product::<usize>().max(1);
    (0..count)
        .map(|_| {
            if name.ends_with("running_var") {
                rng.range_f32(0.5, 2.0)
            } else if name.ends_with("running_mean") || (shape.len() == 1 && name.ends_with("bias"))
            {
                0.1 * rng.normal()
            } else if shape.len() == 1 {
                1.0 + 0.25 * rng.normal()
            } else if shape.len() == 2 {
                rng.normal() / (fan_in as f32).sqrt()
            } else {
                rng.normal() * (1.5 / fan_in as f32).sqrt()
            }
        })
        .collect()
}
