//! Reading PyTorch checkpoints (zip and legacy pickle formats) without Python, and reading and
//! writing safetensors files with the `mosts.*` metadata.
//!
//! * [`read_checkpoint`]: a `.pth`/`.pt` file (PyTorch >= 1.6 zip format or the legacy pre-1.6
//!   format) -> a [`StateDict`]: tensor names in file order, each a contiguous little-endian
//!   [`Tensor`] (non-contiguous views are gathered). A checkpoint that holds its `state_dict` under
//!   a key such as `state_dict` or `model` is accepted; a `module.` prefix on every key is stripped.
//! * The pickle reader is a restricted interpreter (see `pickle.rs`): a checkpoint is untrusted
//!   input, nothing in it is ever executed, and classes outside a `state_dict`'s needs are refused
//!   by name.
//! * [`write_safetensors`] / [`write_f32_safetensors`] / [`read_safetensors`]: safetensors files with
//!   string metadata; [`ModelMeta`] is the `mosts.*` metadata contract (kind, backbone, input size,
//!   mean/std, source), and [`detect`] guesses kind and backbone from tensor names.

mod convert;
mod meta;
pub(crate) mod pickle;
mod safetensors_io;
mod state_dict;
mod torch;

use std::path::Path;

pub use convert::{
    convert_checkpoint, prepare as prepare_conversion, ConvertOptions, ConvertSummary,
};
pub use meta::{detect, parse_rgb, Backbone, Kind, ModelMeta};
pub use safetensors_io::{
    read_safetensors, write_f32_safetensors, write_safetensors, SafetensorsFile,
};
pub use state_dict::{StateDict, STATE_DICT_KEYS};

/// Element type of a tensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DType {
    /// 64-bit float.
    F64,
    /// 32-bit float.
    F32,
    /// IEEE half precision.
    F16,
    /// bfloat16.
    BF16,
    /// 64-bit signed integer.
    I64,
    /// 32-bit signed integer.
    I32,
    /// 16-bit signed integer.
    I16,
    /// 8-bit signed integer.
    I8,
    /// 8-bit unsigned integer.
    U8,
    /// Boolean (one byte, 0 or 1).
    Bool,
}

impl DType {
    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            DType::F64 | DType::I64 => 8,
            DType::F32 | DType::I32 => 4,
            DType::F16 | DType::BF16 | DType::I16 => 2,
            DType::I8 | DType::U8 | DType::Bool => 1,
        }
    }
    /// Whether this is a floating-point type.
    pub fn is_float(self) -> bool {
        matches!(self, DType::F64 | DType::F32 | DType::F16 | DType::BF16)
    }
    /// Lower-case name as PyTorch prints it (`float32`, `int64`, ...).
    pub fn name(self) -> &'static str {
        match self {
            DType::F64 => "float64",
            DType::F32 => "float32",
            DType::F16 => "float16",
            DType::BF16 => "bfloat16",
            DType::I64 => "int64",
            DType::I32 => "int32",
            DType::I16 => "int16",
            DType::I8 => "int8",
            DType::U8 => "uint8",
            DType::Bool => "bool",
        }
    }
}

/// A dense tensor: row-major, contiguous, little-endian bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor {
    /// Element type.
    pub dtype: DType,
    /// Shape (empty for a scalar).
    pub shape: Vec<usize>,
    /// `numel * dtype.size()` bytes, little-endian, row-major.
    pub data: Vec<u8>,
}

impl Tensor {
    /// Number of elements (1 for a scalar).
    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }

    /// A float32 tensor from values (must hold `shape.iter().product()` values).
    pub fn from_f32(shape: Vec<usize>, values: &[f32]) -> Option<Tensor> {
        if shape.iter().product::<usize>() != values.len() {
            return None;
        }
        Some(Tensor {
            dtype: DType::F32,
            shape,
            data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        })
    }

    /// The values as f32 (integers and bools converted, f64 rounded); `None` if the byte length does
    /// not match the shape.
    pub fn to_f32(&self) -> Option<Vec<f32>> {
        let n = self.numel();
        let s = self.dtype.size();
        if self.data.len() != n.checked_mul(s)? {
            return None;
        }
        let c = self.data.chunks_exact(s);
        let arr = |b: &[u8]| -> [u8; 8] {
            let mut a = [0u8; 8];
            a[..b.len()].copy_from_slice(b);
            a
        };
        Some(match self.dtype {
            DType::F32 => c
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect(),
            DType::F64 => c.map(|b| f64::from_le_bytes(arr(b)) as f32).collect(),
            DType::F16 => c
                .map(|b| f16_to_f32(u16::from_le_bytes([b[0], b[1]])))
                .collect(),
            DType::BF16 => c
                .map(|b| f32::from_bits(u32::from(u16::from_le_bytes([b[0], b[1]])) << 16))
                .collect(),
            DType::I64 => c.map(|b| i64::from_le_bytes(arr(b)) as f32).collect(),
            DType::I32 => c
                .map(|b| i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f32)
                .collect(),
            DType::I16 => c
                .map(|b| f32::from(i16::from_le_bytes([b[0], b[1]])))
                .collect(),
            DType::I8 => c.map(|b| f32::from(b[0] as i8)).collect(),
            DType::U8 | DType::Bool => c.map(|b| f32::from(b[0])).collect(),
        })
    }

    /// The values as i64 if this is an integer or bool tensor.
    pub fn to_i64(&self) -> Option<Vec<i64>> {
        let s = self.dtype.size();
        if self.dtype.is_float() || self.data.len() != self.numel().checked_mul(s)? {
            return None;
        }
        Some(
            self.data
                .chunks_exact(s)
                .map(|b| match self.dtype {
                    DType::I64 => {
                        let mut a = [0u8; 8];
                        a.copy_from_slice(b);
                        i64::from_le_bytes(a)
                    }
                    DType::I32 => i64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                    DType::I16 => i64::from(i16::from_le_bytes([b[0], b[1]])),
                    DType::I8 => i64::from(b[0] as i8),
                    _ => i64::from(b[0]),
                })
                .collect(),
        )
    }

    /// This tensor converted to float32 if it is a float tensor (unless it is f16/bf16 and
    /// `keep_half`); integer and bool tensors are returned unchanged.
    pub fn converted(&self, keep_half: bool) -> Tensor {
        let keep = !self.dtype.is_float()
            || self.dtype == DType::F32
            || (keep_half && matches!(self.dtype, DType::F16 | DType::BF16));
        match self.to_f32() {
            Some(v) if !keep => Tensor {
                dtype: DType::F32,
                shape: self.shape.clone(),
                data: v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            },
            _ => self.clone(),
        }
    }
}

