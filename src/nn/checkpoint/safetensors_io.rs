//! Writing and reading safetensors files with string metadata.
//!
//! Writing goes to `OUT.tmp` first and is renamed into place, so an interrupted write never leaves
//! a half-written file under the final name. Reading returns every tensor as a contiguous
//! little-endian [`Tensor`] plus the metadata map; it is general (any names, any supported dtype)
//! and does not interpret `mosts.*` keys (see [`super::ModelMeta::from_map`]).

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use safetensors::tensor::{Dtype, View};

use super::{CheckpointError, DType, Tensor};

/// A safetensors file read into memory.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SafetensorsFile {
    /// Tensors by name.
    pub tensors: BTreeMap<String, Tensor>,
    /// The header's `__metadata__` map (empty when absent).
    pub metadata: BTreeMap<String, String>,
}

fn to_st(d: DType) -> Dtype {
    match d {
        DType::F64 => Dtype::F64,
        DType::F32 => Dtype::F32,
        DType::F16 => Dtype::F16,
        DType::BF16 => Dtype::BF16,
        DType::I64 => Dtype::I64,
        DType::I32 => Dtype::I32,
        DType::I16 => Dtype::I16,
        DType::I8 => Dtype::I8,
        DType::U8 => Dtype::U8,
        DType::Bool => Dtype::BOOL,
    }
}

fn from_st(d: Dtype) -> Option<DType> {
    Some(match d {
        Dtype::F64 => DType::F64,
        Dtype::F32 => DType::F32,
        Dtype::F16 => DType::F16,
        Dtype::BF16 => DType::BF16,
        Dtype::I64 => DType::I64,
        Dtype::I32 => DType::I32,
        Dtype::I16 => DType::I16,
        Dtype::I8 => DType::I8,
        Dtype::U8 => DType::U8,
        Dtype::BOOL => DType::Bool,
        _ => return None,
    })
}

/// A borrowed tensor for the safetensors serialiser.
struct Borrowed<'a> {
    dtype: Dtype,
    shape: &'a [usize],
    data: Cow<'a, [u8]>,
}

impl View for Borrowed<'_> {
    fn dtype(&self) -> Dtype {
        self.dtype
    }
    fn shape(&self) -> &[usize] {
        self.shape
    }
    fn data(&self) -> Cow<'_, [u8]> {
        Cow::Borrowed(&self.data)
    }
    fn data_len(&self) -> usize {
        self.data.len()
    }
}

fn st_error(path: &Path, what: impl ToString) -> CheckpointError {
    CheckpointError::Safetensors {
        file: path.display().to_string(),
        what: what.to_string(),
    }
}

fn write_views(
    path: &Path,
    views: Vec<(String, Borrowed<'_>)>,
    metadata: &BTreeMap<String, String>,
) -> Result<(), CheckpointError> {
    let mut seen = std::collections::HashSet::new();
    for (name, v) in &views {
        if !seen.insert(name.as_str()) {
            return Err(st_error(path, format!("tensor `{name}` given twice")));
        }
        let n: usize = v.shape.iter().product();
        if n.checked_mul(v.dtype.bitsize() / 8) != Some(v.data.len()) {
            return Err(st_error(
                path,
                format!(
                    "tensor `{name}`: {} bytes for shape {:?}",
                    v.data.len(),
                    v.shape
                ),
            ));
        }
    }
    let info: HashMap<String, String> = metadata
        .iter()
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    safetensors::serialize_to_file(views, Some(info), &tmp).map_err(|e| st_error(path, e))?;
    std::fs::rename(&tmp, path).map_err(|source| CheckpointError::Io {
        file: path.display().to_string(),
        source,
    })
}

/// Write `tensors` (any dtype) with `metadata` to `path` (atomically: temp file + rename).
pub fn write_safetensors<'a>(
    path: &Path,
    tensors: impl IntoIterator<Item = (&'a str, &'a Tensor)>,
    metadata: &BTreeMap<String, String>,
) -> Result<(), CheckpointError> {
    let views = tensors
        .into_iter()
        .map(|(n, t)| {
            (
                n.to_string(),
                Borrowed {
                    dtype: to_st(t.dtype),
                    shape: &t.shape,
                    data: Cow::Borrowed(&t.data),
                },
            )
        })
        .collect();
    write_views(path, views, metadata)
}

/// Write named float32 tensors `(name, shape, values)` with `metadata` to `path` (atomically).
/// This is how trained models are saved.
pub fn write_f32_safetensors<'a>(
    path: &Path,
    tensors: impl IntoIterator<Item = (&'a str, &'a [usize], &'a [f32])>,
    metadata: &BTreeMap<String, String>,
) -> Result<(), CheckpointError> {
    let views = tensors
        .into_iter()
        .map(|(n, shape, v)| {
            let data: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
            (
                n.to_string(),
                Borrowed {
                    dtype: Dtype::F32,
                    shape,
                    data: Cow::Owned(data),
                },
            )
        })
        .collect();
    write_views(path, views, metadata)
}

/// Read a safetensors file: every tensor (name -> dtype, shape, data) and the metadata.
pub fn read_safetensors(path: &Path) -> Result<SafetensorsFile, CheckpointError> {
    let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io {
        file: path.display().to_string(),
        source,
    })?;
    let st = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| st_error(path, e))?;
    let (_, header) =
        safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| st_error(path, e))?;
    let metadata = header
        .metadata()
        .as_ref()
        .map(|m| m.iter().map(|(k, v)| (k.clone(), v.clone())).collect())
        .unwrap_or_default();
    let mut tensors = BTreeMap::new();
    for (name, view) in st.iter() {
        let dtype = from_st(view.dtype()).ok_or_else(|| {
            st_error(
                path,
                format!("tensor `{name}` has unsupported dtype {}", view.dtype()),
            )
        })?;
        tensors.insert(
            name.to_string(),
            Tensor {
                dtype,
                shape: view.shape().to_vec(),
                data: view.data().to_vec(),
            },
        );
    }
    Ok(SafetensorsFile { tensors, metadata })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_with_metadata() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("t.safetensors");
        let mut meta = BTreeMap::new();
        meta.insert("mosts.kind".to_string(), "model".to_string());
        let w = [1.0f32, -2.5, 3.25, 0.0, 5.0, 6.0];
        write_f32_safetensors(
            &path,
            [
                ("a.weight", &[2usize, 3][..], &w[..]),
                ("b", &[][..], &[7.0f32][..]),
            ],
            &meta,
        )
        .expect("write");
        let f = read_safetensors(&path).expect("read");
        assert_eq!(f.metadata, meta);
        assert_eq!(f.tensors["a.weight"].shape, vec![2, 3]);
        assert_eq!(f.tensors["a.weight"].to_f32(), Some(w.to_vec()));
        assert_eq!(f.tensors["b"].to_f32(), Some(vec![7.0]));
        assert!(!dir.path().join("t.safetensors.tmp").exists());
        // wrong length and duplicates are refused
        assert!(write_f32_safetensors(&path, [("a", &[4usize][..], &w[..])], &meta).is_err());
        assert!(write_f32_safetensors(
            &path,
            [("a", &[1usize][..], &w[..1]), ("a", &[1usize][..], &w[..1])],
            &meta
        )
        .is_err());
    }
}
