//! The training run around [`Trainer`]: resume, periodic logging, validation, checkpoints, model
//! export and the plot (the run directory layout is in [`super::checkpoint`]).

use std::path::Path;
use std::time::Instant;

use super::checkpoint::{export_model, load_state, model_path, read_config, save_state};
use super::log::{progress_line, CsvLog, LogRow};
use super::trainer::{PartTimes, TrainConfig, TrainError, Trainer, ValReport};

/// What a finished run reports.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSummary {
    /// Steps done in total.
    pub steps: u64,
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

/// Train `cfg` into `out` (a new run), or continue the run in `out` when `resume` (its stored
/// config is used, with `steps` taken from `cfg`).
pub fn run(
    cfg: TrainConfig,
    out: &Path,
    resume: bool,
    progress: bool,
) -> Result<RunSummary, TrainError> {
    std::fs::create_dir_all(out).map_err(|source| TrainError::Io {
        path: out.to_path_buf(),
        source,
    })?;
    let mut trainer = if resume {
        let mut stored = read_config(out)?;
        stored.steps = cfg.steps;
        let mut t = Trainer::new(stored)?;
        load_state(&mut t, out)?;
        t
    } else {
        Trainer::new(cfg)?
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
    let mut csv = CsvLog::open(out, trainer.step)?;
    let (mut first_loss, mut last_loss, mut last_val) = (None, None, None);
    let mut window_loss = 0.0;
    let mut window_steps = 0u64;
    let mut window_start = Instant::now();
    let mut window_times = trainer.times;
    let mut train_wall = 0.0;
    let start_step = trainer.step;
    while trainer.step < cfg.steps {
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
            let val = if (cfg.val_every > 0 && done % cfg.val_every == 0) || last {
                trainer.validate()?
            } else {
                None
            };
            if let Some(v) = &val {
                log::info!(
                    "step {done}: held-out mIoU {:.4}, loss {:.4} ({:?})",
                    v.miou,
                    v.loss,
                    v.per_class
                );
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
                    "{}",
                    progress_line(done, cfg.steps, loss, r.lr, sps, cfg.batch)
                );
            }
            first_loss.get_or_insert(loss);
            last_loss = Some(loss);
            if val.is_some() {
                last_val = val;
            }
            window_loss = 0.0;
            window_steps = 0;
            window_times = trainer.times;
            window_start = Instant::now();
        }
        if (cfg.checkpoint_every > 0 && done % cfg.checkpoint_every == 0) || last {
            save_state(&trainer, out)?;
            export_model(&trainer, &model_path(out))?;
            csv.plot()?;
        }
    }
    let samples = (trainer.step - start_step) as f64 * cfg.batch as f64;
    Ok(RunSummary {
        steps: trainer.step,
        first_loss,
        last_loss,
        last_val,
        samples_per_s: samples / train_wall.max(1e-9),
        times: trainer.times,
    })
}
