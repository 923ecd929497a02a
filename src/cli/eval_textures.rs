//! `mosts eval-textures`: mIoU of a model (or the training-free baseline, or "every pixel is the
//! target") on held-out texture classes by the authors' DTD protocol (see `mosts::eval::textures`).
//! Also holds the predictor options shared with `mosts eval-das`.

use std::path::PathBuf;

use anyhow::Context;
use mosts::eval::textures::{evaluate_textures, protocol_collage_config, TextureEvalOptions};
use mosts::eval::{
    resolve_model, Baseline, BaselineConfig, BaselineFeatures, Predictor, ThresholdRule,
    AMBIENTCG_HOLDOUT,
};
use mosts::nn::{EngineOptions, Precision};
use mosts::train::augment::SmallImage;
use mosts::train::collage::CollageKind;
use mosts::train::dataset::{fold_classes, ClassSelection, LabelMode, LoadOptions, TextureSet};

/// What is evaluated (shared by `eval-textures` and `eval-das`).
#[derive(Debug, clap::Args)]
pub struct PredictorArgs {
    /// Model file (safetensors). Absent: the embedded default model (fixtures/models/default.safetensors at build time).
    /// With --baseline: any file with backbone weights (a backbone file from
    /// deploy/fetch-backbones.sh or a MOSTS model).
    #[arg(long, value_name = "M.safetensors")]
    pub model: Option<PathBuf>,
    /// Evaluate the training-free baseline (backbone cosine similarity, thresholded) instead.
    #[arg(long, conflicts_with = "all_target")]
    pub baseline: bool,
    /// Baseline features: s32 (stride 32), s16 (stride 16) or both (mean of the two maps).
    #[arg(long, default_value = "s32")]
    pub baseline_features: BaselineFeatures,
    /// Baseline threshold: mean (of each image's map), otsu (per image) or a fixed cosine value.
    #[arg(long, default_value = "mean")]
    pub baseline_threshold: ThresholdRule,
    /// Evaluate the trivial predictor that marks every pixel as the target.
    #[arg(long)]
    pub all_target: bool,
    /// Layer arithmetic of the model: fp32, or int8 (needs a file made by `mosts quantize`).
    #[arg(long, default_value = "fp32")]
    pub precision: Precision,
}

impl PredictorArgs {
    /// Build the predictor (one intra-op thread: evaluations run samples in parallel instead).
    pub fn build(&self) -> anyhow::Result<Predictor> {
        if self.all_target {
            return Ok(Predictor::AllTarget);
        }
        if self.baseline {
            let path = self.model.as_ref().context(
                "the baseline needs backbone weights: pass --model with a backbone file \
                 (deploy/fetch-backbones.sh) or a MOSTS model",
            )?;
            let cfg = BaselineConfig {
                features: self.baseline_features,
                threshold: self.baseline_threshold,
            };
            let b = Baseline::load(path, cfg, 1)
                .with_context(|| format!("loading backbone weights from {}", path.display()))?;
            return Ok(Predictor::Baseline(Box::new(b)));
        }
        let options = EngineOptions {
            precision: self.precision,
            ..EngineOptions::default()
        };
        let engine =
            resolve_model(self.model.as_deref(), &options).with_context(|| match &self.model {
                Some(p) => format!("loading model {}", p.display()),
                None => "resolving the default model".to_string(),
            })?;
        let mut name = self
            .model
            .as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_else(|| "embedded default".into());
        if self.precision == Precision::Int8 {
            name.push_str(&format!(" (int8, {} layers)", engine.int8_layers()));
        }
        Ok(Predictor::model(engine, name))
    }
}

