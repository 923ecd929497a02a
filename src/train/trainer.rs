//! `mosts train`: the training loop of the MOSTS head on a frozen backbone.
//!
//! Per step: `batch` samples, sample `i` of step `s` drawn from `Rng::fork(seed, s * batch + i)`
//! (so the data stream depends on nothing but the seed and the step: resuming needs no RNG state
//! beyond the step count), collages made and run through the backbone by worker threads
//! ([`super::frozen::Worker`], one per thread, samples split in contiguous ranges), then the
//! head's training-mode forward, the Combo loss, the backward and one optimiser step, with the
//! GEMMs split over the same threads. Every `val_every` steps the held-out classes are evaluated
//! by the authors' protocol ([`super::metrics::EvalSampler`], Voronoi collages, no augmentation,
//! fixed seed) in eval mode.

use std::path::PathBuf;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::collage::{CollageConfig, CollageGenerator, CollageKind};
use super::dataset::{ClassSelection, LabelMode, LoadOptions, TextureSet};
use super::featspace::{feature_bank_limit, FeatureBank};
use super::frozen::{BackboneWeights, SampleOut, Worker};
use super::head::{BatchFeatures, TrainHead};
use super::loss::{combo_loss, combo_loss_with, EMPTY_LABEL_BCE_WEIGHT};
use super::metrics::{ConfusionMatrix, EvalSampler};
use super::optim::{OptimConfig, Optimizer};
use super::realsets::{
    load_real_training, load_real_validation, RealSet, RealTrainOptions, RealValOptions,
    SPLIT_MIN_SIDE,
};
use super::TrainDataError;
use crate::nn::features::Shape;
use crate::nn::ops::{Ctx, PAR_MIN_MACS};
use crate::nn::weights::BackboneKind;
use crate::nn::{GemmChoice, NnError};
use crate::util::rng::Rng;

