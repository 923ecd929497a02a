//! The training run around [`Trainer`]: resume, periodic logging, validation, checkpoints, model
//! export and the plot (the run directory layout is in [`super::checkpoint`]).

use std::path::{Path, PathBuf};
use std::time::Instant;

use super::checkpoint::{export_model, load_state, model_path, read_config, save_state};
use super::collage::CollageKind;
use super::committed::{check_pair, load_pair, read_pair_config};
use super::frozen::BackboneWeights;
use super::log::{progress_line, read_real_baseline, CsvLog, LogRow, RealLog, RealRow};
use super::trainer::{PartTimes, TrainConfig, TrainError, Trainer, ValReport};

/// What a finished run reports.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSummary {
    /// Steps done in total.
    pub steps: u64,
    /// Steps done by this invocation (`steps` less the step it resumed from).
    pub steps_run: u64,
    /// Mean loss of the first logged window of this invocation.
    pub first_loss: Option<f64>,
    /// Mean loss of the last logged window.
    pub last_loss: Option<f64>,
    /// Last validation, if any.
    pub last_val: Option<ValReport>,
    /// Samples per second over this invocation (wall clock, validation excluded).
    pub samples_per_s: f64,
    /// Part times of this invocation.
    pub times: PartTimes,
}

impl RunSummary {
    /// This invocation's part times per step it ran (all zero when it ran none).
    pub fn per_step(&self) -> PartTimes {
        let n = self.steps_run.max(1) as f64;
        let t = self.times;
        PartTimes {
            data_s: t.data_s / n,
            backbone_s: t.backbone_s / n,
            fetch_wall_s: t.fetch_wall_s / n,
            head_fwd_s: t.head_fwd_s / n,
            head_bwd_s: t.head_bwd_s / n,
            optim_s: t.optim_s / n,
        }
    }
}

/// Settings a resumed run may change: the stored paths are absolute to the machine that wrote
/// them, and the input size and thread count do not change the head's parameters (a different
/// thread count or size gives a different, equally valid continuation; the same ones continue bit
/// for bit). A new base learning rate (e.g. lower, to settle a long constant-rate run) applies
/// from the resume step on and is stored with the run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Overrides {
    /// Texture folder.
    pub textures: Option<PathBuf>,
    /// Backbone weights (backbone file or model file).
    pub backbone_weights: Option<PathBuf>,
    /// Input side.
    pub size: Option<usize>,
    /// Threads.
    pub threads: Option<usize>,
    /// Base learning rate (the schedule's `lr`).
    pub lr: Option<f32>,
    /// Add the real training photos of this root (changes the data stream from here on).
    pub real_train: Option<PathBuf>,
    /// Validate on the real held-out sets of this root.
    pub real_val: Option<PathBuf>,
    /// Split photos into disjoint halves (changes the data stream from here on).
    pub split_halves: Option<bool>,
    /// Fabric photos match their whole class (changes the data stream from here on).
    pub real_fabric_classes: Option<bool>,
    /// Floor photos match their whole floor class (changes the data stream from here on).
    pub real_floor_classes: Option<bool>,
    /// Perspective-view probability (changes the data stream from here on).
    pub perspective: Option<f32>,
    /// Colour-change probability (changes the data stream from here on).
    pub colour: Option<f32>,
    /// Negative-collage probability (changes the data stream and the loss from here on).
    pub negatives: Option<f32>,
    /// Room-sample probability (changes the data stream from here on).
    pub rooms: Option<f32>,
    /// High-view probability of room samples (changes the data stream from here on).
    pub rooms_high: Option<f32>,
    /// Crop scale range (changes the data stream from here on).
    pub scale_range: Option<[f32; 2]>,
    /// Keep every validation point's model from here on (does not change the weights).
    pub keep_points: Option<bool>,
    /// Baseline residual scale from here on (changes the output; the weights are kept).
    pub baseline_residual: Option<f32>,
    /// Collage kind (changes the data stream from here on).
    pub kind: Option<CollageKind>,
}

