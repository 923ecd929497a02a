//! The committed training state: a model file and a small companion that together continue a
//! run on a fresh clone.
//!
//! A run directory's `checkpoint/state.safetensors` repeats the head parameters that the exported
//! model already holds. For the repository the state is split in two files:
//! * `M.safetensors`: the model exactly as `mosts train` exports it (backbone under `encode.`,
//!   head parameters and running statistics under the authors' names);
//! * `M.train.safetensors` ([`train_path_for`]): only the optimiser moments (`opt_m/<name>`, and
//!   `opt_v/<name>` for Adam, float32), with metadata `mosts.trainer.step`,
//!   `mosts.trainer.opt_t`, `mosts.trainer.config` (as in the run checkpoint) and
//!   `mosts.trainer.head_digest`: an FNV-1a 64 digest (16 hex digits) over the head's parameter and
//!   running-statistic tensors (sorted by name; each name, a zero byte, then its float32 values as
//!   little-endian bytes), which is how a model and a companion are checked to belong together.
//!
//! [`export_pair`] writes the pair from a run directory (refusing a `model.safetensors` that is
//! not from the checkpoint's step); [`load_pair`] restores a [`Trainer`] from it, with the head
//! taken from the model file.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::checkpoint::{model_path, state_path};
use super::optim::OptimizerKind;
use super::trainer::{TrainConfig, TrainError, Trainer};
use crate::nn::checkpoint::{read_safetensors, write_f32_safetensors, SafetensorsFile};

/// Metadata key of the head digest.
pub const DIGEST_KEY: &str = "mosts.trainer.head_digest";

/// The companion of model file `model` (`dir/M.safetensors` -> `dir/M.train.safetensors`).
pub fn train_path_for(model: &Path) -> PathBuf {
    let stem = model
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    model.with_file_name(format!("{stem}.train.safetensors"))
}

/// The model file of companion `train` (`dir/M.train.safetensors` -> `dir/M.safetensors`);
/// `None` when the name does not end in `.train.safetensors`.
pub fn model_path_for(train: &Path) -> Option<PathBuf> {
    let name = train.file_name()?.to_str()?;
    let stem = name.strip_suffix(".train.safetensors")?;
    Some(train.with_file_name(format!("{stem}.safetensors")))
}

/// Streaming FNV-1a 64.
struct Fnv(u64);

impl Fnv {
    fn new() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }
    fn eat(&mut self, bytes: &[u8]) {
        for b in bytes {
            self.0 ^= *b as u64;
            self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
        }
    }
}

/// Digest of named little-endian float32 tensors (sorted by name here).
fn digest<'a>(tensors: impl IntoIterator<Item = (&'a str, &'a [u8])>) -> String {
    let mut v: Vec<(&str, &[u8])> = tensors.into_iter().collect();
    v.sort_by(|a, b| a.0.cmp(b.0));
    let mut h = Fnv::new();
    for (name, bytes) in v {
        h.eat(name.as_bytes());
        h.eat(&[0]);
        h.eat(bytes);
    }
    format!("{:016x}", h.0)
}

/// The head digest of a trainer's current parameters and running statistics.
pub fn trainer_digest(trainer: &Trainer) -> String {
    let ps = &trainer.head.params;
    let bytes = |v: &[f32]| -> Vec<u8> { v.iter().flat_map(|x| x.to_le_bytes()).collect() };
    let owned: Vec<(&str, Vec<u8>)> = ps
        .names
        .iter()
        .zip(&ps.values)
        .chain(ps.buf_names.iter().zip(&ps.buffers))
        .map(|(n, v)| (n.as_str(), bytes(v)))
        .collect();
    digest(owned.iter().map(|(n, b)| (*n, b.as_slice())))
}

/// Digest of the tensors `names` as stored in `file` (an error naming `path` when one is
/// missing or not float32).
fn file_digest(file: &SafetensorsFile, names: &[&str], path: &Path) -> Result<String, TrainError> {
    let mut items = Vec::with_capacity(names.len());
    for n in names {
        let t = file
            .tensors
            .get(*n)
            .ok_or_else(|| TrainError::BadCheckpoint {
                path: path.to_path_buf(),
                message: format!("tensor {n} missing"),
            })?;
        if t.dtype != crate::nn::checkpoint::DType::F32 {
            return Err(TrainError::BadCheckpoint {
                path: path.to_path_buf(),
                message: format!("tensor {n} is {:?}, expected F32", t.dtype),
            });
        }
        items.push((*n, t.data.as_slice()));
    }
    Ok(digest(items))
}

