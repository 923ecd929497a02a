//! The allow-list of globals a state_dict pickle may name, and what "calling" them means.
//!
//! Input: `GLOBAL`/`STACK_GLOBAL` names, `REDUCE` arguments and `BINPERSID` ids from the
//! interpreter in `mod.rs`. Output: inert markers ([`Global`]), dicts, and records of storages
//! ([`StorageRef`]) and tensor views ([`TensorRef`]). Nothing here runs code from the file: every
//! "call" is one of the few constructors a `state_dict` needs, checked argument by argument.

use std::rc::Rc;

use super::{bad, describe, Machine, Object, Res, Value};
use crate::nn::checkpoint::DType;

/// The classes and functions a `state_dict` pickle may name. Each is an inert marker.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Global {
    /// `collections.OrderedDict`.
    OrderedDict,
    /// `torch._utils._rebuild_tensor` (storage, offset, size, stride).
    RebuildTensor,
    /// `torch._utils._rebuild_tensor_v2` (storage, offset, size, stride, requires_grad, hooks[, metadata]).
    RebuildTensorV2,
    /// `torch._utils._rebuild_parameter` (data, requires_grad, hooks).
    RebuildParameter,
    /// `torch._utils._rebuild_parameter_with_state` (data, requires_grad, hooks, state).
    RebuildParameterWithState,
    /// `torch._utils._rebuild_from_type_v2` (func, type, args, state).
    RebuildFromTypeV2,
    /// `torch.Tensor` or `torch.nn.parameter.Parameter`, only as the type argument above.
    TensorType,
    /// `torch.Size`: a tuple.
    TorchSize,
    /// A typed storage class such as `torch.FloatStorage`.
    Storage(DType),
    /// `_codecs.encode` (how protocol 2 pickles `bytes`): only `(str, "latin1")`.
    CodecsEncode,
}

/// Resolve `module.name` against the allow-list.
pub(super) fn resolve_global(module: &str, name: &str) -> Option<Global> {
    let g = match (module, name) {
        ("collections", "OrderedDict") => Global::OrderedDict,
        ("torch._utils", "_rebuild_tensor") => Global::RebuildTensor,
        ("torch._utils", "_rebuild_tensor_v2") => Global::RebuildTensorV2,
        ("torch._utils", "_rebuild_parameter") => Global::RebuildParameter,
        ("torch._utils", "_rebuild_parameter_with_state") => Global::RebuildParameterWithState,
        ("torch._utils", "_rebuild_from_type_v2") => Global::RebuildFromTypeV2,
        ("torch", "Tensor") | ("torch.nn.parameter", "Parameter") => Global::TensorType,
        ("torch", "Size") => Global::TorchSize,
        ("_codecs", "encode") => Global::CodecsEncode,
        ("torch", storage) | ("torch.storage", storage) => Global::Storage(storage_dtype(storage)?),
        _ => return None,
    };
    Some(g)
}

/// The element type of a typed storage class name.
fn storage_dtype(name: &str) -> Option<DType> {
    Some(match name {
        "FloatStorage" => DType::F32,
        "DoubleStorage" => DType::F64,
        "HalfStorage" => DType::F16,
        "BFloat16Storage" => DType::BF16,
        "LongStorage" => DType::I64,
        "IntStorage" => DType::I32,
        "ShortStorage" => DType::I16,
        "CharStorage" => DType::I8,
        "ByteStorage" | "UntypedStorage" => DType::U8,
        "BoolStorage" => DType::Bool,
        _ => return None,
    })
}

/// A storage named by a persistent id `('storage', type, key, location, numel[, view])`.
#[derive(Debug, Clone)]
pub(crate) struct StorageRef {
    /// Element type.
    pub dtype: DType,
    /// Key: the record name in a zip file, the (root) storage key in a legacy file.
    pub key: String,
    /// Number of elements the pickle declares (of the root storage, for legacy views).
    pub numel: u64,
    /// Legacy storage views of the root storage `key`: (view key, offset in elements, length in
    /// elements). The tensor sees only that slice.
    pub view: Option<(String, u64, u64)>,
    /// Byte offset of the persistent id in the pickle, for error messages.
    pub offset: u64,
}