impl Overrides {
    fn apply(&self, cfg: &mut TrainConfig) {
        if let Some(t) = &self.textures {
            cfg.textures = t.clone();
        }
        if let Some(b) = &self.backbone_weights {
            cfg.backbone_weights = Some(b.clone());
        }
        if let Some(s) = self.size {
            cfg.size = s;
        }
        if let Some(t) = self.threads {
            cfg.threads = t;
        }
        if let Some(lr) = self.lr {
            cfg.optim.lr = lr;
        }
        if let Some(r) = &self.real_train {
            cfg.real_train = Some(r.clone());
        }
        if let Some(r) = &self.real_val {
            cfg.real_val = Some(r.clone());
        }
        if let Some(s) = self.split_halves {
            cfg.split_halves = s;
        }
        if let Some(f) = self.real_fabric_classes {
            cfg.real_fabric_classes = f;
        }
        if let Some(f) = self.real_floor_classes {
            cfg.real_floor_classes = f;
        }
        if let Some(p) = self.perspective {
            cfg.perspective = p;
        }
        if let Some(c) = self.colour {
            cfg.colour = c;
        }
        if let Some(p) = self.negatives {
            cfg.negatives = p;
        }
        if let Some(p) = self.rooms {
            cfg.rooms = p;
        }
        if let Some(p) = self.rooms_high {
            cfg.rooms_high = p;
        }
        if let Some(r) = self.scale_range {
            cfg.scale_range = r;
        }
        if let Some(k) = self.keep_points {
            cfg.keep_points = k;
        }
        if let Some(s) = self.baseline_residual {
            cfg.baseline_residual = s;
        }
        if let Some(k) = self.kind {
            cfg.kind = k;
        }
    }
}

/// Where a run starts.
#[derive(Debug, Clone, PartialEq)]
pub enum Start {
    /// A new run with these settings.
    New(TrainConfig),
    /// Continue the run in the output directory (its stored settings, with `steps` as the new
    /// total and the overrides applied).
    ResumeDir {
        /// New total steps.
        steps: u64,
        /// Changed settings.
        overrides: Overrides,
    },
    /// Continue from a committed pair (`super::committed`) into a new output directory. Without
    /// a backbone override the backbone comes from the model file itself.
    ResumePair {
        /// The model file (head parameters, running statistics, backbone).
        model: PathBuf,
        /// Its companion (optimiser state, step, settings).
        train: PathBuf,
        /// New total steps.
        steps: u64,
        /// Changed settings.
        overrides: Overrides,
    },
}

/// Train `cfg` into `out` (a new run), or continue the run in `out` when `resume` (its stored
/// config is used, with `steps` taken from `cfg`).
pub fn run(
    cfg: TrainConfig,
    out: &Path,
    resume: bool,
    progress: bool,
) -> Result<RunSummary, TrainError> {
    let start = if resume {
        Start::ResumeDir {
            steps: cfg.steps,
            overrides: Overrides::default(),
        }
    } else {
        Start::New(cfg)
    };
    run_from(start, out, progress)
}

