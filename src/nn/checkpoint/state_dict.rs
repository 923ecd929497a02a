//! Finding the `state_dict` inside a loaded checkpoint and materialising its tensors.
//!
//! Input: the pickle's root value. A bare state_dict (a dict whose values are all tensors) is used
//! as it is; otherwise the first dict of tensors under a known key (`state_dict`, `model`,
//! `model_state_dict`, `net`, ...) is taken, searching nested dicts under those keys a few levels
//! deep. Output: a [`StateDict`] in file order; a `module.` prefix (DataParallel) is stripped when
//! every key has it.

use super::pickle::{describe, Object, Value};
use super::torch::Loaded;
use super::{CheckpointError, Tensor};

/// Keys under which checkpoints commonly keep their state_dict, in the order they are tried.
pub const STATE_DICT_KEYS: &[&str] = &[
    "state_dict",
    "model_state_dict",
    "model",
    "net",
    "network",
    "state",
    "weights",
    "params",
    "module",
    "ema",
];
/// How many levels of known keys are searched.
const MAX_DEPTH: usize = 3;

/// Named tensors of a checkpoint, in the order the checkpoint lists them.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StateDict {
    /// (name, tensor) pairs, names as the checkpoint spells them (after `module.` stripping).
    pub tensors: Vec<(String, Tensor)>,
    /// Where the state_dict was found: empty for a bare state_dict, else the key path
    /// (for example `["checkpoint", "state_dict"]`).
    pub found_under: Vec<String>,
    /// Whether a `module.` prefix was stripped from every name.
    pub stripped_module_prefix: bool,
}

impl StateDict {
    /// The tensor called `name`.
    pub fn get(&self, name: &str) -> Option<&Tensor> {
        self.tensors.iter().find(|(n, _)| n == name).map(|(_, t)| t)
    }
    /// Tensor names in order.
    pub fn names(&self) -> Vec<&str> {
        self.tensors.iter().map(|(n, _)| n.as_str()).collect()
    }
}

/// The dict entries of an arena object, if it is a dict.
fn dict<'a>(arena: &'a [Object], v: &Value) -> Option<&'a [(Value, Value)]> {
    match v {
        Value::Obj(i) => match arena.get(*i) {
            Some(Object::Dict(d)) => Some(d),
            _ => None,
        },
        _ => None,
    }
}

/// A dict with string keys whose values are all tensors (and at least one).
fn as_tensor_dict(arena: &[Object], v: &Value) -> Option<Vec<(String, usize)>> {
    let d = dict(arena, v)?;
    if d.is_empty() {
        return None;
    }
    d.iter()
        .map(|(k, v)| match (k, v) {
            (Value::Str(k), Value::Tensor(t)) => Some((k.to_string(), *t)),
            _ => None,
        })
        .collect()
}

fn find(
    arena: &[Object],
    v: &Value,
    depth: usize,
    path: &mut Vec<String>,
) -> Option<Vec<(String, usize)>> {
    if let Some(t) = as_tensor_dict(arena, v) {
        return Some(t);
    }
    if depth == MAX_DEPTH {
        return None;
    }
    let d = dict(arena, v)?;
    for key in STATE_DICT_KEYS {
        let hit = d
            .iter()
            .find(|(k, _)| matches!(k, Value::Str(s) if &**s == *key));
        if let Some((_, inner)) = hit {
            path.push((*key).to_string());
            if let Some(t) = find(arena, inner, depth + 1, path) {
                return Some(t);
            }
            path.pop();
        }
    }
    None
}

/// Locate the state_dict in `loaded` and materialise its tensors.
pub(crate) fn extract(mut loaded: Loaded<'_>, file: &str) -> Result<StateDict, CheckpointError> {
    let root = loaded.pickled.root.clone().unwrap_or(Value::None);
    let arena = &loaded.pickled.arena;
    let mut path = Vec::new();
    let Some(entries) = find(arena, &root, 0, &mut path) else {
        let keys = match dict(arena, &root) {
            Some(d) => d
                .iter()
                .map(|(k, v)| format!("{} ({})", describe(k, arena), v.kind(arena)))
                .collect(),
            None => vec![format!(
                "<the checkpoint is a {}, not a dict>",
                root.kind(arena)
            )],
        };
        let searched = STATE_DICT_KEYS.iter().map(|s| (*s).to_string()).collect();
        return Err(CheckpointError::NoStateDict {
            file: file.to_string(),
            searched,
            keys,
        });
    };
    let strip = entries.iter().all(|(n, _)| n.starts_with("module."));
    let mut tensors = Vec::with_capacity(entries.len());
    for (name, t) in entries {
        let name = if strip {
            name["module.".len()..].to_string()
        } else {
            name
        };
        if tensors.iter().any(|(n, _): &(String, Tensor)| *n == name) {
            return Err(CheckpointError::Tensor {
                file: file.to_string(),
                tensor: name,
                what: "appears twice".into(),
            });
        }
        let tensor = loaded.materialize(t, &name, file)?;
        tensors.push((name, tensor));
    }
    Ok(StateDict {
        tensors,
        found_under: path,
        stripped_module_prefix: strip,
    })
}
