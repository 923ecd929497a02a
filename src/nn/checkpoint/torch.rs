//! PyTorch's two container formats around the pickle, and tensor materialisation.
//!
//! * Zip (PyTorch >= 1.6): `<prefix>/data.pkl` (the pickle), `<prefix>/data/<key>` (one raw record
//!   per storage), `<prefix>/byteorder` (`little`/`big`, absent = little), `<prefix>/version`.
//! * Legacy (pre-1.6): five things back to back: pickles of the magic number, the protocol version
//!   (1001) and a sys_info dict (byte order), the main pickle, a pickle of the list of storage keys,
//!   then for each key in that order a u64 element count and the raw elements.
//!
//! Input: the whole file in memory. Output: a [`Loaded`] checkpoint whose tensors are turned into
//! contiguous little-endian [`Tensor`]s on demand ([`Loaded::materialize`]), gathering strided
//! views and checking every view against its storage before allocating anything.

use std::collections::HashMap;
use std::io::{Cursor, Read};

use super::pickle::{self, PickleFault, Pickled, Value};
use super::{CheckpointError, Tensor};

/// `torch.serialization.MAGIC_NUMBER` (0x1950a86a20f9469cfc6c) as LONG1 stores it.
const LEGACY_MAGIC: [u8; 10] = [0x6c, 0xfc, 0x9c, 0x46, 0xf9, 0x20, 0x6a, 0xa8, 0x50, 0x19];
/// `torch.serialization.PROTOCOL_VERSION`.
const LEGACY_PROTOCOL: i64 = 1001;
/// Largest `data.pkl` accepted (a state_dict pickle is kilobytes to a few megabytes).
const MAX_PICKLE_BYTES: u64 = 1 << 30;
/// A tensor may have more elements than its storage only through stride-0 (expanded) or
/// overlapping views; all such tensors of one file together may have at most this many elements
/// (otherwise a few bytes could ask for gigabytes).
const MAX_EXPANDED_ELEMENTS: u64 = 1 << 24;
/// Deflate cannot expand by more than about 1032:1; a record claiming more is corrupt.
const MAX_DEFLATE_RATIO: u64 = 1100;

/// Where storage bytes come from.
enum Source<'a> {
    /// Legacy file: byte range of each storage key's elements in the file.
    Legacy {
        bytes: &'a [u8],
        ranges: HashMap<String, (usize, usize)>,
    },
    /// Zip archive: records read on demand and cached by key.
    Zip {
        archive: Box<zip::ZipArchive<Cursor<&'a [u8]>>>,
        prefix: String,
        cache: HashMap<String, Vec<u8>>,
        file_len: u64,
    },
}

/// A parsed checkpoint: the pickle's values plus access to the storages.
pub(crate) struct Loaded<'a> {
    /// The main pickle.
    pub pickled: Pickled,
    /// The part of the file the pickle's offsets refer to.
    pub part: String,
    /// Storages are stored big-endian.
    big_endian: bool,
    /// What is left of [`MAX_EXPANDED_ELEMENTS`].
    expanded_left: u64,
    source: Source<'a>,
}

fn malformed(file: &str, part: &str, offset: u64, what: impl Into<String>) -> CheckpointError {
    CheckpointError::Malformed {
        file: file.to_string(),
        part: part.to_string(),
        offset,
        what: what.into(),
    }
}

fn pickle_error(f: PickleFault, file: &str, part: &str) -> CheckpointError {
    match f {
        PickleFault::Malformed { offset, what } => malformed(file, part, offset, what),
        PickleFault::Forbidden {
            offset,
            module,
            name,
        } => CheckpointError::Forbidden {
            file: file.to_string(),
            part: part.to_string(),
            offset,
            module,
            name,
        },
    }
}