/// Run from `start` into `out`.
pub fn run_from(start: Start, out: &Path, progress: bool) -> Result<RunSummary, TrainError> {
    std::fs::create_dir_all(out).map_err(|source| TrainError::Io {
        path: out.to_path_buf(),
        source,
    })?;
    let mut trainer = match start {
        Start::New(cfg) => Trainer::new(cfg)?,
        Start::ResumeDir { steps, overrides } => {
            let mut stored = read_config(out)?;
            stored.steps = steps;
            overrides.apply(&mut stored);
            let mut t = Trainer::new(stored)?;
            load_state(&mut t, out)?;
            t
        }
        Start::ResumePair {
            model,
            train,
            steps,
            overrides,
        } => {
            let mut stored = read_pair_config(&train)?;
            // A companion of another model is refused before textures and backbone are loaded.
            check_pair(&stored, &model, &train)?;
            stored.steps = steps;
            stored.backbone_weights = Some(model.clone());
            overrides.apply(&mut stored);
            let mut t = Trainer::new(stored)?;
            if overrides.backbone_weights.is_some() {
                check_same_backbone(&t, &model)?;
            }
            load_pair(&mut t, &model, &train)?;
            t
        }
    };
    let cfg = trainer.cfg.clone();
    let json = serde_json::to_string_pretty(&cfg).unwrap_or_default();
    let cfg_path = out.join("config.json");
    std::fs::write(&cfg_path, json).map_err(|source| TrainError::Io {
        path: cfg_path,
        source,
    })?;
    log::info!(
        "training {} head parameters on {} images ({} identities), held out {:?}, backbone {}",
        trainer.head.params.count(),
        trainer.train_set.images.len(),
        trainer.train_set.identities.len(),
        cfg.holdout,
        trainer.backbone.source
    );
    // The feature warm-up's one-off bank, outside the timed steps.
    let bank_s = trainer.prepare_feature_bank()?;
    if let (Some(secs), true) = (bank_s, progress) {
        eprintln!(
            "feature bank for the warm-up (steps {}..{}) built in {secs:.2} s",
            trainer.step, cfg.feature_warmup
        );
    }
    let mut csv = CsvLog::open(out, trainer.step)?;
    let mut real_log = if cfg.real_val.is_some() {
        Some(RealLog::open(out, trainer.step)?)
    } else {
        None
    };
    let mut best = read_best(out, &read_real_baseline(&out.join("real_baseline.csv")));
    let (mut first_loss, mut last_loss, mut last_val) = (None, None, None);
    let mut window_loss = 0.0;
    let mut window_steps = 0u64;
    let mut window_feature = 0u64;
    let mut window_start = Instant::now();
    let mut window_times = trainer.times;
    let mut train_wall = 0.0;
    let start_step = trainer.step;
    while trainer.step < cfg.steps {
        window_feature += u64::from(trainer.in_feature_phase());
        let r = trainer.train_step()?;
        window_loss += r.loss;
        window_steps += 1;
        let done = trainer.step;
        let last = done == cfg.steps;
        if done % cfg.log_every == 0 || last {
            let wall = window_start.elapsed().as_secs_f64();
            train_wall += wall;
            let sps = (window_steps as f64 * cfg.batch as f64) / wall.max(1e-9);
            let loss = window_loss / window_steps as f64;
            let t = trainer.times;
            let per = |a: f64, b: f64| (a - b) / window_steps as f64;
            let parts = [
                per(t.data_s, window_times.data_s),
                per(t.backbone_s, window_times.backbone_s),
                per(t.head_fwd_s, window_times.head_fwd_s),
                per(t.head_bwd_s, window_times.head_bwd_s),
                per(t.optim_s, window_times.optim_s),
            ];
            let val_point = (cfg.val_every > 0 && done % cfg.val_every == 0) || last;
            let val = if val_point { trainer.validate()? } else { None };
            if val_point && cfg.keep_points {
                // (export_model creates the folder.)
                export_model(&trainer, &out.join(POINTS_DIR).join(point_file_name(done)))?;
            }
            if let Some(v) = &val {
                log::info!(
                    "step {done}: held-out mIoU {:.4}, loss {:.4} ({:?})",
                    v.miou,
                    v.loss,
                    v.per_class
                );
            }
            if let (true, Some(log)) = (val_point, real_log.as_mut()) {
                let real = trainer.validate_real()?;
                let mut line = format!("step {done}: real held-out mIoU");
                for (name, v) in &real {
                    line.push_str(&format!(" {name} {:.1}", 100.0 * v.miou));
                    log.push(RealRow {
                        step: done,
                        samples: done * cfg.batch as u64,
                        set: name.to_string(),
                        miou: v.miou,
                        loss: v.loss,
                        per_class: v
                            .per_class
                            .iter()
                            .map(|(c, x)| format!("{c}={:.4}", x.unwrap_or(f64::NAN)))
                            .collect::<Vec<_>>()
                            .join(";"),
                    })?;
                }
                log.plot()?;
                let sets: Vec<(String, f64)> =
                    real.iter().map(|(n, v)| (n.to_string(), v.miou)).collect();
                let baseline = read_real_baseline(&out.join("real_baseline.csv"));
                let score = best_score(&sets, &baseline);
                if best.as_ref().is_none_or(|(_, b)| score.value > *b) {
                    export_model(&trainer, &out.join(BEST_MODEL))?;
                    write_best(out, done, &score, &sets)?;
                    best = Some((done, score.value));
                    line.push_str(" (best so far: best.safetensors)");
                }
                log::info!("{line}");
                if progress {
                    eprintln!("{line}");
                }
            }
            csv.push(LogRow {
                step: done,
                samples: done * cfg.batch as u64,
                loss,
                lr: r.lr,
                samples_per_s: sps,
                val_miou: val.as_ref().map(|v| v.miou),
                val_loss: val.as_ref().map(|v| v.loss),
                parts,
            })?;
            if progress {
                eprintln!(
                    "{}{}",
                    progress_line(done, cfg.steps, loss, r.lr, sps, cfg.batch),
                    match window_feature {
                        0 => String::new(),
                        f if f == window_steps => " [feature space]".into(),
                        f => format!(" [feature space: {f} of {window_steps} steps]"),
                    }
                );
            }
            first_loss.get_or_insert(loss);
            last_loss = Some(loss);
            if val.is_some() {
                last_val = val;
            }
            window_loss = 0.0;
            window_steps = 0;
            window_feature = 0;
            window_times = trainer.times;
            window_start = Instant::now();
        }
        if (cfg.checkpoint_every > 0 && done % cfg.checkpoint_every == 0) || last {
            save_state(&trainer, out)?;
            export_model(&trainer, &model_path(out))?;
            csv.plot()?;
        }
    }
    if trainer.step == start_step && last_val.is_none() {
        // Nothing to train (`--steps` at the checkpoint's step): evaluate the checkpoint, e.g.
        // at another `--size`.
        last_val = trainer.validate()?;
    }
    let samples = (trainer.step - start_step) as f64 * cfg.batch as f64;
    Ok(RunSummary {
        steps: trainer.step,
        steps_run: trainer.step - start_step,
        first_loss,
        last_loss,
        last_val,
        samples_per_s: samples / train_wall.max(1e-9),
        times: trainer.times,
    })
}