/// Errors of the trainer.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// Texture data or collage options.
    #[error(transparent)]
    Data(#[from] TrainDataError),
    /// Backbone or model file.
    #[error(transparent)]
    Nn(#[from] NnError),
    /// Checkpoint reading or writing.
    #[error(transparent)]
    Checkpoint(#[from] crate::nn::checkpoint::CheckpointError),
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A setting is out of range or inconsistent.
    #[error("training option {field} = {value}: {expected}")]
    Config {
        /// The option.
        field: &'static str,
        /// Its value.
        value: String,
        /// What is accepted.
        expected: &'static str,
    },
    /// The feature bank of `--feature-warmup` would not fit in memory.
    #[error(
        "feature warm-up: the feature bank of {identities} identities at {size} px needs {:.2} GiB, \
         more than the {:.2} GiB allowed (3/4 of the available memory); use a smaller --size or \
         fewer textures, or leave out --feature-warmup",
        *bytes as f64 / (1u64 << 30) as f64,
        *limit as f64 / (1u64 << 30) as f64
    )]
    FeatureBankTooLarge {
        /// Bytes the bank needs.
        bytes: u64,
        /// Bytes allowed.
        limit: u64,
        /// Training identities.
        identities: usize,
        /// Input side.
        size: usize,
    },
    /// A checkpoint's contents do not fit.
    #[error("checkpoint {path}: {message}")]
    BadCheckpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// Everything that defines a run (saved in every checkpoint).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Texture folder (class folders).
    pub textures: PathBuf,
    /// Classes held out of training and used for validation.
    pub holdout: Vec<String>,
    /// Every image its own texture identity (`true`) or one identity per class folder.
    pub identity_mode: bool,
    /// Backbone name (`mobilenetv3-large`, `mobilenetv2`, `efficientnet-lite0`).
    pub backbone: String,
    /// Backbone weights file; `None` = random weights from `seed`.
    pub backbone_weights: Option<PathBuf>,
    /// Total steps.
    pub steps: u64,
    /// Samples per step.
    pub batch: usize,
    /// Input side in pixels.
    pub size: usize,
    /// Training collages.
    pub kind: CollageKind,
    /// Worker and GEMM threads.
    pub threads: usize,
    /// Seed of the head's initialisation and of the data stream.
    pub seed: u64,
    /// Optimiser and schedule.
    pub optim: OptimConfig,
    /// One texture embedding for query and reference.
    pub shared_embedding: bool,
    /// Validate every this many steps (0 = never).
    pub val_every: u64,
    /// Validation samples (the protocol's one per held-out image when 0).
    pub val_samples: usize,
    /// Seed of the validation set.
    pub val_seed: u64,
    /// Write a checkpoint every this many steps (0 = only at the end).
    pub checkpoint_every: u64,
    /// Downscale texture images whose longer side exceeds this (0 = native size).
    pub max_side: usize,
    /// Average the loss over this many steps for the log.
    pub log_every: u64,
    /// Steps `0..feature_warmup` train on feature-space collages ([`super::featspace`]), the
    /// rest on image-space collages (0 = image space throughout).
    #[serde(default)]
    pub feature_warmup: u64,
    /// Root of the real photos (`../shared/textures`): training adds its floor photos and
    /// fabric patterns, without the real held-out files ([`super::realsets::load_real_training`]).
    #[serde(default)]
    pub real_train: Option<PathBuf>,
    /// Root of the real photos to validate on at every validation point
    /// ([`super::realsets::load_real_validation`]: `fabric3`, `floors3`, `floor-same`).
    #[serde(default)]
    pub real_val: Option<PathBuf>,
    /// Samples per real validation set (0 = one per held-out image: 504, 208, 208).
    #[serde(default)]
    pub real_val_samples: usize,
    /// Split training photos large enough into two disjoint halves of one identity, so a
    /// collage's target and its reference never share pixels ([`TextureSet::split_halves`]).
    #[serde(default)]
    pub split_halves: bool,
    /// Real fabric photos match their whole pattern class (the reference is another photo of
    /// the class) instead of only themselves ([`super::realsets::class_identities`]).
    #[serde(default)]
    pub real_fabric_classes: bool,
    /// Real floor photos match their whole floor class (carpet, tiles, wood) instead of only
    /// themselves (`RealTrainOptions::floor_by_class`).
    #[serde(default)]
    pub real_floor_classes: bool,
    /// Probability that a collage layer or reference is seen in perspective, as a floor from a
    /// robot's camera ([`super::augment::AugmentConfig::perspective`]); 0 = never.
    #[serde(default)]
    pub perspective: f32,
    /// Probability that a collage layer or reference changes colour (grey, or permuted and
    /// scaled channels: [`super::augment::AugmentConfig::colour`]); 0 = never.
    #[serde(default)]
    pub colour: f32,
    /// Probability that a training collage is a negative (no layer shows the reference's
    /// identity, empty label, [`super::collage::CollageConfig::negatives`]); 0 = never. Such a
    /// sample's BCE weighs every pixel by [`super::loss::EMPTY_LABEL_BCE_WEIGHT`].
    #[serde(default)]
    pub negatives: f32,
    /// Probability that a training sample is a synthetic room frame whose floor is the target
    /// texture ([`super::rooms`], [`super::collage::CollageConfig::rooms`]); 0 = never.
    #[serde(default)]
    pub rooms: f32,
    /// Probability that a room sample's camera is a high view
    /// ([`super::collage::CollageConfig::rooms_high`]); 0 = never.
    #[serde(default)]
    pub rooms_high: f32,
    /// Range of the crops' scale (source pixels per output pixel,
    /// [`super::augment::AugmentConfig::scale_min`] / `scale_max`); each view draws its own, so a
    /// target and its reference differ in scale by up to `max / min`.
    #[serde(default = "default_scale_range")]
    pub scale_range: [f32; 2],
    /// Keep the model of every validation point as `points/step-NNNNNN.safetensors` in the run
    /// directory (for a weight average over a stretch of the run: `mosts soup`).
    #[serde(default)]
    pub keep_points: bool,
    /// The baseline residual's scale (0 = none): the head's logits get
    /// `baseline_residual * (c - mean(c))` added, `c` the training-free baseline's cosine map
    /// ([`super::head::TrainHead::residual`]); the exported model carries it as
    /// `mosts.baseline_residual`. A new run with it starts with the output convolution at zero,
    /// that is at the baseline's own map.
    #[serde(default)]
    pub baseline_residual: f32,
}