/// Parse a checkpoint held in memory.
pub(crate) fn load<'a>(bytes: &'a [u8], file: &str) -> Result<Loaded<'a>, CheckpointError> {
    if bytes.starts_with(b"PK\x03\x04") || bytes.starts_with(b"PK\x05\x06") {
        load_zip(bytes, file)
    } else if bytes.starts_with(&[0x80, 0x02, 0x8a, 0x0a]) {
        load_legacy(bytes, file)
    } else {
        let head: Vec<String> = bytes.iter().take(8).map(|b| format!("{b:02x}")).collect();
        Err(malformed(file, "file", 0, format!("not a PyTorch checkpoint (neither a zip archive nor a legacy pickle); first bytes {}", head.join(" "))))
    }
}

fn load_zip<'a>(bytes: &'a [u8], file: &str) -> Result<Loaded<'a>, CheckpointError> {
    let mut archive = zip::ZipArchive::new(Cursor::new(bytes))
        .map_err(|e| malformed(file, "zip directory", 0, e.to_string()))?;
    // PyTorch names the archive's top folder after the file; like its reader, take the folder of
    // the first record.
    let first = archive.name_for_index(0).unwrap_or_default().to_string();
    let prefix = match first.split_once('/') {
        Some((p, _)) => p.to_string(),
        None => {
            return Err(malformed(
                file,
                "zip directory",
                0,
                format!("first record `{first}` is not inside a folder"),
            ))
        }
    };
    let pkl_name = format!("{prefix}/data.pkl");
    let pkl = read_record(&mut archive, &pkl_name, None, bytes.len() as u64, file)?;
    let big_endian = match archive.by_name(&format!("{prefix}/byteorder")) {
        Ok(mut f) => {
            let mut s = String::new();
            (&mut f)
                .take(16)
                .read_to_string(&mut s)
                .map_err(|e| malformed(file, "byteorder", 0, e.to_string()))?;
            match s.trim() {
                "little" => false,
                "big" => true,
                other => {
                    return Err(malformed(
                        file,
                        "byteorder",
                        0,
                        format!("unknown byte order `{other}`"),
                    ))
                }
            }
        }
        Err(_) => false,
    };
    let pickled = pickle::unpickle(&pkl, 0).map_err(|f| pickle_error(f, file, &pkl_name))?;
    Ok(Loaded {
        pickled,
        part: pkl_name,
        big_endian,
        expanded_left: MAX_EXPANDED_ELEMENTS,
        source: Source::Zip {
            archive: Box::new(archive),
            prefix,
            cache: HashMap::new(),
            file_len: bytes.len() as u64,
        },
    })
}

/// Read a zip record; with `expected`, at least that many bytes must be there (only those are read).
fn read_record(
    archive: &mut zip::ZipArchive<Cursor<&[u8]>>,
    name: &str,
    expected: Option<u64>,
    file_len: u64,
    file: &str,
) -> Result<Vec<u8>, CheckpointError> {
    let mut f = archive
        .by_name(name)
        .map_err(|e| malformed(file, name, 0, format!("cannot open record: {e}")))?;
    let size = f.size();
    let stored = f.compression() == zip::CompressionMethod::Stored;
    // A record cannot hold more than the file (stored) or than deflate can expand it to.
    let bound = if stored {
        f.compressed_size().min(file_len)
    } else {
        f.compressed_size().saturating_mul(MAX_DEFLATE_RATIO)
    };
    let want = expected.unwrap_or(size);
    if want > size || want > bound || (expected.is_none() && want > MAX_PICKLE_BYTES) {
        return Err(malformed(
            file,
            name,
            0,
            format!(
                "record holds {size} bytes ({} compressed), {want} needed",
                f.compressed_size()
            ),
        ));
    }
    let n = usize::try_from(want)
        .map_err(|_| malformed(file, name, 0, "record too large for this machine"))?;
    // Grow with the data actually read, not with sizes the file claims.
    let mut out = Vec::with_capacity(n.min(file_len as usize));
    (&mut f)
        .take(want)
        .read_to_end(&mut out)
        .map_err(|e| malformed(file, name, 0, format!("cannot read record: {e}")))?;
    if out.len() != n {
        return Err(malformed(
            file,
            name,
            out.len() as u64,
            format!("record ends after {} of {n} bytes", out.len()),
        ));
    }
    Ok(out)
}

