//! `mosts train`: train the MOSTS head on a frozen backbone from a texture folder (see
//! `mosts::train::run` for the loop and `mosts::train::checkpoint` for the run directory).

use std::path::{Path, PathBuf};

use anyhow::Context;
use mosts::eval::real::evaluate_real;
use mosts::eval::{Baseline, BaselineConfig, Predictor};
use mosts::train::collage::CollageKind;
use mosts::train::committed::{export_pair, model_path_for};
use mosts::train::dataset::fold_classes;
use mosts::train::optim::{OptimConfig, OptimizerKind};
use mosts::train::realsets::RealValOptions;
use mosts::train::run::{Overrides, RunSummary, Start};
use mosts::train::trainer::TrainConfig;

/// Arguments of `mosts train`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Folder of class folders (`<class>/<image>`), or a DTD root holding `images/`.
    #[arg(long, value_name = "DIR")]
    pub textures: Option<PathBuf>,
    /// Classes held out of training (validated on), comma-separated.
    #[arg(long, value_delimiter = ',', conflicts_with = "fold")]
    pub holdout: Vec<String>,
    /// Hold out one of DTD's validation folds: dtd0, dtd1, dtd2 or dtd3.
    #[arg(long)]
    pub fold: Option<String>,
    /// Backbone: mobilenetv3 (random weights unless given), mobilenetv2, efficientnet-lite0.
    #[arg(long, default_value = "mobilenetv2")]
    pub backbone: String,
    /// Backbone weights (`deploy/fetch-backbones.sh` output); absent: random weights from the seed.
    #[arg(long, value_name = "FILE")]
    pub backbone_weights: Option<PathBuf>,
    /// Total training steps (with --resume: the new total).
    #[arg(long, default_value_t = 1000)]
    pub steps: u64,
    /// Run directory: checkpoint/, model.safetensors, train.csv, curves.png, config.json.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Samples per step.
    #[arg(long, default_value_t = 8)]
    pub batch: usize,
    /// Learning rate [default: 0.001]; with --resume: the new base learning rate from the resume
    /// step on (the continuation then differs from an uninterrupted run).
    #[arg(long)]
    pub lr: Option<f32>,
    /// Optimiser.
    #[arg(long, default_value = "adam")]
    pub optimizer: OptimizerKind,
    /// L2 weight decay.
    #[arg(long, default_value_t = 1e-4)]
    pub weight_decay: f32,
    /// SGD momentum.
    #[arg(long, default_value_t = 0.9)]
    pub momentum: f32,
    /// Multiply the learning rate by --lr-gamma every this many steps (0 = never).
    #[arg(long, default_value_t = 0)]
    pub lr_step: u64,
    /// Step decay factor.
    #[arg(long, default_value_t = 0.8)]
    pub lr_gamma: f32,
    /// Linear learning-rate warm-up steps.
    #[arg(long, default_value_t = 0)]
    pub warmup: u64,
    /// Warm start: the first N steps train on feature-space collages (backbone features of two
    /// views of every training identity computed once, blended by the collage's masks; no
    /// backbone forward per sample), then image-space collages as usual (0 = off).
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub feature_warmup: u64,
    /// Training collages: perlin (the paper), voronoi, or mixed (each sample one of the two,
    /// equally likely) [default: perlin]; with --resume: from there on.
    #[arg(long)]
    pub kind: Option<CollageKind>,
    /// Input side in pixels, a multiple of 32 [default: 256]; with --resume: changes the size
    /// from here on (the head's parameters do not depend on it, e.g. 128 first, then 256).
    #[arg(long)]
    pub size: Option<usize>,
    /// Threads: data + backbone workers over the batch, GEMM rows in the head [default: 2];
    /// with --resume: changes it (a resumed run is bit-identical only at the same count).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Continue a run: a run directory (trains on in DIR), or a committed pair's companion
    /// `M.train.safetensors` beside `M.safetensors` (trains into --out; the backbone comes from
    /// the model file unless --backbone-weights names the same one). The stored settings are
    /// used; --steps sets the new total; --textures, --backbone-weights, --size, --threads and --lr
    /// replace the stored ones when given.
    #[arg(long, value_name = "DIR|FILE")]
    pub resume: Option<PathBuf>,
    /// Write the committed pair of run directory DIR (its model and a companion with the
    /// optimiser state, step and settings) as --to M.safetensors and M.train.safetensors; no
    /// training.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["resume", "out"], requires = "to")]
    pub export: Option<PathBuf>,
    /// Model file the --export pair is written as (the companion goes beside it).
    #[arg(long, value_name = "FILE", requires = "export")]
    pub to: Option<PathBuf>,
    /// Seed of the head's initialisation and the data stream.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// One texture embedding for query and reference (exported under both names).
    #[arg(long)]
    pub shared_embedding: bool,
    /// One texture identity per class folder instead of per image.
    #[arg(long)]
    pub class_identities: bool,
    /// Validate on the held-out classes every this many steps (0 = only at the end).
    #[arg(long, default_value_t = 500)]
    pub val_every: u64,
    /// Validation samples (0 = one per held-out image, the protocol's count).
    #[arg(long, default_value_t = 200)]
    pub val_samples: usize,
    /// Checkpoint (and export the model) every this many steps (0 = only at the end).
    #[arg(long, default_value_t = 500)]
    pub checkpoint_every: u64,
    /// Log a CSV row and a progress line every this many steps.
    #[arg(long, default_value_t = 10)]
    pub log_every: u64,
    /// Downscale texture images whose longer side exceeds this (0 = native size).
    #[arg(long, default_value_t = 0)]
    pub max_side: usize,
    /// Also train on the real photos under this root (`../shared/textures`: its `indoor-floors`
    /// and `fabric-patterns`, without the real held-out files); with --resume: added from there on.
    #[arg(long, value_name = "ROOT")]
    pub real_train: Option<PathBuf>,
    /// Validate on the real held-out sets under this root at every validation point
    /// (`real_val.csv`, `real_curves.png`, the best model as `best.safetensors`); with --resume:
    /// added from there on. The training-free baseline of the same sets is written first
    /// (`real_baseline.csv`).
    #[arg(long, value_name = "ROOT")]
    pub real_val: Option<PathBuf>,
    /// Samples per real validation set (0 = one per held-out image: 504, 208, 208).
    #[arg(long, default_value_t = 0)]
    pub real_val_samples: usize,
    /// Split training photos into two disjoint halves of one identity (target and reference
    /// never share pixels); with --resume: switched on from there on.
    #[arg(long)]
    pub split_halves: bool,
    /// With --real-train: a fabric photo's reference is another photo of its pattern class
    /// (class identities) instead of another crop of itself; with --resume: switched on there.
    #[arg(long)]
    pub real_fabric_classes: bool,
    /// With --real-train: a floor photo's reference is another floor of its class (carpet,
    /// tiles, wood), and no floor of that class is among the other regions, instead of each photo
    /// being its own identity; with --resume: switched on there.
    #[arg(long)]
    pub real_floor_classes: bool,
    /// Probability that a collage layer or reference is a perspective view (a floor seen from
    /// a robot's camera, up to 4x foreshortened at the top) [default: 0]; with --resume: from there on.
    #[arg(long, value_name = "P")]
    pub perspective: Option<f32>,
    /// Probability that a collage layer or reference changes colour (a third of them grey, the
    /// others with permuted channels and per-channel gains of +-30 %), so identities cannot rest
    /// on colour alone [default: 0]; with --resume: from there on.
    #[arg(long, value_name = "P")]
    pub colour: Option<f32>,
    /// Probability that a training collage is a negative: the reference shows a texture no layer
    /// of the query shows, the label is empty (teaches that nothing may match, as most of a room
    /// matches no floor) [default: 0]; with --resume: from there on.
    #[arg(long, value_name = "P")]
    pub negatives: Option<f32>,
    /// Probability that a training sample is a frame of a synthetic room whose floor is the
    /// target texture, seen from robot height in perspective, with rugs of other textures, walls
    /// and furniture; the reference is the floor square a robot would cut (the robot's view,
    /// which collages never show) [default: 0]; with --resume: from there on.
    #[arg(long, value_name = "P")]
    pub rooms: Option<f32>,
    /// Probability that a room sample's camera is a high view: 1-1.8 m above the floor, pitched
    /// from 10 degrees up to 20 down, so more wall and ceiling fill the frame (real frames are
    /// often taken from that height) [default: 0]; with --resume: from there on.
    #[arg(long, value_name = "P")]
    pub rooms_high: Option<f32>,
    /// Crop scale range MIN,MAX (source pixels per output pixel, each view drawn on its own, so
    /// a target and its reference differ in scale by up to MAX / MIN) [default: 0.8,1.25]; with
    /// --resume: from there on.
    #[arg(long, value_name = "MIN,MAX", value_delimiter = ',')]
    pub scale: Option<Vec<f32>>,
    /// Keep the model of every validation point in OUT/points/step-NNNNNN.safetensors (for a
    /// weight average over part of the run, `mosts soup`); with --resume: from there on.
    #[arg(long)]
    pub keep_points: bool,
    /// Add the training-free baseline's similarity map to the logits with this scale
    /// (`mosts.baseline_residual` of the exported models; see `mosts baseline-residual`). A new
    /// run then starts with the output convolution at zero, at the baseline's own map, and the
    /// head learns what to add [default: 0, none]; with --resume: from there on.
    #[arg(long, value_name = "S")]
    pub baseline_residual: Option<f32>,
    /// No progress lines on stderr.
    #[arg(long)]
    pub quiet: bool,
}