/// Arguments of `mosts eval-textures`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// What to evaluate.
    #[command(flatten)]
    pub predictor: PredictorArgs,
    /// Folder of class folders (`<class>/<image>`), or a DTD root holding `images/`.
    #[arg(long, value_name = "DIR")]
    pub textures: PathBuf,
    /// Held-out classes, comma-separated (default: the project's ambientCG hold-out list,
    /// Asphalt,Grass,Snow,Terrazzo,WoodFloor).
    #[arg(long, value_delimiter = ',', conflicts_with = "fold")]
    pub classes: Vec<String>,
    /// Evaluate one of DTD's validation folds: dtd0, dtd1, dtd2 or dtd3.
    #[arg(long)]
    pub fold: Option<String>,
    /// Number of samples (default: one per image of the held-out classes, the protocol's count).
    #[arg(long)]
    pub samples: Option<usize>,
    /// Seed of the evaluation set.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Collages: voronoi (the authors' evaluation collages), perlin, or mixed (each sample one of the two).
    #[arg(long, default_value = "voronoi")]
    pub kind: CollageKind,
    /// Collage side in pixels (labels and predictions are compared at this size).
    #[arg(long, default_value_t = 256)]
    pub size: usize,
    /// Worker threads (samples in parallel; the result does not depend on it).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Write the report as JSON.
    #[arg(long, value_name = "OUT.json")]
    pub json: Option<PathBuf>,
    /// Mirror-tile images smaller than the collage instead of stretching them (the protocol
    /// stretches, as the authors resize every image to 256 x 256).
    #[arg(long)]
    pub mirror_tile: bool,
    /// Downscale images on load so their longer side is at most this many pixels.
    #[arg(long)]
    pub max_side: Option<usize>,
}

/// Run `mosts eval-textures`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let classes: Vec<String> = match (&args.fold, args.classes.is_empty()) {
        (Some(f), _) => fold_classes(f)?,
        (None, true) => AMBIENTCG_HOLDOUT.iter().map(|s| s.to_string()).collect(),
        (None, false) => args.classes.clone(),
    };
    let opts = LoadOptions {
        select: ClassSelection::Only(classes.clone()),
        mode: LabelMode::Class,
        max_side: args.max_side,
        ..LoadOptions::default()
    };
    let set = TextureSet::load(&args.textures, &opts)
        .with_context(|| format!("loading textures from {}", args.textures.display()))?;
    for (path, why) in &set.skipped {
        eprintln!("skipped unreadable image {}: {why}", path.display());
    }
    if let Some(missing) = classes.iter().find(|c| set.class_index(c).is_none()) {
        anyhow::bail!(
            "class {missing:?} of {} has no readable image",
            set.root.display()
        );
    }
    let predictor = args.predictor.build()?;
    let mut collage = protocol_collage_config(args.kind, args.size);
    if args.mirror_tile {
        collage.augment.small_image = SmallImage::MirrorTile;
    }
    let eval = TextureEvalOptions {
        collage,
        samples: args.samples,
        seed: args.seed,
        threads: args.threads,
    };
    let t0 = std::time::Instant::now();
    let report = evaluate_textures(&set, &eval, &predictor)?;
    let secs = t0.elapsed().as_secs_f64();
    println!(
        "{}: {} {} samples of {}x{}, seed {}, {} images in {} classes ({} skipped)",
        predictor.name(),
        report.samples,
        args.kind,
        args.size,
        args.size,
        args.seed,
        set.images.len(),
        set.classes.len(),
        set.skipped.len()
    );
    let pct = |v: Option<f64>| match v {
        Some(v) => format!("{:.1}", 100.0 * v),
        None => "n/a".into(),
    };
    for (c, iou) in report.classes.iter().zip(&report.per_class) {
        println!("  {c:<20} IoU {}", pct(*iou));
    }
    println!(
        "mIoU {} (FB-IoU {}, mean target fraction {:.3}; {:.1} s)",
        pct(report.miou),
        pct(report.fb_iou),
        report.mean_target_fraction,
        secs
    );
    if let Some(path) = &args.json {
        let mut j = report.to_json(&predictor.name(), predictor.method(), args.kind, args.seed);
        j["skipped"] = serde_json::json!(set
            .skipped
            .iter()
            .map(|(p, why)| format!("{}: {why}", p.display()))
            .collect::<Vec<_>>());
        j["size"] = serde_json::json!(args.size);
        std::fs::write(path, serde_json::to_string_pretty(&j)? + "\n")
            .with_context(|| format!("writing {}", path.display()))?;
        println!("report: {}", path.display());
    }
    Ok(())
}