/// Folder of the run directory where `keep_points` keeps every validation point's model.
pub const POINTS_DIR: &str = "points";

/// File name of the model kept at `step` in [`POINTS_DIR`] (zero-padded, so names sort by step).
pub fn point_file_name(step: u64) -> String {
    format!("step-{step:06}.safetensors")
}

/// The model of the best real validation so far, in the run directory.
pub const BEST_MODEL: &str = "best.safetensors";

/// How `best.safetensors` is chosen among the validation points of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct BestScore {
    /// Larger is better.
    pub value: f64,
    /// What `value` is: [`CRITERION_MARGIN`] or [`CRITERION_MEAN`].
    pub criterion: &'static str,
}

/// The default-model gate's criterion: the smallest margin of a set's mIoU over the training-free
/// baseline of the same samples (`real_baseline.csv`), over every real set.
pub const CRITERION_MARGIN: &str = "smallest margin over the training-free baseline";
/// Without a baseline for every set: the mean mIoU of the sets.
pub const CRITERION_MEAN: &str = "mean mIoU of the real sets";

/// Score of one validation point: with a baseline for every set, the smallest margin over it
/// (the gate asks for a margin on *every* set, so a point that gains on one set by losing on
/// another is not better); otherwise the mean mIoU.
pub fn best_score(sets: &[(String, f64)], baseline: &[(String, f64)]) -> BestScore {
    let margins: Option<Vec<f64>> = sets
        .iter()
        .map(|(n, m)| baseline.iter().find(|(b, _)| b == n).map(|(_, b)| m - b))
        .collect();
    match margins {
        Some(m) if !m.is_empty() => BestScore {
            value: m.iter().copied().fold(f64::INFINITY, f64::min),
            criterion: CRITERION_MARGIN,
        },
        _ => BestScore {
            value: sets.iter().map(|(_, m)| m).sum::<f64>() / sets.len().max(1) as f64,
            criterion: CRITERION_MEAN,
        },
    }
}

/// `(step, score)` of `best.json` in `out`, when there is one, scored again from its per-set
/// mIoU by [`best_score`] (so a `best.json` written under another criterion compares fairly).
fn read_best(out: &Path, baseline: &[(String, f64)]) -> Option<(u64, f64)> {
    let text = std::fs::read_to_string(out.join("best.json")).ok()?;
    let j: serde_json::Value = serde_json::from_str(&text).ok()?;
    let sets: Vec<(String, f64)> = j["sets"]
        .as_object()?
        .iter()
        .filter_map(|(n, v)| Some((n.clone(), v.as_f64()?)))
        .collect();
    Some((j["step"].as_u64()?, best_score(&sets, baseline).value))
}