/// The light augmentation's scale range, 0.8-1.25 ([`AugmentConfig::default`]).
fn default_scale_range() -> [f32; 2] {
    let a = super::augment::AugmentConfig::default();
    [a.scale_min, a.scale_max]
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            textures: PathBuf::new(),
            holdout: Vec::new(),
            identity_mode: true,
            backbone: "mobilenetv2".into(),
            backbone_weights: None,
            steps: 1000,
            batch: 8,
            size: 256,
            kind: CollageKind::Perlin,
            threads: 2,
            seed: 1,
            optim: OptimConfig::default(),
            shared_embedding: false,
            val_every: 500,
            val_samples: 200,
            val_seed: 2023,
            checkpoint_every: 500,
            max_side: 0,
            log_every: 10,
            feature_warmup: 0,
            real_train: None,
            real_val: None,
            real_val_samples: 0,
            split_halves: false,
            real_fabric_classes: false,
            real_floor_classes: false,
            perspective: 0.0,
            colour: 0.0,
            negatives: 0.0,
            rooms: 0.0,
            rooms_high: 0.0,
            scale_range: default_scale_range(),
            keep_points: false,
            baseline_residual: 0.0,
        }
    }
}

impl TrainConfig {
    /// Check ranges; returns the backbone kind.
    pub fn validate(&self) -> Result<BackboneKind, TrainError> {
        let kind = parse_backbone(&self.backbone).ok_or_else(|| TrainError::Config {
            field: "backbone",
            value: self.backbone.clone(),
            expected: "mobilenetv3 (mobilenetv3-large), mobilenetv2 or efficientnet-lite0",
        })?;
        let check = |ok: bool, field: &'static str, value: String, expected: &'static str| {
            if ok {
                Ok(())
            } else {
                Err(TrainError::Config {
                    field,
                    value,
                    expected,
                })
            }
        };
        check(
            (1..=256).contains(&self.batch),
            "batch",
            self.batch.to_string(),
            "1..=256",
        )?;
        check(
            self.size >= 64 && self.size.is_multiple_of(32) && self.size <= 1024,
            "size",
            self.size.to_string(),
            "a multiple of 32 in 64..=1024",
        )?;
        check(
            (1..=64).contains(&self.threads),
            "threads",
            self.threads.to_string(),
            "1..=64",
        )?;
        check(
            self.optim.lr > 0.0 && self.optim.lr.is_finite(),
            "lr",
            self.optim.lr.to_string(),
            "a positive number",
        )?;
        check(
            self.log_every >= 1,
            "log_every",
            self.log_every.to_string(),
            "at least 1",
        )?;
        check(
            self.baseline_residual.is_finite()
                && (0.0..=crate::nn::weights::RESIDUAL_MAX).contains(&self.baseline_residual),
            "baseline_residual",
            self.baseline_residual.to_string(),
            "a scale in [0, 1000] (0: none)",
        )?;
        Ok(kind)
    }
}

/// Parse a backbone name (`mobilenetv3` is accepted for `mobilenetv3-large`).
pub fn parse_backbone(s: &str) -> Option<BackboneKind> {
    match s {
        "mobilenetv3" => Some(BackboneKind::MobileNetV3Large),
        other => BackboneKind::parse(other),
    }
}