fn load_legacy<'a>(bytes: &'a [u8], file: &str) -> Result<Loaded<'a>, CheckpointError> {
    let part = "legacy file";
    let perr = |f| pickle_error(f, file, part);
    let mut pos = 0usize;
    let next = |pos: &mut usize| -> Result<Pickled, CheckpointError> {
        let rest = bytes.get(*pos..).unwrap_or(&[]);
        let p = pickle::unpickle(rest, *pos as u64).map_err(perr)?;
        *pos += p.end;
        Ok(p)
    };
    let magic = next(&mut pos)?;
    if !matches!(&magic.root, Some(Value::BigInt(b)) if **b == LEGACY_MAGIC) {
        return Err(malformed(file, part, 0, "invalid legacy magic number"));
    }
    let at = pos as u64;
    let proto = next(&mut pos)?;
    if !matches!(proto.root, Some(Value::Int(LEGACY_PROTOCOL))) {
        return Err(malformed(
            file,
            part,
            at,
            format!("legacy protocol version is not {LEGACY_PROTOCOL}"),
        ));
    }
    let at = pos as u64;
    let sys = next(&mut pos)?;
    let big_endian = match dict_get(&sys, "little_endian") {
        Some(Value::Bool(little)) => !little,
        None => false,
        Some(_) => {
            return Err(malformed(
                file,
                part,
                at,
                "sys_info little_endian is not a bool",
            ))
        }
    };
    let pickled = next(&mut pos)?;
    let at = pos;
    let keys_p = next(&mut pos)?;
    let keys = string_list(&keys_p).ok_or_else(|| {
        malformed(
            file,
            part,
            at as u64,
            "storage key list is not a list of strings",
        )
    })?;
    // Root storages by key: element size and declared count.
    let mut roots: HashMap<&str, (usize, u64)> = HashMap::new();
    for s in &pickled.storages {
        roots
            .entry(s.key.as_str())
            .or_insert((s.dtype.size(), s.numel));
    }
    let mut ranges = HashMap::new();
    for key in &keys {
        let Some(&(elem, numel)) = roots.get(key.as_str()) else {
            return Err(malformed(
                file,
                part,
                pos as u64,
                format!("storage key `{key}` is listed but no tensor uses it"),
            ));
        };
        let count_bytes = bytes.get(pos..pos.saturating_add(8)).ok_or_else(|| {
            malformed(
                file,
                part,
                pos as u64,
                format!("truncated before storage `{key}`"),
            )
        })?;
        let mut a = [0u8; 8];
        a.copy_from_slice(count_bytes);
        let count = if big_endian {
            u64::from_be_bytes(a)
        } else {
            u64::from_le_bytes(a)
        };
        if count != numel {
            return Err(malformed(
                file,
                part,
                pos as u64,
                format!("storage `{key}` holds {count} elements, the pickle declares {numel}"),
            ));
        }
        pos += 8;
        let left = bytes.len() - pos;
        let len = count
            .checked_mul(elem as u64)
            .filter(|&n| n <= left as u64)
            .ok_or_else(|| {
                malformed(
                    file,
                    part,
                    pos as u64,
                    format!(
                        "storage `{key}` needs {count} x {elem} bytes, {left} left in the file"
                    ),
                )
            })? as usize;
        ranges.insert(key.clone(), (pos, pos + len));
        pos += len;
    }
    Ok(Loaded {
        pickled,
        part: part.to_string(),
        big_endian,
        expanded_left: MAX_EXPANDED_ELEMENTS,
        source: Source::Legacy { bytes, ranges },
    })
}

