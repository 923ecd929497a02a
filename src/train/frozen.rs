//! The frozen backbone and the per-sample data path of the trainer: a collage (query, reference,
//! label) drawn from a seeded stream, normalised like `nn::Engine::prepare_rgb8` (RGB / 255, then
//! the backbone's mean and std), and both images run through the engine's backbone
//! (`nn::features::Features`, eval mode, no gradients). Each worker thread owns one generator,
//! one backbone plan and its buffers.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::augment::{View, ViewTables};
use super::collage::{Collage, CollageGenerator, MAX_TEXTURES};
use super::dataset::{RgbImage, TextureSet};
use super::featspace::{blend_sample, FeatureBank};
use super::metrics::EvalSampler;
use super::trainer::TrainError;
use crate::nn::backbone::{expected_backbone_tensors, BackboneDesc};
use crate::nn::features::{Features, Shape};
use crate::nn::ops::Ctx;
use crate::nn::weights::{BackboneKind, FileKind, ModelMeta, RawTensor, WeightStore};
use crate::nn::NnError;
use crate::util::rng::Rng;

/// A backbone's tensors (its own names, no prefix) and normalisation.
#[derive(Debug, Clone)]
pub struct BackboneWeights {
    /// Which network.
    pub kind: BackboneKind,
    /// Tensors by name.
    pub tensors: BTreeMap<String, RawTensor>,
    /// Mean after /255 (zeros when the file declares none).
    pub mean: [f32; 3],
    /// Std after the mean (ones when none).
    pub std: [f32; 3],
    /// Where the tensors came from (`random:<seed>` for random weights).
    pub source: String,
}

impl BackboneWeights {
    /// Read a backbone file (`mosts convert` output with `mosts.kind = backbone`) or the backbone
    /// part of a whole model file (`mosts.kind = model`, tensors under `encode.`, e.g. the
    /// committed default model).
    pub fn load(kind: BackboneKind, path: &Path) -> Result<Self, NnError> {
        let mut ws = WeightStore::load(path)?;
        let prefix = match ws.meta.kind {
            FileKind::Model => "encode.",
            FileKind::Backbone => "",
        };
        let mut tensors = BTreeMap::new();
        for (name, shape) in expected_backbone_tensors(kind, "") {
            let data = ws.take(&format!("{prefix}{name}"), &shape);
            tensors.insert(name, RawTensor { shape, data });
        }
        // Report missing or mis-shaped tensors (the store collects them); tensors the backbone
        // does not read (an ImageNet classifier) are fine.
        let meta = ws.meta.clone();
        match ws.finish() {
            Ok(_) | Err(NnError::UnexpectedTensors { .. }) => {}
            Err(e) => return Err(e),
        }
        if meta.backbone != kind {
            return Err(NnError::Metadata {
                path: path.to_path_buf(),
                key: "mosts.backbone".into(),
                value: meta.backbone.name().into(),
                expected: kind.name().into(),
            });
        }
        Ok(Self {
            kind,
            tensors,
            mean: meta.mean,
            std: meta.std,
            source: path.display().to_string(),
        })
    }

    /// Random weights in the style of `nn::model::random_store` (for tests and MobileNetV3, which
    /// has no registry ImageNet weights), no normalisation.
    pub fn random(kind: BackboneKind, seed: u64) -> Self {
        let mut rng = Rng::new(seed);
        let mut tensors = BTreeMap::new();
        for (name, shape) in expected_backbone_tensors(kind, "") {
            let data = crate::nn::model::random_tensor(&name, &shape, &mut rng);
            tensors.insert(name, RawTensor { shape, data });
        }
        Self {
            kind,
            tensors,
            mean: [0.0; 3],
            std: [1.0; 3],
            source: format!("random:{seed}"),
        }
    }

    /// The engine's plan of this backbone for a square `size` input.
    pub fn features(&self, size: usize) -> Result<Features, NnError> {
        let meta = ModelMeta {
            backbone: self.kind,
            input_size: size,
            ..ModelMeta::default()
        };
        let mut ws =
            WeightStore::from_tensors(self.tensors.clone(), meta, &PathBuf::from(&self.source));
        let desc = BackboneDesc::load(&mut ws, self.kind, "");
        ws.finish()?;
        Ok(Features::new(desc, size))
    }
}

/// Where one sample's outputs go: the four query features, the reference stride-32 feature and
/// the label.
pub struct SampleOut<'a> {
    /// Query features (stride 4, 8, 16, 32), NHWC.
    pub query: [&'a mut [f32]; 4],
    /// Reference stride-32 feature.
    pub reference: &'a mut [f32],
    /// Label, one byte per pixel.
    pub label: &'a mut [u8],
}

/// One data + backbone worker.
#[derive(Debug, Clone)]
pub struct Worker {
    generator: CollageGenerator,
    collage: Collage,
    features: Features,
    input: Vec<f32>,
    mean: [f32; 3],
    std: [f32; 3],
    /// Single views (feature bank) and feature-space blending scratch.
    view_tables: ViewTables,
    view_rgb: Vec<u8>,
    weights: Vec<f32>,
    /// Seconds spent making collages.
    pub data_s: f64,
    /// Seconds spent in the backbone.
    pub backbone_s: f64,
}