/// What [`export_pair`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct PairSummary {
    /// The model file.
    pub model: PathBuf,
    /// The companion.
    pub train: PathBuf,
    /// Step the pair continues from.
    pub step: u64,
    /// Head digest.
    pub digest: String,
}

/// Write the committed pair for run directory `run` as `model_out` (a copy of the run's
/// `model.safetensors`) and [`train_path_for`]`(model_out)`. Fails, naming the file, when the
/// run's model does not hold the checkpoint's head (e.g. exported at another step).
pub fn export_pair(run: &Path, model_out: &Path) -> Result<PairSummary, TrainError> {
    let sp = state_path(run);
    let mp = model_path(run);
    let state = read_safetensors(&sp)?;
    let model = read_safetensors(&mp)?;
    let mut head_names = Vec::new();
    let mut state_items = Vec::new();
    let mut moments: Vec<(String, Vec<usize>, Vec<f32>)> = Vec::new();
    for (name, t) in &state.tensors {
        if let Some(n) = name
            .strip_prefix("param/")
            .or_else(|| name.strip_prefix("buffer/"))
        {
            head_names.push(n);
            state_items.push((n, t.data.as_slice()));
        } else if name.starts_with("opt_m/") || name.starts_with("opt_v/") {
            let v = t.to_f32().ok_or_else(|| TrainError::BadCheckpoint {
                path: sp.clone(),
                message: format!("tensor {name} is not float"),
            })?;
            moments.push((name.clone(), t.shape.clone(), v));
        }
    }
    let want = digest(state_items);
    let got = file_digest(&model, &head_names, &mp)?;
    if want != got {
        return Err(TrainError::BadCheckpoint {
            path: mp,
            message: format!(
                "its head (digest {got}) is not the head of {} (digest {want}); export the model \
                 at the checkpoint's step",
                sp.display()
            ),
        });
    }
    let mut meta = BTreeMap::new();
    for key in [
        "mosts.trainer.step",
        "mosts.trainer.opt_t",
        "mosts.trainer.config",
    ] {
        let v = state
            .metadata
            .get(key)
            .ok_or_else(|| TrainError::BadCheckpoint {
                path: sp.clone(),
                message: format!("metadata {key} missing"),
            })?;
        meta.insert(key.to_string(), v.clone());
    }
    let step: u64 = meta["mosts.trainer.step"]
        .parse()
        .map_err(|_| TrainError::BadCheckpoint {
            path: sp.clone(),
            message: "metadata mosts.trainer.step is not an integer".into(),
        })?;
    meta.insert(DIGEST_KEY.into(), want.clone());
    if let Some(dir) = model_out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| TrainError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
    }
    let tp = train_path_for(model_out);
    // Copy the model through a temporary name so a reader never sees half a file.
    let tmp = model_out.with_extension("safetensors.tmp");
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| TrainError::Io { path, source }
    };
    std::fs::copy(&mp, &tmp).map_err(io(&tmp))?;
    std::fs::rename(&tmp, model_out).map_err(io(model_out))?;
    let items = moments
        .iter()
        .map(|(n, s, d)| (n.as_str(), s.as_slice(), d.as_slice()));
    write_f32_safetensors(&tp, items, &meta)?;
    Ok(PairSummary {
        model: model_out.to_path_buf(),
        train: tp,
        step,
        digest: want,
    })
}

/// The config stored in companion `train` (`mosts.trainer.config`).
pub fn read_pair_config(train: &Path) -> Result<TrainConfig, TrainError> {
    let file = read_safetensors(train)?;
    let text =
        file.metadata
            .get("mosts.trainer.config")
            .ok_or_else(|| TrainError::BadCheckpoint {
                path: train.to_path_buf(),
                message: "metadata mosts.trainer.config missing".into(),
            })?;
    serde_json::from_str(text).map_err(|e| TrainError::BadCheckpoint {
        path: train.to_path_buf(),
        message: format!("mosts.trainer.config: {e}"),
    })
}

/// The head's parameter and running-statistic names for `cfg` (they depend on the embedding
/// layout only, not on the backbone's channels, so a head with one-channel features names them).
fn head_names(cfg: &TrainConfig) -> Vec<String> {
    let one = crate::nn::features::Shape { h: 1, w: 1, c: 1 };
    let head = super::head::TrainHead::new([one; 4], 32, cfg.shared_embedding, 0);
    let ps = head.params;
    ps.names.into_iter().chain(ps.buf_names).collect()
}