/// `d[key]` when the root of `p` is a dict.
fn dict_get<'p>(p: &'p Pickled, key: &str) -> Option<&'p Value> {
    let Some(Value::Obj(i)) = p.root else {
        return None;
    };
    let Some(pickle::Object::Dict(d)) = p.arena.get(i) else {
        return None;
    };
    d.iter()
        .find(|(k, _)| matches!(k, Value::Str(s) if &**s == key))
        .map(|(_, v)| v)
}

fn string_list(p: &Pickled) -> Option<Vec<String>> {
    let Some(Value::Obj(i)) = p.root else {
        return None;
    };
    let Some(pickle::Object::List(l)) = p.arena.get(i) else {
        return None;
    };
    l.iter()
        .map(|v| {
            if let Value::Str(s) = v {
                Some(s.to_string())
            } else {
                None
            }
        })
        .collect()
}

impl Loaded<'_> {
    /// Build tensor number `t` (an index into `pickled.tensors`) as a contiguous little-endian
    /// tensor; `name` is used in errors.
    pub(crate) fn materialize(
        &mut self,
        t: usize,
        name: &str,
        file: &str,
    ) -> Result<Tensor, CheckpointError> {
        let terr0 = |what: String| CheckpointError::Tensor {
            file: file.to_string(),
            tensor: name.to_string(),
            what,
        };
        let tr = self
            .pickled
            .tensors
            .get(t)
            .cloned()
            .ok_or_else(|| terr0("dangling tensor reference".into()))?;
        let sr = self
            .pickled
            .storages
            .get(tr.storage)
            .cloned()
            .ok_or_else(|| terr0("dangling storage reference".into()))?;
        let part = self.part.clone();
        let terr = |what: String| CheckpointError::Tensor {
            file: file.to_string(),
            tensor: name.to_string(),
            what: format!(
                "{what} (tensor made at byte {} of {part}, storage `{}` declared at byte {})",
                tr.pickle_offset, sr.key, sr.offset
            ),
        };
        let elem = sr.dtype.size();
        let big_endian = self.big_endian;
        let (storage, numel): (&[u8], u64) = match &mut self.source {
            Source::Legacy { bytes, ranges } => {
                let &(a, b) = ranges.get(&sr.key).ok_or_else(|| {
                    terr(format!(
                        "storage `{}` is not in the file's storage list",
                        sr.key
                    ))
                })?;
                let root = bytes
                    .get(a..b)
                    .ok_or_else(|| terr("storage range outside the file".into()))?;
                match &sr.view {
                    None => (root, sr.numel),
                    Some((_, off, len)) => {
                        let s = off
                            .checked_mul(elem as u64)
                            .and_then(|s| usize::try_from(s).ok());
                        let e = off
                            .checked_add(*len)
                            .and_then(|e| e.checked_mul(elem as u64))
                            .and_then(|e| usize::try_from(e).ok());
                        match (s, e) {
                            (Some(s), Some(e)) if s <= e && e <= root.len() => (&root[s..e], *len),
                            _ => {
                                return Err(terr(format!(
                                    "storage view [{off}, +{len}) outside storage `{}`",
                                    sr.key
                                )))
                            }
                        }
                    }
                }
            }
            Source::Zip {
                archive,
                prefix,
                cache,
                file_len,
            } => {
                if !cache.contains_key(&sr.key) {
                    let need = sr
                        .numel
                        .checked_mul(elem as u64)
                        .ok_or_else(|| terr(format!("storage size {} overflows", sr.numel)))?;
                    let rec = read_record(
                        archive,
                        &format!("{prefix}/data/{}", sr.key),
                        Some(need),
                        *file_len,
                        file,
                    )?;
                    cache.insert(sr.key.clone(), rec);
                }
                let rec = cache.get(&sr.key).map(Vec::as_slice).unwrap_or(&[]);
                (rec, sr.numel)
            }
        };
        let data = gather(
            storage,
            elem,
            numel,
            StridedView {
                offset: tr.offset,
                shape: &tr.shape,
                stride: &tr.stride,
            },
            big_endian,
            self.expanded_left,
        )
        .map_err(terr)?;
        let count = (data.len() / elem.max(1)) as u64;
        if count > numel {
            self.expanded_left = self.expanded_left.saturating_sub(count);
        }
        let shape = tr.shape.iter().map(|&d| d as usize).collect();
        Ok(Tensor {
            dtype: sr.dtype,
            shape,
            data,
        })
    }
}

