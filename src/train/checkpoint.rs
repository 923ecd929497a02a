//! Trainer checkpoints and model export.
//!
//! A run directory `OUT/` holds:
//! * `checkpoint/state.safetensors`: every head parameter (`param/<name>`), running statistic
//!   (`buffer/<name>`) and optimiser moment (`opt_m/<name>`, and `opt_v/<name>` for Adam) under
//!   the authors' names, float32; metadata `mosts.trainer.step` (next step), `mosts.trainer.opt_t`
//!   (optimiser steps taken) and `mosts.trainer.config` (the [`TrainConfig`] as JSON). The data
//!   stream is a pure function of (seed, step), so nothing else is needed to continue exactly.
//! * `model.safetensors`: the model for `nn::Engine::load`: backbone tensors under `encode.`,
//!   head tensors (with `shared_embedding` the one embedding is written under both
//!   `encode_texture` and `encode_texture1`), `mosts.*` metadata (kind `model`, backbone, input
//!   size, the backbone's mean/std, source).
//! * `train.csv`, `curves.png` (see `train::log`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::optim::OptimizerKind;
use super::trainer::{TrainConfig, TrainError, Trainer};
use crate::nn::checkpoint::{read_safetensors, write_f32_safetensors, Backbone, Kind, ModelMeta};
use crate::nn::weights::BackboneKind;

/// Checkpoint file inside a run directory.
pub fn state_path(out: &Path) -> PathBuf {
    out.join("checkpoint").join("state.safetensors")
}

/// Exported model inside a run directory.
pub fn model_path(out: &Path) -> PathBuf {
    out.join("model.safetensors")
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> TrainError + '_ {
    move |source| TrainError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn meta_backbone(kind: BackboneKind) -> Backbone {
    match kind {
        BackboneKind::MobileNetV3Large => Backbone::MobileNetV3Large,
        BackboneKind::MobileNetV2 => Backbone::MobileNetV2,
        BackboneKind::EfficientNetLite0 => Backbone::EfficientNetLite0,
    }
}

/// Write `trainer`'s state to `out/checkpoint/state.safetensors`.
pub fn save_state(trainer: &Trainer, out: &Path) -> Result<PathBuf, TrainError> {
    let path = state_path(out);
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    }
    let ps = &trainer.head.params;
    let mut names: Vec<String> = Vec::new();
    let mut shapes: Vec<Vec<usize>> = Vec::new();
    let mut data: Vec<&[f32]> = Vec::new();
    for (i, n) in ps.names.iter().enumerate() {
        names.push(format!("param/{n}"));
        shapes.push(ps.shapes[i].clone());
        data.push(&ps.values[i]);
        names.push(format!("opt_m/{n}"));
        shapes.push(ps.shapes[i].clone());
        data.push(&trainer.opt.m[i]);
        if let Some(v) = trainer.opt.v.get(i) {
            names.push(format!("opt_v/{n}"));
            shapes.push(ps.shapes[i].clone());
            data.push(v);
        }
    }
    for (i, n) in ps.buf_names.iter().enumerate() {
        names.push(format!("buffer/{n}"));
        shapes.push(vec![ps.buffers[i].len()]);
        data.push(&ps.buffers[i]);
    }
    let mut meta = BTreeMap::new();
    meta.insert("mosts.trainer.step".into(), trainer.step.to_string());
    meta.insert("mosts.trainer.opt_t".into(), trainer.opt.t.to_string());
    let cfg = serde_json::to_string(&trainer.cfg).map_err(|e| TrainError::BadCheckpoint {
        path: path.clone(),
        message: e.to_string(),
    })?;
    meta.insert("mosts.trainer.config".into(), cfg);
    let items = names
        .iter()
        .zip(&shapes)
        .zip(&data)
        .map(|((n, s), d)| (n.as_str(), s.as_slice(), *d));
    write_f32_safetensors(&path, items, &meta)?;
    Ok(path)
}

/// The config stored in a run directory's checkpoint.
pub fn read_config(out: &Path) -> Result<TrainConfig, TrainError> {
    let path = state_path(out);
    let file = read_safetensors(&path)?;
    let text =
        file.metadata
            .get("mosts.trainer.config")
            .ok_or_else(|| TrainError::BadCheckpoint {
                path: path.clone(),
                message: "metadata mosts.trainer.config missing".into(),
            })?;
    serde_json::from_str(text).map_err(|e| TrainError::BadCheckpoint {
        path,
        message: format!("mosts.trainer.config: {e}"),
    })
}