impl Worker {
    /// A worker for `generator`'s size with the backbone plan `features`.
    pub fn new(generator: CollageGenerator, features: Features, weights: &BackboneWeights) -> Self {
        let n = generator.config().size;
        Self {
            generator,
            collage: Collage::default(),
            features,
            input: vec![0.0; n * n * 3],
            mean: weights.mean,
            std: weights.std,
            view_tables: ViewTables::new(n),
            view_rgb: vec![0; n * n * 3],
            weights: Vec::new(),
            data_s: 0.0,
            backbone_s: 0.0,
        }
    }

    /// The collage settings of this worker's generator.
    pub fn collage_config(&self) -> &super::collage::CollageConfig {
        self.generator.config()
    }

    /// Shapes of the four backbone features.
    pub fn shapes(&self) -> [Shape; 4] {
        self.features.feature_shapes()
    }

    fn prepare(&mut self, rgb: &[u8]) {
        for (px, o) in rgb.chunks_exact(3).zip(self.input.chunks_exact_mut(3)) {
            for c in 0..3 {
                o[c] = (px[c] as f32 / 255.0 - self.mean[c]) / self.std[c];
            }
        }
    }

    /// Backbone features of one prepared (normalised NHWC) image into `out[i]` (stride 4..32).
    pub fn features_of(
        &mut self,
        ctx: &Ctx,
        input: &[f32],
        out: [&mut [f32]; 4],
    ) -> Result<(), NnError> {
        self.features.forward(ctx, input)?;
        for (i, dst) in out.into_iter().enumerate() {
            dst.copy_from_slice(self.features.feature(i).0);
        }
        Ok(())
    }

    /// Run the backbone over `view` of `img` (rendered at the generator's size, normalised);
    /// the features stay in the plan ([`Worker::feature`]).
    pub fn forward_view(&mut self, ctx: &Ctx, img: &RgbImage, view: &View) -> Result<(), NnError> {
        let t0 = std::time::Instant::now();
        self.view_tables.prepare(img, view);
        let mut rgb = std::mem::take(&mut self.view_rgb);
        self.view_tables.fill(img, &mut rgb);
        self.prepare(&rgb);
        self.view_rgb = rgb;
        self.features.forward(ctx, &self.input)?;
        self.backbone_s += t0.elapsed().as_secs_f64();
        Ok(())
    }

    /// Feature `i` (stride 4, 8, 16, 32) of the last forward.
    pub fn feature(&self, i: usize) -> &[f32] {
        self.features.feature(i).0
    }

    /// Feature-space training sample from `rng` (a fresh `Rng::fork(seed, global sample index)`):
    /// the spec and owner map the image path draws from the same `rng`, blended from `bank`
    /// ([`super::featspace`]); no backbone forward.
    pub fn feature_sample(
        &mut self,
        bank: &FeatureBank,
        set: &TextureSet,
        rng: &mut Rng,
        out: SampleOut<'_>,
    ) -> Result<(), TrainError> {
        let t0 = std::time::Instant::now();
        let spec = self.generator.draw_spec(set, rng)?;
        let k = spec.layers.len().min(MAX_TEXTURES);
        let size = self.generator.config().size;
        let mut owner = std::mem::take(&mut self.collage.owner);
        owner.resize(size * size, 0);
        self.generator.draw_owner(spec.kind, k, rng, &mut owner);
        let ids: Vec<usize> = spec.layers[..k].iter().map(|l| l.identity).collect();
        blend_sample(
            bank,
            &ids,
            spec.reference.identity,
            spec.negative,
            &owner,
            &mut self.weights,
            out,
        );
        self.collage.owner = owner;
        self.data_s += t0.elapsed().as_secs_f64();
        Ok(())
    }

    fn run(&mut self, ctx: &Ctx, out: SampleOut<'_>) -> Result<(), NnError> {
        let t0 = std::time::Instant::now();
        let query = std::mem::take(&mut self.collage.query);
        self.prepare(&query);
        self.collage.query = query;
        self.features.forward(ctx, &self.input)?;
        for (i, dst) in out.query.into_iter().enumerate() {
            dst.copy_from_slice(self.features.feature(i).0);
        }
        let reference = std::mem::take(&mut self.collage.reference);
        self.prepare(&reference);
        self.collage.reference = reference;
        self.features.forward(ctx, &self.input)?;
        out.reference.copy_from_slice(self.features.feature(3).0);
        out.label
            .iter_mut()
            .zip(&self.collage.label)
            .for_each(|(d, s)| *d = (*s != 0) as u8);
        self.backbone_s += t0.elapsed().as_secs_f64();
        Ok(())
    }

    /// Training sample from `rng` (a fresh `Rng::fork(seed, global sample index)`).
    pub fn train_sample(
        &mut self,
        ctx: &Ctx,
        set: &TextureSet,
        rng: &mut Rng,
        out: SampleOut<'_>,
    ) -> Result<(), TrainError> {
        let t0 = std::time::Instant::now();
        self.generator.generate_into(set, rng, &mut self.collage)?;
        self.data_s += t0.elapsed().as_secs_f64();
        Ok(self.run(ctx, out)?)
    }

    /// Evaluation sample `i` of `sampler`; returns its class.
    pub fn eval_sample(
        &mut self,
        ctx: &Ctx,
        set: &TextureSet,
        sampler: &mut EvalSampler,
        i: usize,
        out: SampleOut<'_>,
    ) -> Result<Option<usize>, NnError> {
        let t0 = std::time::Instant::now();
        let class = sampler.render(set, i, &mut self.collage);
        self.data_s += t0.elapsed().as_secs_f64();
        if class.is_some() {
            self.run(ctx, out)?;
        }
        Ok(class)
    }
}