/// Where a tensor's elements are in its storage, in elements.
#[derive(Debug, Clone, Copy)]
pub(crate) struct StridedView<'a> {
    /// First element.
    pub offset: u64,
    /// Shape.
    pub shape: &'a [u64],
    /// Strides.
    pub stride: &'a [u64],
}

/// Copy the elements of a strided view of `storage` (of `numel` elements of `elem` bytes) into a
/// contiguous row-major little-endian buffer.
pub(crate) fn gather(
    storage: &[u8],
    elem: usize,
    numel: u64,
    view: StridedView<'_>,
    big_endian: bool,
    expanded_left: u64,
) -> Result<Vec<u8>, String> {
    let StridedView {
        offset,
        shape,
        stride,
    } = view;
    if storage.len() as u64 != numel.saturating_mul(elem as u64) {
        return Err(format!(
            "storage has {} bytes, {numel} x {elem} expected",
            storage.len()
        ));
    }
    let count = shape
        .iter()
        .try_fold(1u64, |a, &d| a.checked_mul(d))
        .ok_or("element count overflows")?;
    if count == 0 {
        return Ok(Vec::new());
    }
    let last = shape
        .iter()
        .zip(stride)
        .try_fold(offset, |a, (&d, &s)| {
            (d - 1).checked_mul(s).and_then(|x| x.checked_add(a))
        })
        .ok_or("view extent overflows")?;
    if last >= numel {
        return Err(format!("view (offset {offset}, size {shape:?}, stride {stride:?}) reaches element {last} of a storage of {numel}"));
    }
    if count > numel && count > expanded_left {
        return Err(format!("expanded view of {count} elements over a storage of {numel}: over the {expanded_left} expanded elements left of the file's budget of {MAX_EXPANDED_ELEMENTS}"));
    }
    let (count, off) = (count as usize, offset as usize);
    let mut out = Vec::with_capacity(count * elem);
    if is_contiguous(shape, stride) {
        out.extend_from_slice(&storage[off * elem..(off + count) * elem]);
    } else {
        // Dimensions of size 1 do not move the address: drop them, so every stride left is bounded
        // by the extent checked above. Then an odometer over all but the last dimension, the last
        // one copied as a strided run.
        let dims: Vec<(usize, usize)> = shape
            .iter()
            .zip(stride)
            .filter(|(&d, _)| d != 1)
            .map(|(&d, &s)| (d as usize, s as usize))
            .collect();
        let nd = dims.len();
        let (inner, inner_stride) = dims[nd - 1];
        let mut idx = vec![0usize; nd - 1];
        let mut base = off;
        'runs: loop {
            for k in 0..inner {
                let s = (base + k * inner_stride) * elem;
                out.extend_from_slice(&storage[s..s + elem]);
            }
            let mut d = nd - 1;
            loop {
                if d == 0 {
                    break 'runs;
                }
                d -= 1;
                idx[d] += 1;
                base += dims[d].1;
                if idx[d] < dims[d].0 {
                    continue 'runs;
                }
                base -= dims[d].0 * dims[d].1;
                idx[d] = 0;
            }
        }
    }
    if big_endian && elem > 1 {
        out.chunks_exact_mut(elem).for_each(<[u8]>::reverse);
    }
    Ok(out)
}