/// Restore parameters, running statistics, optimiser state and step from `out`'s checkpoint
/// into a trainer built from the same config.
pub fn load_state(trainer: &mut Trainer, out: &Path) -> Result<(), TrainError> {
    let path = state_path(out);
    let file = read_safetensors(&path)?;
    let bad = |message: String| TrainError::BadCheckpoint {
        path: path.clone(),
        message,
    };
    let get = |name: &str, len: usize| -> Result<Vec<f32>, TrainError> {
        let t = file
            .tensors
            .get(name)
            .ok_or_else(|| bad(format!("tensor {name} missing")))?;
        let v = t
            .to_f32()
            .ok_or_else(|| bad(format!("tensor {name} is not float")))?;
        if v.len() != len {
            return Err(bad(format!(
                "tensor {name} has {} values, expected {len}",
                v.len()
            )));
        }
        Ok(v)
    };
    let adam = trainer.opt.cfg.kind == OptimizerKind::Adam;
    let ps = &mut trainer.head.params;
    for i in 0..ps.names.len() {
        let n = ps.names[i].clone();
        let len = ps.values[i].len();
        ps.values[i] = get(&format!("param/{n}"), len)?;
        trainer.opt.m[i] = get(&format!("opt_m/{n}"), len)?;
        if adam {
            trainer.opt.v[i] = get(&format!("opt_v/{n}"), len)?;
        }
    }
    for i in 0..ps.buf_names.len() {
        let n = ps.buf_names[i].clone();
        ps.buffers[i] = get(&format!("buffer/{n}"), ps.buffers[i].len())?;
    }
    let num = |key: &str| -> Result<u64, TrainError> {
        file.metadata
            .get(key)
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| bad(format!("metadata {key} missing or not an integer")))
    };
    trainer.step = num("mosts.trainer.step")?;
    trainer.opt.t = num("mosts.trainer.opt_t")?;
    Ok(())
}

/// The (name, PyTorch shape, values) list of the model file `nn::Engine::load` reads.
pub fn model_tensors(trainer: &Trainer) -> Vec<(String, Vec<usize>, Vec<f32>)> {
    let mut out = Vec::new();
    for (name, t) in &trainer.backbone.tensors {
        out.push((format!("encode.{name}"), t.shape.clone(), t.data.clone()));
    }
    let ps = &trainer.head.params;
    let mut push = |name: &str, shape: Vec<usize>, data: &[f32]| {
        out.push((name.to_string(), shape.clone(), data.to_vec()));
        if trainer.head.shared {
            if let Some(rest) = name.strip_prefix("encode_texture.") {
                out.push((format!("encode_texture1.{rest}"), shape, data.to_vec()));
            }
        }
    };
    for i in 0..ps.names.len() {
        push(&ps.names[i], ps.shapes[i].clone(), &ps.values[i]);
    }
    for i in 0..ps.buf_names.len() {
        push(&ps.buf_names[i], vec![ps.buffers[i].len()], &ps.buffers[i]);
    }
    out
}

/// Write the model for `nn::Engine::load` to `path`.
pub fn export_model(trainer: &Trainer, path: &Path) -> Result<(), TrainError> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    }
    let tensors = model_tensors(trainer);
    let b = &trainer.backbone;
    let normalised = b.mean != [0.0; 3] || b.std != [1.0; 3];
    let meta = ModelMeta {
        kind: Kind::Model,
        backbone: meta_backbone(b.kind),
        input_size: trainer.cfg.size as u32,
        mean: normalised.then_some(b.mean),
        std: normalised.then_some(b.std),
        source: format!("mosts train, step {}, backbone {}", trainer.step, b.source),
    };
    let items = tensors
        .iter()
        .map(|(n, s, d)| (n.as_str(), s.as_slice(), d.as_slice()));
    let mut map = meta.to_map();
    if trainer.cfg.baseline_residual > 0.0 {
        map.insert(
            crate::nn::weights::RESIDUAL_KEY.into(),
            trainer.cfg.baseline_residual.to_string(),
        );
    }
    write_f32_safetensors(path, items, &map)?;
    Ok(())
}