/// Seconds spent per part since the last report.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PartTimes {
    /// Collage generation (summed over worker threads).
    pub data_s: f64,
    /// Backbone forwards (summed over worker threads).
    pub backbone_s: f64,
    /// Wall time of the data + backbone phase.
    pub fetch_wall_s: f64,
    /// Head forward (wall).
    pub head_fwd_s: f64,
    /// Loss, head backward (wall).
    pub head_bwd_s: f64,
    /// Optimiser (wall).
    pub optim_s: f64,
}

/// Result of one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport {
    /// The step just done (0-based).
    pub step: u64,
    /// Mean Combo loss over the batch.
    pub loss: f64,
    /// Learning rate used.
    pub lr: f32,
}

/// Validation result.
#[derive(Debug, Clone, PartialEq)]
pub struct ValReport {
    /// Mean IoU over the held-out classes (authors' protocol).
    pub miou: f64,
    /// Per-class IoU by class name.
    pub per_class: Vec<(String, Option<f64>)>,
    /// Mean loss over the validation samples.
    pub loss: f64,
}

/// A training run in memory.
pub struct Trainer {
    /// The run's settings.
    pub cfg: TrainConfig,
    /// The head being trained.
    pub head: TrainHead,
    /// Optimiser state.
    pub opt: Optimizer,
    /// Next step to run.
    pub step: u64,
    /// The frozen backbone's tensors.
    pub backbone: BackboneWeights,
    /// Training textures.
    pub train_set: TextureSet,
    /// Held-out textures (class mode), when any.
    pub val_set: Option<TextureSet>,
    val_sampler: Option<EvalSampler>,
    /// The real held-out sets validated on ([`TrainConfig::real_val`]).
    pub real_sets: Vec<RealSet>,
    workers: Vec<Worker>,
    ctx: Ctx,
    feats: BatchFeatures,
    labels: Vec<u8>,
    shapes: [Shape; 4],
    /// Backbone features of the training identities while in the feature warm-up.
    bank: Option<FeatureBank>,
    /// Seconds spent building the feature bank in this process.
    pub bank_build_s: f64,
    /// Accumulated part times.
    pub times: PartTimes,
}

fn load_set(
    cfg: &TrainConfig,
    select: ClassSelection,
    mode: LabelMode,
) -> Result<TextureSet, TrainError> {
    let opts = LoadOptions {
        select,
        mode,
        max_side: (cfg.max_side > 0).then_some(cfg.max_side),
        ..LoadOptions::default()
    };
    let set = TextureSet::load(&cfg.textures, &opts)?;
    for (path, why) in &set.skipped {
        log::warn!("skipped {}: {why}", path.display());
    }
    Ok(set)
}