/// Row-major contiguous (dimensions of size 1 may have any stride).
fn is_contiguous(shape: &[u64], stride: &[u64]) -> bool {
    let mut expect = 1u64;
    for (&d, &s) in shape.iter().zip(stride).rev() {
        if d != 1 && s != expect {
            return false;
        }
        expect = expect.saturating_mul(d);
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `gather` with the whole expanded budget.
    fn g(
        s: &[u8],
        elem: usize,
        numel: u64,
        offset: u64,
        shape: &[u64],
        stride: &[u64],
        be: bool,
    ) -> Result<Vec<u8>, String> {
        gather(
            s,
            elem,
            numel,
            StridedView {
                offset,
                shape,
                stride,
            },
            be,
            MAX_EXPANDED_ELEMENTS,
        )
    }

    fn bytes_u16(v: &[u16]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    #[test]
    fn gather_transpose_and_slices() {
        // storage 0..12 as u16, view 3x4 transposed to 4x3.
        let s = bytes_u16(&(0..12).collect::<Vec<_>>());
        let out = g(&s, 2, 12, 0, &[4, 3], &[1, 4], false).expect("valid view");
        assert_eq!(out, bytes_u16(&[0, 4, 8, 1, 5, 9, 2, 6, 10, 3, 7, 11]));
        // every other column with an offset
        let out = g(&s, 2, 12, 1, &[3, 2], &[4, 2], false).expect("valid view");
        assert_eq!(out, bytes_u16(&[1, 3, 5, 7, 9, 11]));
        // 1-d strided, 3-d permuted, size-1 dims with odd strides
        let out = g(&s, 2, 12, 0, &[4], &[3], false).expect("valid view");
        assert_eq!(out, bytes_u16(&[0, 3, 6, 9]));
        let out = g(&s, 2, 12, 0, &[2, 3, 2], &[1, 4, 2], false).expect("valid view");
        assert_eq!(out, bytes_u16(&[0, 2, 4, 6, 8, 10, 1, 3, 5, 7, 9, 11]));
        let out = g(&s, 2, 12, 0, &[1, 4, 1], &[u64::MAX, 3, 7], false).expect("valid view");
        assert_eq!(out, bytes_u16(&[0, 3, 6, 9]));
        // scalar
        let out = g(&s, 2, 12, 5, &[], &[], false).expect("valid view");
        assert_eq!(out, bytes_u16(&[5]));
        // expanded (stride 0)
        let out = g(&s, 2, 12, 2, &[3, 2], &[0, 1], false).expect("valid view");
        assert_eq!(out, bytes_u16(&[2, 3, 2, 3, 2, 3]));
        // big-endian swap
        let out = g(&[1, 2, 3, 4], 2, 2, 0, &[2], &[1], true).expect("valid view");
        assert_eq!(out, vec![2, 1, 4, 3]);
    }

    #[test]
    fn gather_rejects_views_outside_storage() {
        let s = vec![0u8; 24];
        assert!(g(&s, 2, 12, 1, &[12], &[1], false).is_err());
        assert!(g(&s, 2, 12, 0, &[3, 4], &[5, 1], false).is_err());
        assert!(g(&s, 2, 12, 0, &[u64::MAX, 2], &[1, 1], false).is_err());
        assert!(g(&s, 2, 12, 0, &[1 << 30], &[0], false).is_err());
        assert!(g(&s, 2, 11, 0, &[1], &[1], false).is_err());
        assert_eq!(g(&s, 2, 12, 0, &[0, 7], &[7, 1], false), Ok(Vec::new()));
        // the expanded budget is shared: a second large expansion fails
        let view = StridedView {
            offset: 0,
            shape: &[1000],
            stride: &[0],
        };
        assert!(gather(&s, 2, 12, view, false, 999).is_err());
        assert!(gather(&s, 2, 12, view, false, 1000).is_ok());
    }
}