/// Run `mosts train`.
pub fn run(a: Args) -> anyhow::Result<()> {
    if let (Some(dir), Some(to)) = (&a.export, &a.to) {
        let p = export_pair(dir, to)
            .with_context(|| format!("exporting the committed pair of {}", dir.display()))?;
        println!(
            "wrote {} and {} (step {}, head digest {})",
            p.model.display(),
            p.train.display(),
            p.step,
            p.digest
        );
        return Ok(());
    }
    let overrides = Overrides {
        textures: a.textures.clone(),
        backbone_weights: a.backbone_weights.clone(),
        size: a.size,
        threads: a.threads,
        lr: a.lr,
        real_train: a.real_train.clone(),
        real_val: a.real_val.clone(),
        split_halves: a.split_halves.then_some(true),
        real_fabric_classes: a.real_fabric_classes.then_some(true),
        real_floor_classes: a.real_floor_classes.then_some(true),
        perspective: a.perspective,
        colour: a.colour,
        negatives: a.negatives,
        rooms: a.rooms,
        rooms_high: a.rooms_high,
        scale_range: scale_range(&a.scale)?,
        keep_points: a.keep_points.then_some(true),
        baseline_residual: a.baseline_residual,
        kind: a.kind,
    };
    let (out, start) = match (&a.out, &a.resume) {
        (out, Some(path)) if path.is_file() => {
            let Some(model) = model_path_for(path) else {
                anyhow::bail!(
                    "--resume {}: a file must be a committed companion M.train.safetensors \
                     (beside M.safetensors), or give a run directory",
                    path.display()
                );
            };
            let Some(out) = out else {
                anyhow::bail!(
                    "--resume {} continues a committed pair: give --out DIR for the new run",
                    path.display()
                );
            };
            let start = Start::ResumePair {
                model,
                train: path.clone(),
                steps: a.steps,
                overrides,
            };
            (out.clone(), start)
        }
        (out, Some(dir)) => {
            if out.as_ref().is_some_and(|o| o != dir) {
                anyhow::bail!(
                    "--resume {} trains on in that directory: leave out --out",
                    dir.display()
                );
            }
            let start = Start::ResumeDir {
                steps: a.steps,
                overrides,
            };
            (dir.clone(), start)
        }
        (Some(dir), None) => (dir.clone(), Start::New(new_config(&a)?)),
        (None, None) => {
            anyhow::bail!(
                "give --out DIR for a new run, --resume DIR|FILE to continue one, or --export DIR --to FILE"
            )
        }
    };
    write_real_baseline(&a, &start, &out)?;
    let s = mosts::train::run::run_from(start, &out, !a.quiet)
        .with_context(|| format!("training into {}", out.display()))?;
    report(&s, &out);
    Ok(())
}