impl Trainer {
    /// Load data and backbone and build a fresh head for `cfg`.
    pub fn new(cfg: TrainConfig) -> Result<Self, TrainError> {
        let kind = cfg.validate()?;
        let backbone = match &cfg.backbone_weights {
            Some(p) => BackboneWeights::load(kind, p)?,
            None => BackboneWeights::random(kind, cfg.seed ^ 0xB0B0),
        };
        let mode = if cfg.identity_mode {
            LabelMode::Identity
        } else {
            LabelMode::Class
        };
        let mut train_set = load_set(&cfg, ClassSelection::Exclude(cfg.holdout.clone()), mode)?;
        if cfg.split_halves && mode == LabelMode::Identity {
            train_set = train_set.split_halves(SPLIT_MIN_SIDE);
        }
        if let Some(root) = &cfg.real_train {
            if mode != LabelMode::Identity {
                return Err(TrainError::Config {
                    field: "real_train",
                    value: root.display().to_string(),
                    expected: "identity mode (the real photos are one identity each)",
                });
            }
            let real = load_real_training(
                root,
                RealTrainOptions {
                    split_halves: cfg.split_halves,
                    max_side: (cfg.max_side > 0).then_some(cfg.max_side),
                    fabric_by_class: cfg.real_fabric_classes,
                    floor_by_class: cfg.real_floor_classes,
                },
            )?;
            log::info!(
                "real training photos from {}: {} images, {} identities (held-out files excluded)",
                root.display(),
                real.images.len(),
                real.identities.len()
            );
            train_set = TextureSet::merge(vec![train_set, real])?;
        }
        let real_sets = match &cfg.real_val {
            Some(root) => load_real_validation(
                root,
                RealValOptions {
                    size: cfg.size,
                    samples: (cfg.real_val_samples > 0).then_some(cfg.real_val_samples),
                    ..RealValOptions::default()
                },
            )?,
            None => Vec::new(),
        };
        let val_set = if cfg.holdout.is_empty() {
            None
        } else {
            Some(load_set(
                &cfg,
                ClassSelection::Only(cfg.holdout.clone()),
                LabelMode::Class,
            )?)
        };
        let val_sampler = match &val_set {
            Some(set) => Some(EvalSampler::new(
                set,
                EvalSampler::protocol_config(cfg.size),
                (cfg.val_samples > 0).then_some(cfg.val_samples),
                cfg.val_seed,
            )?),
            None => None,
        };
        let mut collage = CollageConfig {
            size: cfg.size,
            kind: cfg.kind,
            ..CollageConfig::default()
        };
        collage.augment.perspective = cfg.perspective;
        collage.augment.colour = cfg.colour;
        collage.negatives = cfg.negatives;
        collage.rooms = cfg.rooms;
        collage.rooms_high = cfg.rooms_high;
        collage.augment.scale_min = cfg.scale_range[0];
        collage.augment.scale_max = cfg.scale_range[1];
        let generator = CollageGenerator::new(collage)?;
        let features = backbone.features(cfg.size)?;
        let shapes = features.feature_shapes();
        let workers = (0..cfg.threads.min(cfg.batch))
            .map(|_| Worker::new(generator.clone(), features.clone(), &backbone))
            .collect();
        let mut head = TrainHead::new(shapes, cfg.size, cfg.shared_embedding, cfg.seed);
        head.threads = cfg.threads;
        head.residual = cfg.baseline_residual;
        if cfg.baseline_residual > 0.0 {
            // A resumed run loads its weights over this.
            head.zero_output();
        }
        let opt = Optimizer::new(cfg.optim.clone(), &head.params);
        let ctx = Ctx {
            kernels: crate::kernels::best(),
            gemm: GemmChoice::Kernels,
            threads: 1,
            par_min_macs: PAR_MIN_MACS,
        };
        Ok(Self {
            feats: BatchFeatures::new(cfg.batch, &shapes),
            labels: vec![0; cfg.batch * cfg.size * cfg.size],
            cfg,
            head,
            opt,
            step: 0,
            backbone,
            train_set,
            val_set,
            val_sampler,
            real_sets,
            workers,
            ctx,
            shapes,
            bank: None,
            bank_build_s: 0.0,
            times: PartTimes::default(),
        })
    }