/// Fail, naming `train`, unless companion `train` belongs to model file `model` (its head digest
/// is the model's), for a run with settings `cfg` (the companion's). Needs only the two files:
/// `mosts train --resume` checks this before loading textures or building the trainer.
pub fn check_pair(cfg: &TrainConfig, model: &Path, train: &Path) -> Result<(), TrainError> {
    let mf = read_safetensors(model)?;
    let tf = read_safetensors(train)?;
    let names = head_names(cfg);
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    check_digest(&mf, &tf, &names, model, train)
}

fn check_digest(
    mf: &SafetensorsFile,
    tf: &SafetensorsFile,
    names: &[&str],
    model: &Path,
    train: &Path,
) -> Result<(), TrainError> {
    let stored = tf
        .metadata
        .get(DIGEST_KEY)
        .ok_or_else(|| TrainError::BadCheckpoint {
            path: train.to_path_buf(),
            message: format!("metadata {DIGEST_KEY} missing"),
        })?
        .clone();
    let got = file_digest(mf, names, model)?;
    if got != stored {
        return Err(TrainError::BadCheckpoint {
            path: train.to_path_buf(),
            message: format!(
                "does not belong to {}: it was written for a head with digest {stored}, the model's \
                 head has digest {got} (export both files together with `mosts train --export`)",
                model.display()
            ),
        });
    }
    Ok(())
}

/// Restore `trainer` (built from the companion's config, possibly with other paths, size or
/// threads) from model file `model` and companion `train`: head parameters and running
/// statistics from the model, optimiser moments, step and optimiser step from the companion.
/// Fails naming the companion when the two do not belong together.
pub fn load_pair(trainer: &mut Trainer, model: &Path, train: &Path) -> Result<(), TrainError> {
    let mf = read_safetensors(model)?;
    let tf = read_safetensors(train)?;
    let ps = &trainer.head.params;
    let names: Vec<&str> = ps
        .names
        .iter()
        .chain(&ps.buf_names)
        .map(String::as_str)
        .collect();
    check_digest(&mf, &tf, &names, model, train)?;
    let get = |file: &SafetensorsFile, path: &Path, name: &str, len: usize| {
        let bad = |message: String| TrainError::BadCheckpoint {
            path: path.to_path_buf(),
            message,
        };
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
        ps.values[i] = get(&mf, model, &n, len)?;
        trainer.opt.m[i] = get(&tf, train, &format!("opt_m/{n}"), len)?;
        if adam {
            trainer.opt.v[i] = get(&tf, train, &format!("opt_v/{n}"), len)?;
        }
    }
    for i in 0..ps.buf_names.len() {
        let n = ps.buf_names[i].clone();
        ps.buffers[i] = get(&mf, model, &n, ps.buffers[i].len())?;
    }
    let num = |key: &str| -> Result<u64, TrainError> {
        tf.metadata
            .get(key)
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| TrainError::BadCheckpoint {
                path: train.to_path_buf(),
                message: format!("metadata {key} missing or not an integer"),
            })
    };
    trainer.step = num("mosts.trainer.step")?;
    trainer.opt.t = num("mosts.trainer.opt_t")?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn companion_names() {
        let m = Path::new("fixtures/models/v2.safetensors");
        let t = train_path_for(m);
        assert_eq!(t, Path::new("fixtures/models/v2.train.safetensors"));
        assert_eq!(model_path_for(&t).as_deref(), Some(m));
        assert_eq!(model_path_for(Path::new("x/state.safetensors")), None);
    }

    #[test]
    fn committed_companion_config_still_loads() {
        // Written before `feature_warmup` existed: the field defaults to 0 (image space only).
        let t = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/models/v2.train.safetensors");
        let cfg = read_pair_config(&t).expect("committed companion config");
        assert_eq!(cfg.feature_warmup, 0);
        assert!(cfg.steps > 0);
    }

    #[test]
    fn digest_depends_on_names_values_not_order() {
        let a = [1.0f32, 2.0].map(f32::to_le_bytes).concat();
        let b = [1.0f32, 2.5].map(f32::to_le_bytes).concat();
        let d1 = digest([("x", a.as_slice()), ("y", b.as_slice())]);
        let d2 = digest([("y", b.as_slice()), ("x", a.as_slice())]);
        assert_eq!(d1, d2);
        assert_ne!(d1, digest([("x", b.as_slice()), ("y", a.as_slice())]));
        assert_ne!(d1, digest([("x", a.as_slice()), ("z", b.as_slice())]));
        assert_eq!(d1.len(), 16);
    }
}