/// IEEE half -> f32, exact (subnormals, infinities and NaN included).
pub fn f16_to_f32(h: u16) -> f32 {
    let sign = u32::from(h >> 15) << 31;
    let exp = u32::from((h >> 10) & 0x1f);
    let man = u32::from(h & 0x3ff);
    let bits = match (exp, man) {
        (0, 0) => sign,
        (0, m) => {
            // Subnormal: value = m * 2^-24.
            let v = m as f32 * f32::from_bits(0x3380_0000);
            return if sign != 0 { -v } else { v };
        }
        (0x1f, m) => sign | 0x7f80_0000 | (m << 13),
        (e, m) => sign | ((e + 112) << 23) | (m << 13),
    };
    f32::from_bits(bits)
}

/// Everything that can go wrong reading or writing a checkpoint. Each variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The file could not be read or written.
    #[error("{file}: {source}")]
    Io {
        /// File name.
        file: String,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The file is malformed, truncated, or uses something this reader does not support.
    #[error("{file}: {part}, byte {offset}: {what}")]
    Malformed {
        /// File name.
        file: String,
        /// Which part of the file (`legacy file`, `archive/data.pkl`, a zip record, ...).
        part: String,
        /// Byte offset in that part.
        offset: u64,
        /// What is wrong.
        what: String,
    },
    /// The pickle names a class or function outside the allow-list: refused, never executed.
    #[error("{file}: {part}, byte {offset}: refusing `{module}.{name}`: a checkpoint may only use the classes a state_dict needs (OrderedDict, torch tensor rebuilds, torch storages)")]
    Forbidden {
        /// File name.
        file: String,
        /// Which part of the file.
        part: String,
        /// Byte offset of the GLOBAL opcode in that part.
        offset: u64,
        /// Module of the refused global.
        module: String,
        /// Name of the refused global.
        name: String,
    },
    /// No dict of tensors at the top level nor under a known key.
    #[error("{file}: no state_dict found (looked at the top level and under {searched:?}); top-level keys: {keys:?}")]
    NoStateDict {
        /// File name.
        file: String,
        /// The keys that were searched.
        searched: Vec<String>,
        /// The top-level keys found (or the top-level type).
        keys: Vec<String>,
    },
    /// A tensor's view does not fit its storage, or its size exceeds a limit.
    #[error("{file}: tensor `{tensor}`: {what}")]
    Tensor {
        /// File name.
        file: String,
        /// Tensor name.
        tensor: String,
        /// What is wrong.
        what: String,
    },
    /// Invalid or inconsistent safetensors content or metadata.
    #[error("{file}: safetensors: {what}")]
    Safetensors {
        /// File name.
        file: String,
        /// What is wrong.
        what: String,
    },
}

/// Read a PyTorch checkpoint (zip or legacy format) and return its state_dict.
pub fn read_checkpoint(path: &Path) -> Result<StateDict, CheckpointError> {
    let file = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io {
        file: file.clone(),
        source,
    })?;
    read_checkpoint_bytes(&bytes, &file)
}

/// Read a PyTorch checkpoint held in memory; `file` names it in errors.
pub fn read_checkpoint_bytes(bytes: &[u8], file: &str) -> Result<StateDict, CheckpointError> {
    let loaded = torch::load(bytes, file)?;
    state_dict::extract(loaded, file)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn f16_conversion_is_exact() {
        assert_eq!(f16_to_f32(0x3c00), 1.0);
        assert_eq!(f16_to_f32(0xc000), -2.0);
        assert_eq!(f16_to_f32(0x7bff), 65504.0);
        assert_eq!(f16_to_f32(0x0001), 5.960_464_5e-8);
        assert_eq!(f16_to_f32(0x3555), 0.333_251_95);
        assert!(f16_to_f32(0x7c00).is_infinite());
        assert!(f16_to_f32(0x7e00).is_nan());
    }

    #[test]
    fn conversion_keeps_integers() {
        let t = Tensor {
            dtype: DType::I64,
            shape: vec![],
            data: 7i64.to_le_bytes().to_vec(),
        };
        assert_eq!(t.converted(false), t);
        let h = Tensor {
            dtype: DType::F16,
            shape: vec![1],
            data: 0x3c00u16.to_le_bytes().to_vec(),
        };
        assert_eq!(h.converted(false).to_f32(), Some(vec![1.0]));
        assert_eq!(h.converted(false).dtype, DType::F32);
        assert_eq!(h.converted(true).dtype, DType::F16);
    }
}
