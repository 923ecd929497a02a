//! Minimal `.npy` (NumPy format 1.0/2.0) reading and writing for little-endian float32 arrays in C
//! order: the probability output of `mosts segment` and the parity fixture's arrays.

use std::path::Path;

use super::NnError;

/// A float32 array read from a `.npy` file: shape and data in C (row-major) order.
#[derive(Debug, Clone, PartialEq)]
pub struct NpyArray {
    /// The shape, outermost first.
    pub shape: Vec<usize>,
    /// The elements in C order.
    pub data: Vec<f32>,
}

fn npy_err(path: &Path, message: impl Into<String>) -> NnError {
    NnError::Npy {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// Parse `.npy` bytes (`path` only names the source in errors).
pub fn parse_npy(bytes: &[u8], path: &Path) -> Result<NpyArray, NnError> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(npy_err(path, "missing the \\x93NUMPY magic"));
    }
    let major = bytes[6];
    let (header_len, start) = match major {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        _ => return Err(npy_err(path, format!("unsupported format version {major}"))),
    };
    let header = bytes
        .get(start..start + header_len)
        .ok_or_else(|| npy_err(path, "truncated header"))?;
    let header = std::str::from_utf8(header).map_err(|_| npy_err(path, "header is not UTF-8"))?;
    if !header.contains("'descr': '<f4'") {
        return Err(npy_err(
            path,
            format!("only little-endian float32 is read, header: {header}"),
        ));
    }
    if header.contains("'fortran_order': True") {
        return Err(npy_err(path, "Fortran order is not supported"));
    }
    let shape_start = header
        .find("'shape': (")
        .ok_or_else(|| npy_err(path, "no shape in header"))?
        + "'shape': (".len();
    let shape_end = header[shape_start..]
        .find(')')
        .ok_or_else(|| npy_err(path, "unterminated shape"))?
        + shape_start;
    let shape = header[shape_start..shape_end]
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<usize>()
                .map_err(|_| npy_err(path, format!("bad dimension {s:?}")))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let count: usize = shape.iter().product();
    let body = &bytes[start + header_len..];
    if body.len() != count * 4 {
        return Err(npy_err(
            path,
            format!(
                "shape {shape:?} needs {} bytes, file has {}",
                count * 4,
                body.len()
            ),
        ));
    }
    let data = body
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    Ok(NpyArray { shape, data })
}

/// Read a float32 `.npy` file.
pub fn read_npy(path: &Path) -> Result<NpyArray, NnError> {
    let bytes = std::fs::read(path).map_err(|source| NnError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_npy(&bytes, path)
}

/// Encode a float32 array as `.npy` (format 1.0) bytes.
pub fn encode_npy(shape: &[usize], data: &[f32]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_text = if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape_text}, }}");
    // Pad so the data starts on a 64-byte boundary, the header ending in '\n'.
    let unpadded = 10 + header.len() + 1;
    header.push_str(&" ".repeat((64 - unpadded % 64) % 64));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + data.len() * 4);
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// Write a float32 `.npy` file.
pub fn write_npy(path: &Path, shape: &[usize], data: &[f32]) -> Result<(), NnError> {
    std::fs::write(path, encode_npy(shape, data)).map_err(|source| NnError::Io {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip() {
        let data: Vec<f32> = (0..12).map(|i| i as f32 * 0.5 - 1.0).collect();
        let bytes = encode_npy(&[3, 4], &data);
        assert_eq!((bytes.len() - 48) % 64, 0); // 10 + header is a multiple of 64
        let back = parse_npy(&bytes, Path::new("x.npy")).expect("parses");
        assert_eq!(back.shape, vec![3, 4]);
        assert_eq!(back.data, data);
    }

    #[test]
    fn rejects_wrong_dtype() {
        let mut bytes = encode_npy(&[2], &[1.0, 2.0]);
        let pos = bytes.windows(3).position(|w| w == b"<f4").expect("descr");
        bytes[pos + 2] = b'8';
        assert!(parse_npy(&bytes, Path::new("x.npy")).is_err());
    }
}