    /// Fill the batch buffers: `job(worker, sample index, outputs)` for every sample, samples split
    /// in contiguous ranges over the workers.
    fn fetch<F>(&mut self, job: F) -> Result<(), TrainError>
    where
        F: Fn(&mut Worker, &Ctx, usize, SampleOut<'_>) -> Result<(), TrainError> + Sync,
    {
        fetch(
            &mut self.workers,
            &mut self.feats,
            &mut self.labels,
            self.shapes,
            self.cfg.size,
            self.ctx,
            job,
        )
    }

    /// Whether the next step trains on feature-space collages (`step < feature_warmup`).
    pub fn in_feature_phase(&self) -> bool {
        self.step < self.cfg.feature_warmup
    }

    /// Build the feature bank when the next step needs it and it is not built yet (train_step
    /// does this itself; calling it first keeps the one-off cost out of the first step). Returns
    /// the seconds spent, `None` when nothing was built.
    pub fn prepare_feature_bank(&mut self) -> Result<Option<f64>, TrainError> {
        if !self.in_feature_phase() || self.bank.is_some() {
            return Ok(None);
        }
        self.build_bank().map(Some)
    }

    /// Build the feature bank (logging its size and build time); returns the seconds spent.
    fn build_bank(&mut self) -> Result<f64, TrainError> {
        let n = self.train_set.identities.len();
        let bytes = FeatureBank::bytes_for(n, &self.shapes);
        let limit = feature_bank_limit();
        log::info!(
            "feature warm-up (steps 0..{}): backbone features of {n} identities x (4 query maps \
             + 1 reference map) = {} floats each, {:.1} MiB in all (limit {:.1} MiB)",
            self.cfg.feature_warmup,
            FeatureBank::floats_per_identity(&self.shapes),
            bytes as f64 / (1 << 20) as f64,
            limit as f64 / (1 << 20) as f64
        );
        let t0 = Instant::now();
        let Some(first) = self.workers.first() else {
            return Err(TrainError::Config {
                field: "threads",
                value: "0".into(),
                expected: "at least one worker",
            });
        };
        let aug = first.collage_config().augment.clone();
        let bank = FeatureBank::build(
            &mut self.workers,
            self.ctx,
            &self.train_set,
            self.cfg.size,
            &aug,
            self.cfg.seed,
            limit,
        )?;
        let secs = t0.elapsed().as_secs_f64();
        log::info!(
            "feature bank built in {secs:.2} s ({:.1} MiB)",
            bank.bytes() as f64 / (1 << 20) as f64
        );
        self.bank = Some(bank);
        self.bank_build_s += secs;
        Ok(secs)
    }

    /// Fill the batch buffers with the samples of `step`: feature-space collages from the bank
    /// when `feature_space` (building the bank first if needed), else image-space collages
    /// through the backbone. Both draw sample `i` from `Rng::fork(seed, step * batch + i)` and
    /// give the same labels.
    pub fn fill_batch(&mut self, step: u64, feature_space: bool) -> Result<(), TrainError> {
        let b = self.cfg.batch;
        let seed = self.cfg.seed;
        if feature_space && self.bank.is_none() {
            self.build_bank()?;
        }
        let set = &self.train_set;
        let bank = self.bank.as_ref().filter(|_| feature_space);
        fetch(
            &mut self.workers,
            &mut self.feats,
            &mut self.labels,
            self.shapes,
            self.cfg.size,
            self.ctx,
            |w, ctx, i, out| {
                let mut rng = Rng::fork(seed, step * b as u64 + i as u64);
                match bank {
                    Some(bank) => w.feature_sample(bank, set, &mut rng, out),
                    None => w.train_sample(ctx, set, &mut rng, out),
                }
            },
        )
    }

    /// The batch last filled: backbone (or blended) features and labels (`batch x size^2`).
    pub fn batch(&self) -> (&BatchFeatures, &[u8]) {
        (&self.feats, &self.labels)
    }

    /// Run one training step.
    pub fn train_step(&mut self) -> Result<StepReport, TrainError> {
        // Subnormals made the head 2.7-4.6x slower on Intel cores (crate::util::fpu); the step's threads
        // are started below, so they inherit the mode.
        let _ftz = crate::util::fpu::FlushDenormals::new();
        let step = self.step;
        let b = self.cfg.batch;
        let feature_space = self.in_feature_phase();
        if !feature_space && self.bank.take().is_some() {
            log::info!("feature warm-up done at step {step}: image-space collages from here");
        }
        self.prepare_feature_bank()?;
        let t0 = Instant::now();
        let (d0, k0) = self.worker_times();
        self.fill_batch(step, feature_space)?;
        let (d1, k1) = self.worker_times();
        self.times.data_s += d1 - d0;
        self.times.backbone_s += k1 - k0;
        let t1 = Instant::now();
        self.times.fetch_wall_s += (t1 - t0).as_secs_f64();
        let z = self.head.forward(&self.feats, true).to_vec();
        let t2 = Instant::now();
        self.times.head_fwd_s += (t2 - t1).as_secs_f64();
        let npx = self.cfg.size * self.cfg.size;
        let mut dz = vec![0.0f32; z.len()];
        let mut loss = 0.0;
        // Runs without negatives keep the plain loss (bit for bit).
        let empty = (self.cfg.negatives > 0.0).then_some(EMPTY_LABEL_BCE_WEIGHT);
        for s in 0..b {
            let r = s * npx..(s + 1) * npx;
            loss += combo_loss_with(
                &z[r.clone()],
                &self.labels[r.clone()],
                1.0 / b as f32,
                &mut dz[r],
                empty,
            )
            .total;
        }
        loss /= b as f64;
        self.head.params.zero_grad();
        self.head.backward(&self.feats, &dz);
        let t3 = Instant::now();
        self.times.head_bwd_s += (t3 - t2).as_secs_f64();
        let lr = self.cfg.optim.lr_at(step);
        self.opt.step(&mut self.head.params, lr);
        self.times.optim_s += t3.elapsed().as_secs_f64();
        self.step += 1;
        Ok(StepReport { step, loss, lr })
    }

    fn worker_times(&self) -> (f64, f64) {
        self.workers
            .iter()
            .fold((0.0, 0.0), |(d, k), w| (d + w.data_s, k + w.backbone_s))
    }

    /// Evaluate the held-out classes (eval-mode BatchNorm); `None` without held-out classes.
    pub fn validate(&mut self) -> Result<Option<ValReport>, TrainError> {
        let (Some(mut sampler), Some(set)) = (self.val_sampler.take(), self.val_set.take()) else {
            return Ok(None);
        };
        let result = self.validate_with(&mut sampler, &set);
        self.val_sampler = Some(sampler);
        self.val_set = Some(set);
        result.map(Some)
    }

    /// Evaluate every real held-out set (eval-mode BatchNorm): `(name, report)` each, empty
    /// without [`TrainConfig::real_val`].
    pub fn validate_real(&mut self) -> Result<Vec<(&'static str, ValReport)>, TrainError> {
        let mut sets = std::mem::take(&mut self.real_sets);
        let out = sets
            .iter_mut()
            .map(|r| Ok((r.name, self.validate_with(&mut r.sampler, &r.set)?)))
            .collect();
        self.real_sets = sets;
        out
    }

    fn validate_with(
        &mut self,
        sampler: &mut EvalSampler,
        set: &TextureSet,
    ) -> Result<ValReport, TrainError> {
        let _ftz = crate::util::fpu::FlushDenormals::new();
        let b = self.cfg.batch;
        let npx = self.cfg.size * self.cfg.size;
        let total = sampler.len();
        let mut cm = ConfusionMatrix::new(sampler.class_names().len());
        let mut prob = vec![0.0f32; b * npx];
        let mut loss = 0.0;
        let mut scratch = vec![0.0f32; npx];
        let samplers: Vec<std::sync::Mutex<EvalSampler>> = (0..self.workers.len())
            .map(|_| std::sync::Mutex::new(sampler.clone()))
            .collect();
        let mut start = 0;
        while start < total {
            let classes: Vec<std::sync::Mutex<Option<usize>>> =
                (0..b).map(|_| std::sync::Mutex::new(None)).collect();
            let per = b.div_ceil(self.workers.len());
            self.fetch(|w, ctx, i, out| {
                // Pad the last batch by repeating its first sample; padding is not counted.
                let item = if start + i < total { start + i } else { start };
                let mut s = samplers[i / per].lock().unwrap_or_else(|p| p.into_inner());
                let class = w.eval_sample(ctx, set, &mut s, item, out)?;
                if start + i < total {
                    *classes[i].lock().unwrap_or_else(|p| p.into_inner()) = class;
                }
                Ok(())
            })?;
            let z = self.head.forward(&self.feats, false);
            for (s, c) in classes.iter().enumerate() {
                let Some(class) = *c.lock().unwrap_or_else(|p| p.into_inner()) else {
                    continue;
                };
                let r = s * npx..(s + 1) * npx;
                loss += combo_loss(&z[r.clone()], &self.labels[r.clone()], 1.0, &mut scratch).total;
                prob[r.clone()]
                    .iter_mut()
                    .zip(&z[r.clone()])
                    .for_each(|(p, v)| *p = super::grad::sim::sigmoid(*v));
                cm.add(class, &self.labels[r.clone()], &prob[r])?;
            }
            start += b;
        }
        let per_class = sampler
            .class_names()
            .iter()
            .cloned()
            .zip(cm.per_class_iou())
            .collect();
        Ok(ValReport {
            miou: cm.miou().unwrap_or(0.0),
            per_class,
            loss: loss / total.max(1) as f64,
        })
    }

    /// Eval-mode probabilities (`size^2`) for one prepared query and reference (normalised NHWC
    /// floats, as `nn::Engine::prepare_rgb8` makes them).
    pub fn predict(&mut self, query: &[f32], reference: &[f32]) -> Result<Vec<f32>, TrainError> {
        let mut f = BatchFeatures::new(1, &self.shapes);
        let mut r = self.shapes.map(|s| vec![0.0f32; s.len()]);
        let w = &mut self.workers[0];
        {
            let [a, b, c, d] = &mut f.query;
            w.features_of(&self.ctx, query, [a, b, c, d])?;
        }
        {
            let [a, b, c, d] = &mut r;
            w.features_of(&self.ctx, reference, [a, b, c, d])?;
        }
        f.reference = r[3].clone();
        let mut head = self.head.clone();
        head.forward(&f, false);
        let mut p = vec![0.0; self.cfg.size * self.cfg.size];
        head.probabilities(&mut p);
        Ok(p)
    }

    /// Shapes of the backbone features for one sample.
    pub fn shapes(&self) -> [Shape; 4] {
        self.shapes
    }
}

/// See [`Trainer::fetch`].
fn fetch<F>(
    workers: &mut [Worker],
    feats: &mut BatchFeatures,
    labels: &mut [u8],
    shapes: [Shape; 4],
    size: usize,
    ctx: Ctx,
    job: F,
) -> Result<(), TrainError>
where
    F: Fn(&mut Worker, &Ctx, usize, SampleOut<'_>) -> Result<(), TrainError> + Sync,
{
    let b = feats.batch;
    let t = workers.len();
    let per = b.div_ceil(t);
    let lens = shapes.map(|s| s.len());
    let npx = size * size;
    let mut outs: Vec<Vec<SampleOut<'_>>> = (0..t).map(|_| Vec::new()).collect();
    {
        let [q0, q1, q2, q3] = &mut feats.query;
        let it = q0
            .chunks_exact_mut(lens[0])
            .zip(q1.chunks_exact_mut(lens[1]))
            .zip(q2.chunks_exact_mut(lens[2]))
            .zip(q3.chunks_exact_mut(lens[3]))
            .zip(feats.reference.chunks_exact_mut(lens[3]))
            .zip(labels.chunks_exact_mut(npx));
        for (i, (((((a, b1), c), d), r), l)) in it.enumerate() {
            outs[i / per].push(SampleOut {
                query: [a, b1, c, d],
                reference: r,
                label: l,
            });
        }
    }
    let job = &job;
    let results: Vec<Result<(), TrainError>> = std::thread::scope(|s| {
        let handles: Vec<_> = workers
            .iter_mut()
            .zip(outs)
            .enumerate()
            .map(|(w, (worker, outs))| {
                s.spawn(move || {
                    for (k, out) in outs.into_iter().enumerate() {
                        job(worker, &ctx, w * per + k, out)?;
                    }
                    Ok(())
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    });
    results.into_iter().collect()
}
