//! NumPy `.npy` files (format 1.0, little-endian, C order): the arrays the
//! CLI writes for users' Python tools and reads back (query points).

use std::path::Path;

use thiserror::Error;

use crate::fileio::{write_atomically, FileError};

/// Why bytes are not a `.npy` array this module reads.
#[derive(Clone, Debug, Error, PartialEq, Eq)]
pub enum NpyError {
    /// No `\x93NUMPY` magic.
    #[error("not a .npy file (bad magic)")]
    BadMagic,
    /// A format version other than 1, 2 or 3.
    #[error("unsupported .npy version {0}")]
    Version(u8),
    /// The header is cut short or not text.
    #[error("truncated .npy header")]
    TruncatedHeader,
    /// A header field is missing.
    #[error("no '{0}' in header")]
    MissingField(&'static str),
    /// An element type other than little-endian float32/float64.
    #[error("dtype {0} (expected little-endian float32 or float64)")]
    Dtype(String),
    /// Fortran-order data.
    #[error("Fortran-order arrays are not supported")]
    FortranOrder,
    /// The shape tuple does not parse.
    #[error("bad shape {0}")]
    Shape(String),
    /// Fewer data bytes than the shape needs.
    #[error("truncated: {bytes} data bytes for {values} values")]
    Truncated {
        /// Data bytes present.
        bytes: usize,
        /// Values the shape needs.
        values: usize,
    },
}

/// Element types written here.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dtype {
    /// `<f4`.
    F32,
    /// `|b1`.
    Bool,
}

impl Dtype {
    fn descr(self) -> &'static str {
        match self {
            Dtype::F32 => "<f4",
            Dtype::Bool => "|b1",
        }
    }
}

/// The bytes of a `.npy` file holding `data` (already in the dtype's layout).
pub fn encode(dtype: Dtype, shape: &[usize], data: &[u8]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_txt = match dims.len() {
        1 => format!("({},)", dims[0]),
        _ => format!("({})", dims.join(", ")),
    };
    let mut header = format!(
        "{{'descr': '{}', 'fortran_order': False, 'shape': {shape_txt}, }}",
        dtype.descr()
    );
    // Magic (6) + version (2) + length (2) + header + '\n' is a multiple of 64.
    let unpadded = 10 + header.len() + 1;
    header.push_str(&" ".repeat(unpadded.next_multiple_of(64) - unpadded));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + data.len());
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}

/// The bytes of a float32 `.npy` file.
pub fn encode_f32(shape: &[usize], data: &[f32]) -> Vec<u8> {
    assert_eq!(shape.iter().product::<usize>(), data.len(), "npy shape");
    encode(Dtype::F32, shape, bytemuck::cast_slice(data))
}

/// The bytes of a boolean `.npy` file.
pub fn encode_bool(shape: &[usize], data: &[bool]) -> Vec<u8> {
    assert_eq!(shape.iter().product::<usize>(), data.len(), "npy shape");
    let bytes: Vec<u8> = data.iter().map(|&b| b as u8).collect();
    encode(Dtype::Bool, shape, &bytes)
}

/// Writes float32 data atomically.
pub fn write_f32(path: &Path, shape: &[usize], data: &[f32]) -> Result<(), FileError> {
    write_atomically(path, &encode_f32(shape, data))
}

/// Writes booleans atomically.
pub fn write_bool(path: &Path, shape: &[usize], data: &[bool]) -> Result<(), FileError> {
    write_atomically(path, &encode_bool(shape, data))
}

/// The header of a C-order `.npy` file: its dtype descriptor (e.g. `<f4`),
/// shape, and where the data starts.
fn header(bytes: &[u8]) -> Result<(String, Vec<usize>, usize), NpyError> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(NpyError::BadMagic);
    }
    let (header_len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => return Err(NpyError::Version(v)),
    };
    let header = bytes
        .get(start..start + header_len)
        .and_then(|h| std::str::from_utf8(h).ok())
        .ok_or(NpyError::TruncatedHeader)?;
    let field = |key: &str| -> Option<&str> {
        let at = header.find(&format!("'{key}'"))? + key.len() + 2;
        Some(header[at..].trim_start_matches([':', ' ']))
    };
    let descr = field("descr").ok_or(NpyError::MissingField("descr"))?;
    let descr = descr[..descr.find(',').unwrap_or(descr.len())]
        .trim()
        .trim_matches('\'')
        .to_string();
    if field("fortran_order").is_some_and(|v| v.starts_with("True")) {
        return Err(NpyError::FortranOrder);
    }
    let shape_txt = field("shape").ok_or(NpyError::MissingField("shape"))?;
    let bad_shape = || NpyError::Shape(shape_txt.chars().take(40).collect());
    let inner = shape_txt.strip_prefix('(').ok_or_else(bad_shape)?;
    let close = inner.find(')').ok_or_else(bad_shape)?;
    let shape: Vec<usize> = inner[..close]
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse()
                .map_err(|_| NpyError::Shape(format!("entry '{s}'")))
        })
        .collect::<Result<_, _>>()?;
    // A header may claim any shape: one whose size overflows is no file's.
    if shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .is_none()
    {
        return Err(NpyError::Shape(format!(
            "{shape:?} has more elements than memory"
        )));
    }
    Ok((descr, shape, start + header_len))
}

/// Parses a float32 (or float64, converted) C-order `.npy` file: shape and data.
pub fn decode_f32(bytes: &[u8]) -> Result<(Vec<usize>, Vec<f32>), NpyError> {
    let (descr, shape, start) = header(bytes)?;
    let width = match descr.as_str() {
        "<f4" => 4,
        "<f8" => 8,
        _ => return Err(NpyError::Dtype(format!("'{descr}'"))),
    };
    let n: usize = shape.iter().product();
    let data = &bytes[start..];
    if n.checked_mul(width).is_none_or(|b| data.len() < b) {
        return Err(NpyError::Truncated {
            bytes: data.len(),
            values: n,
        });
    }
    let values = data[..n * width]
        .chunks_exact(width)
        .map(|c| {
            if width == 4 {
                f32::from_le_bytes(c.try_into().expect("4 bytes"))
            } else {
                f64::from_le_bytes(c.try_into().expect("8 bytes")) as f32
            }
        })
        .collect();
    Ok((shape, values))
}

/// Parses a boolean (`|b1`) C-order `.npy` file: shape and values.
pub fn decode_bool(bytes: &[u8]) -> Result<(Vec<usize>, Vec<bool>), NpyError> {
    let (descr, shape, start) = header(bytes)?;
    if descr != "|b1" {
        return Err(NpyError::Dtype(format!(
            "'{descr}' (expected '|b1' booleans)"
        )));
    }
    let n: usize = shape.iter().product();
    let data = &bytes[start..];
    if data.len() < n {
        return Err(NpyError::Truncated {
            bytes: data.len(),
            values: n,
        });
    }
    Ok((shape, data[..n].iter().map(|&b| b != 0).collect()))
}