/// Write `best.json`: the step, the score and its criterion, and each set's mIoU.
fn write_best(
    out: &Path,
    step: u64,
    score: &BestScore,
    sets: &[(String, f64)],
) -> Result<(), TrainError> {
    let sets: serde_json::Map<String, serde_json::Value> = sets
        .iter()
        .map(|(n, v)| (n.clone(), serde_json::json!(v)))
        .collect();
    let j = serde_json::json!({
        "step": step,
        "score": score.value,
        "criterion": score.criterion,
        "sets": sets,
        "model": BEST_MODEL,
    });
    let path = out.join("best.json");
    std::fs::write(
        &path,
        serde_json::to_string_pretty(&j).unwrap_or_default() + "\n",
    )
    .map_err(|source| TrainError::Io { path, source })
}

/// Fail unless `trainer`'s backbone (loaded from an override) has the same tensors as the one in
/// `model`, which the head was trained on.
fn check_same_backbone(trainer: &Trainer, model: &Path) -> Result<(), TrainError> {
    let b = &trainer.backbone;
    let m = BackboneWeights::load(b.kind, model)?;
    let differs = b
        .tensors
        .iter()
        .find(|(name, t)| m.tensors.get(*name).is_none_or(|u| u.data != t.data))
        .map(|(name, _)| name.clone());
    match differs {
        None if b.mean == m.mean && b.std == m.std => Ok(()),
        other => Err(TrainError::BadCheckpoint {
            path: PathBuf::from(&b.source),
            message: format!(
                "is not the backbone of {} (first differing tensor: {}); leave out \
                 --backbone-weights to use the model's own",
                model.display(),
                other.unwrap_or_else(|| "mean/std".into())
            ),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn best_point_is_the_smallest_margin_over_the_baseline() {
        let sets = |a: f64, b: f64| vec![("fabric3".to_string(), a), ("floors3".to_string(), b)];
        let base = sets(0.34, 0.36);
        // A gain on one set bought by a loss on the other is not better.
        let even = best_score(&sets(0.39, 0.41), &base);
        let lopsided = best_score(&sets(0.38, 0.50), &base);
        assert_eq!(even.criterion, CRITERION_MARGIN);
        assert!((even.value - 0.05).abs() < 1e-12);
        assert!((lopsided.value - 0.04).abs() < 1e-12);
        assert!(even.value > lopsided.value);
        // Without a baseline for every set: the mean.
        let partial = vec![("fabric3".to_string(), 0.34)];
        let mean = best_score(&sets(0.4, 0.5), &partial);
        assert_eq!(mean.criterion, CRITERION_MEAN);
        assert!((mean.value - 0.45).abs() < 1e-12);
        // best.json is scored again under the current criterion.
        let dir = tempfile::tempdir().unwrap();
        write_best(dir.path(), 500, &mean, &sets(0.39, 0.41)).unwrap();
        let (step, v) = read_best(dir.path(), &base).unwrap();
        assert_eq!(step, 500);
        assert!((v - 0.05).abs() < 1e-12);
    }

    #[test]
    fn overrides_replace_only_what_is_given() {
        let mut cfg = TrainConfig::default();
        let before = cfg.clone();
        Overrides::default().apply(&mut cfg);
        assert_eq!(cfg, before);
        Overrides {
            lr: Some(2.5e-4),
            threads: Some(1),
            ..Overrides::default()
        }
        .apply(&mut cfg);
        assert_eq!(cfg.optim.lr, 2.5e-4);
        assert_eq!(cfg.threads, 1);
        assert_eq!(cfg.optim.warmup, before.optim.warmup);
        assert_eq!(cfg.textures, before.textures);
        assert_eq!(cfg.scale_range, [0.8, 1.25]);
        Overrides {
            scale_range: Some([0.5, 2.0]),
            ..Overrides::default()
        }
        .apply(&mut cfg);
        assert_eq!(cfg.scale_range, [0.5, 2.0]);
        assert_eq!(cfg.threads, 1);
        assert_eq!(cfg.kind, CollageKind::Perlin);
        Overrides {
            kind: Some(CollageKind::Mixed),
            ..Overrides::default()
        }
        .apply(&mut cfg);
        assert_eq!(cfg.kind, CollageKind::Mixed);
        assert_eq!(cfg.scale_range, [0.5, 2.0]);
    }

    #[test]
    fn settings_stored_before_the_scale_range_read_as_the_old_range() {
        let mut v = serde_json::to_value(TrainConfig::default()).expect("to json");
        v.as_object_mut().expect("object").remove("scale_range");
        let cfg: TrainConfig = serde_json::from_value(v).expect("from json");
        assert_eq!(cfg.scale_range, [0.8, 1.25]);
    }
}