/// Before a run validated on the real sets starts, write the training-free baseline of its
/// backbone on the same sets to `OUT/real_baseline.csv` (`set,miou`), once per run directory, so
/// `real_curves.png` shows what the head must beat.
fn write_real_baseline(a: &Args, start: &Start, out: &Path) -> anyhow::Result<()> {
    let path = out.join("real_baseline.csv");
    if path.exists() {
        return Ok(());
    }
    let (root, backbone, size) = match start {
        Start::New(cfg) => (cfg.real_val.clone(), cfg.backbone_weights.clone(), cfg.size),
        Start::ResumePair { model, train, .. } => {
            let stored = mosts::train::committed::read_pair_config(train)?;
            (
                a.real_val.clone().or(stored.real_val),
                Some(a.backbone_weights.clone().unwrap_or(model.clone())),
                a.size.unwrap_or(stored.size),
            )
        }
        Start::ResumeDir { .. } => {
            let stored = mosts::train::checkpoint::read_config(out)?;
            (
                a.real_val.clone().or(stored.real_val),
                a.backbone_weights.clone().or(stored.backbone_weights),
                a.size.unwrap_or(stored.size),
            )
        }
    };
    let (Some(root), Some(backbone)) = (root, backbone) else {
        return Ok(());
    };
    let b = Baseline::load(&backbone, BaselineConfig::default(), 1)
        .with_context(|| format!("loading backbone weights from {}", backbone.display()))?;
    let predictor = Predictor::Baseline(Box::new(b));
    let opts = RealValOptions {
        size,
        samples: (a.real_val_samples > 0).then_some(a.real_val_samples),
        ..RealValOptions::default()
    };
    let threads = a.threads.unwrap_or(2);
    let reports = evaluate_real(&root, opts, threads, &predictor)
        .with_context(|| format!("baseline on the real sets of {}", root.display()))?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut text = String::from("set,miou\n");
    for r in &reports {
        let m = r.report.miou.unwrap_or(0.0);
        eprintln!(
            "training-free baseline on {}: mIoU {:.1}",
            r.name,
            100.0 * m
        );
        text.push_str(&format!("{},{m:.6}\n", r.name));
    }
    std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// `--scale MIN,MAX` as a range (checked again with the whole augmentation when the run starts).
fn scale_range(s: &Option<Vec<f32>>) -> anyhow::Result<Option<[f32; 2]>> {
    match s.as_deref() {
        None => Ok(None),
        Some(&[lo, hi]) if lo > 0.0 && lo <= hi => Ok(Some([lo, hi])),
        Some(v) => anyhow::bail!("--scale {v:?}: expected MIN,MAX with 0 < MIN <= MAX"),
    }
}

/// The settings of a new run.
fn new_config(a: &Args) -> anyhow::Result<TrainConfig> {
    let holdout = match &a.fold {
        Some(f) => fold_classes(f)?,
        None => a.holdout.clone(),
    };
    let Some(textures) = a.textures.clone() else {
        anyhow::bail!("--textures DIR is required for a new run")
    };
    Ok(TrainConfig {
        textures,
        holdout,
        identity_mode: !a.class_identities,
        backbone: a.backbone.clone(),
        backbone_weights: a.backbone_weights.clone(),
        steps: a.steps,
        batch: a.batch,
        size: a.size.unwrap_or(256),
        kind: a.kind.unwrap_or_default(),
        threads: a.threads.unwrap_or(2),
        seed: a.seed,
        optim: OptimConfig {
            kind: a.optimizer,
            lr: a.lr.unwrap_or(1e-3),
            weight_decay: a.weight_decay,
            momentum: a.momentum,
            step_every: a.lr_step,
            gamma: a.lr_gamma,
            warmup: a.warmup,
            ..OptimConfig::default()
        },
        shared_embedding: a.shared_embedding,
        val_every: a.val_every,
        val_samples: a.val_samples,
        checkpoint_every: a.checkpoint_every,
        log_every: a.log_every,
        max_side: a.max_side,
        feature_warmup: a.feature_warmup,
        real_train: a.real_train.clone(),
        real_val: a.real_val.clone(),
        real_val_samples: a.real_val_samples,
        split_halves: a.split_halves,
        real_fabric_classes: a.real_fabric_classes,
        real_floor_classes: a.real_floor_classes,
        perspective: a.perspective.unwrap_or(0.0),
        colour: a.colour.unwrap_or(0.0),
        negatives: a.negatives.unwrap_or(0.0),
        rooms: a.rooms.unwrap_or(0.0),
        rooms_high: a.rooms_high.unwrap_or(0.0),
        scale_range: scale_range(&a.scale)?.unwrap_or(TrainConfig::default().scale_range),
        keep_points: a.keep_points,
        baseline_residual: a.baseline_residual.unwrap_or(0.0),
        ..TrainConfig::default()
    })
}

fn report(s: &RunSummary, out: &Path) {
    let t = s.per_step();
    let resumed = if s.steps_run == s.steps {
        String::new()
    } else {
        format!(" ({} in this run)", s.steps_run)
    };
    println!(
        "done: {} steps{resumed}, loss {:.4} -> {:.4}, {:.2} samples/s; per step: data {:.3} s, backbone {:.3} s (thread time), head forward {:.3} s, head backward {:.3} s, optimiser {:.3} s",
        s.steps,
        s.first_loss.unwrap_or(f64::NAN),
        s.last_loss.unwrap_or(f64::NAN),
        s.samples_per_s,
        t.data_s,
        t.backbone_s,
        t.head_fwd_s,
        t.head_bwd_s,
        t.optim_s
    );
    if let Some(v) = &s.last_val {
        println!("held-out mIoU {:.4} (val loss {:.4})", v.miou, v.loss);
        for (c, iou) in &v.per_class {
            println!(
                "  {c}: {}",
                iou.map(|x| format!("{x:.4}")).unwrap_or("-".into())
            );
        }
    }
    println!(
        "model: {}",
        mosts::train::checkpoint::model_path(out).display()
    );
}