/// A tensor view of a storage, as `_rebuild_tensor_v2` describes it.
#[derive(Debug, Clone)]
pub(crate) struct TensorRef {
    /// Index into [`Pickled::storages`].
    pub storage: usize,
    /// Offset of the first element, in elements.
    pub offset: u64,
    /// Shape.
    pub shape: Vec<u64>,
    /// Strides, in elements.
    pub stride: Vec<u64>,
    /// Byte offset of the REDUCE that made it, for error messages.
    pub pickle_offset: u64,
}

impl Machine<'_> {
    pub(super) fn tuple_items(&self, v: &Value, at: usize, what: &str) -> Res<Vec<Value>> {
        match v {
            Value::Obj(i) => match self.out.arena.get(*i) {
                Some(Object::Tuple(t)) | Some(Object::List(t)) => Ok(t.clone()),
                _ => bad(at, format!("{what}: expected a tuple")),
            },
            _ => bad(
                at,
                format!(
                    "{what}: expected a tuple, found {}",
                    v.kind(&self.out.arena)
                ),
            ),
        }
    }

    pub(super) fn uint(&self, v: &Value, at: usize, what: &str) -> Res<u64> {
        match v {
            Value::Int(i) if *i >= 0 => Ok(*i as u64),
            _ => bad(
                at,
                format!(
                    "{what}: expected a non-negative int, found {}",
                    describe(v, &self.out.arena)
                ),
            ),
        }
    }

    pub(super) fn uint_list(&self, v: &Value, at: usize, what: &str) -> Res<Vec<u64>> {
        self.tuple_items(v, at, what)?
            .iter()
            .map(|x| self.uint(x, at, what))
            .collect()
    }

    /// `('storage', type, key, location, numel[, view_metadata])`.
    pub(super) fn persistent_load(&mut self, pid: Value, at: usize) -> Res<Value> {
        let items = self.tuple_items(&pid, at, "persistent id")?;
        match items.first() {
            Some(Value::Str(s)) if &**s == "storage" => {}
            Some(other) => {
                return bad(
                    at,
                    format!(
                        "persistent id of kind {} (only 'storage' is allowed)",
                        describe(other, &self.out.arena)
                    ),
                )
            }
            None => return bad(at, "empty persistent id"),
        }
        if items.len() < 5 {
            return bad(
                at,
                format!(
                    "storage persistent id has {} fields, 5 or 6 expected",
                    items.len()
                ),
            );
        }
        let Value::Global(Global::Storage(dtype)) = items[1] else {
            return bad(
                at,
                format!(
                    "storage type is a {}, not a torch storage class",
                    items[1].kind(&self.out.arena)
                ),
            );
        };
        let key = match &items[2] {
            Value::Str(s) => s.to_string(),
            Value::Int(i) => i.to_string(),
            other => {
                return bad(
                    at,
                    format!("storage key is a {}", other.kind(&self.out.arena)),
                )
            }
        };
        let numel = self.uint(&items[4], at, "storage size")?;
        let view = match items.get(5) {
            None | Some(Value::None) => None,
            Some(v) => {
                let t = self.tuple_items(v, at, "storage view")?;
                if t.len() != 3 {
                    return bad(at, "storage view metadata needs 3 fields");
                }
                let Value::Str(view_key) = &t[0] else {
                    return bad(at, "storage view key is not a string");
                };
                Some((
                    view_key.to_string(),
                    self.uint(&t[1], at, "view offset")?,
                    self.uint(&t[2], at, "view size")?,
                ))
            }
        };
        // The same storage may be named many times (shared storages): one entry per key.
        if let Some(i) = self
            .out
            .storages
            .iter()
            .position(|s| s.key == key && s.view.is_none() && view.is_none())
        {
            if self.out.storages[i].dtype != dtype || self.out.storages[i].numel != numel {
                return bad(
                    at,
                    format!("storage {key} declared twice with different types or sizes"),
                );
            }
            return Ok(Value::Storage(i));
        }
        self.out.storages.push(StorageRef {
            dtype,
            key,
            numel,
            view,
            offset: self.base + at as u64,
        });
        Ok(Value::Storage(self.out.storages.len() - 1))
    }

    pub(super) fn reduce(&mut self, func: Value, args: Value, at: usize) -> Res<Value> {
        let Value::Global(g) = func else {
            return bad(
                at,
                format!(
                    "REDUCE on a {}, not an allowed function",
                    func.kind(&self.out.arena)
                ),
            );
        };
        let a = self.tuple_items(&args, at, "REDUCE arguments")?;
        self.apply(g, a, at, true)
    }

    pub(super) fn apply(&mut self, g: Global, a: Vec<Value>, at: usize, outer: bool) -> Res<Value> {
        match g {
            Global::OrderedDict => {
                let mut pairs = Vec::new();
                if let Some(src) = a.first() {
                    for p in self.tuple_items(src, at, "OrderedDict items")? {
                        let kv = self.tuple_items(&p, at, "OrderedDict item")?;
                        if kv.len() != 2 {
                            return bad(at, "OrderedDict item is not a pair");
                        }
                        pairs.extend(kv);
                    }
                }
                let v = self.new_obj(Object::Dict(Vec::new()));
                self.push(v.clone());
                self.set_items(pairs, at)?;
                self.pop(at)?;
                Ok(v)
            }
            Global::RebuildTensor | Global::RebuildTensorV2 => {
                let need = if g == Global::RebuildTensor { 4 } else { 6 };
                if a.len() < need {
                    return bad(
                        at,
                        format!("tensor rebuild with {} arguments, {need} expected", a.len()),
                    );
                }
                let Value::Storage(storage) = a[0] else {
                    return bad(
                        at,
                        format!(
                            "tensor rebuild on a {}, not a storage",
                            a[0].kind(&self.out.arena)
                        ),
                    );
                };
                let offset = self.uint(&a[1], at, "storage offset")?;
                let shape = self.uint_list(&a[2], at, "tensor size")?;
                let stride = self.uint_list(&a[3], at, "tensor stride")?;
                if shape.len() != stride.len() {
                    return bad(
                        at,
                        format!(
                            "tensor size has {} dims but stride has {}",
                            shape.len(),
                            stride.len()
                        ),
                    );
                }
                self.out.tensors.push(TensorRef {
                    storage,
                    offset,
                    shape,
                    stride,
                    pickle_offset: self.base + at as u64,
                });
                Ok(Value::Tensor(self.out.tensors.len() - 1))
            }
            Global::RebuildParameter | Global::RebuildParameterWithState => match a.first() {
                Some(Value::Tensor(t)) => Ok(Value::Tensor(*t)),
                _ => bad(at, "parameter rebuild without a tensor"),
            },
            Global::RebuildFromTypeV2 if outer => {
                if a.len() < 3 {
                    return bad(at, "_rebuild_from_type_v2 needs (func, type, args, state)");
                }
                let (Value::Global(func), Value::Global(Global::TensorType)) = (&a[0], &a[1])
                else {
                    return bad(
                        at,
                        "_rebuild_from_type_v2 on something other than a tensor rebuild",
                    );
                };
                let inner = self.tuple_items(&a[2], at, "_rebuild_from_type_v2 arguments")?;
                self.apply(*func, inner, at, false)
            }
            Global::TorchSize => match a.first() {
                Some(v) => Ok(v.clone()),
                None => Ok(self.new_obj(Object::Tuple(Vec::new()))),
            },
            Global::CodecsEncode => match (a.first(), a.get(1)) {
                (Some(Value::Str(s)), Some(Value::Str(enc)))
                    if &**enc == "latin1" || &**enc == "latin-1" =>
                {
                    let mut out = Vec::with_capacity(s.len());
                    for c in s.chars() {
                        match u8::try_from(u32::from(c)) {
                            Ok(b) => out.push(b),
                            Err(_) => return bad(at, "_codecs.encode: character outside latin-1"),
                        }
                    }
                    Ok(Value::Bytes(Rc::from(out)))
                }
                _ => bad(at, "_codecs.encode is only allowed as (str, 'latin1')"),
            },
            other => bad(at, format!("{other:?} cannot be called")),
        }
    }
}
