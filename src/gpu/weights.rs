//! Safetensors weights shared by every network: memory-mapped, looked up by
//! name with the expected shape, converted to f32 on upload.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use safetensors::tensor::{Dtype, Metadata};
use thiserror::Error;

use super::context::GpuContext;
use super::error::GpuError;
use super::tensor::Tensor;

/// Problems with a weights file, always naming the file and, where it
/// applies, the tensor and both shapes.
#[derive(Debug, Error)]
pub enum WeightError {
    /// The file could not be read.
    #[error("cannot read weights file {path}: {error}")]
    Io {
        /// File.
        path: PathBuf,
        /// OS error.
        error: std::io::Error,
    },
    /// The file ends before a tensor's data does.
    #[error(
        "weights file {path} is truncated: tensor '{tensor}' needs bytes {start}..{end} of the data \
         section but the file holds only {available}; download it again"
    )]
    Truncated {
        /// File.
        path: PathBuf,
        /// First tensor that does not fit.
        tensor: String,
        /// Start of its data.
        start: usize,
        /// End of its data.
        end: usize,
        /// Bytes of data present.
        available: usize,
    },
    /// The header is not valid safetensors.
    #[error("weights file {path} is not a valid safetensors file: {msg}")]
    Corrupt {
        /// File.
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
    /// A tensor the model needs is absent.
    #[error("weights file {path} has no tensor '{tensor}' (expected shape {expected:?}){hint}")]
    Missing {
        /// File.
        path: PathBuf,
        /// Tensor name.
        tensor: String,
        /// Shape the model expects.
        expected: Vec<usize>,
        /// Close names present in the file, if any.
        hint: String,
    },
    /// A tensor has another shape than the model expects.
    #[error("weights file {path}: tensor '{tensor}' has shape {found:?}, expected {expected:?}")]
    Shape {
        /// File.
        path: PathBuf,
        /// Tensor name.
        tensor: String,
        /// Shape the model expects.
        expected: Vec<usize>,
        /// Shape in the file.
        found: Vec<usize>,
    },
    /// A tensor has a type that cannot be converted to f32.
    #[error("weights file {path}: tensor '{tensor}' has dtype {dtype}, expected F32, F16 or BF16")]
    Dtype {
        /// File.
        path: PathBuf,
        /// Tensor name.
        tensor: String,
        /// Its dtype.
        dtype: String,
    },
    /// A tensor holds NaN or infinity: a corrupt or badly converted
    /// checkpoint, whose every output would be meaningless.
    #[error(
        "weights file {path}: tensor '{tensor}' holds {count} non-finite values (first at element {first}); \
         the checkpoint is corrupt or was converted wrongly: download it again (weights/README.md)"
    )]
    NonFinite {
        /// File.
        path: PathBuf,
        /// Tensor name.
        tensor: String,
        /// How many values are NaN or infinite.
        count: usize,
        /// Index of the first.
        first: usize,
    },
    /// Uploading failed on the GPU side.
    #[error(transparent)]
    Gpu(#[from] GpuError),
}

/// A memory-mapped safetensors file.
pub struct Weights {
    path: PathBuf,
    mmap: memmap2::Mmap,
    header_len: usize,
    metadata: Metadata,
}

impl Weights {
    /// Opens and validates a safetensors file.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, WeightError> {
        let path = path.as_ref().to_path_buf();
        let file = std::fs::File::open(&path).map_err(|error| WeightError::Io {
            path: path.clone(),
            error,
        })?;
        // SAFETY: the map is read-only; the file must not be truncated by
        // another process while it is open, as for any memory-mapped reader.
        let mmap = unsafe { memmap2::Mmap::map(&file) }.map_err(|error| WeightError::Io {
            path: path.clone(),
            error,
        })?;
        match safetensors::SafeTensors::read_metadata(&mmap) {
            Ok((header_len, metadata)) => Ok(Self {
                path,
                mmap,
                header_len,
                metadata,
            }),
            Err(e) => Err(diagnose(&path, &mmap, e)),
        }
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Names of every tensor, sorted.
    pub fn names(&self) -> Vec<String> {
        let mut names: Vec<String> = self.metadata.tensors().into_keys().collect();
        names.sort();
        names
    }

    /// Whether the file has a tensor of this name.
    pub fn contains(&self, name: &str) -> bool {
        self.metadata.info(name).is_some()
    }

    /// Shape of a tensor, if present.
    pub fn shape_of(&self, name: &str) -> Option<Vec<usize>> {
        self.metadata.info(name).map(|i| i.shape.clone())
    }

    /// A tensor converted to f32 on the CPU, checked against `expected`
    /// shape and for non-finite values.
    pub fn host(&self, name: &str, expected: &[usize]) -> Result<Vec<f32>, WeightError> {
        let info = self
            .metadata
            .info(name)
            .ok_or_else(|| WeightError::Missing {
                path: self.path.clone(),
                tensor: name.to_string(),
                expected: expected.to_vec(),
                hint: self.similar_names(name),
            })?;
        if info.shape != expected {
            return Err(WeightError::Shape {
                path: self.path.clone(),
                tensor: name.to_string(),
                expected: expected.to_vec(),
                found: info.shape.clone(),
            });
        }
        let start = 8 + self.header_len + info.data_offsets.0;
        let end = 8 + self.header_len + info.data_offsets.1;
        let bytes = &self.mmap[start..end];
        let out = match info.dtype {
            Dtype::F32 => bytes
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect(),
            Dtype::F16 => bytes
                .chunks_exact(2)
                .map(|b| half::f16::from_le_bytes([b[0], b[1]]).to_f32())
                .collect(),
            Dtype::BF16 => bytes
                .chunks_exact(2)
                .map(|b| half::bf16::from_le_bytes([b[0], b[1]]).to_f32())
                .collect(),
            other => {
                return Err(WeightError::Dtype {
                    path: self.path.clone(),
                    tensor: name.to_string(),
                    dtype: format!("{other:?}"),
                })
            }
        };
        let out: Vec<f32> = out;
        if let Some(first) = out.iter().position(|v| !v.is_finite()) {
            return Err(WeightError::NonFinite {
                path: self.path.clone(),
                tensor: name.to_string(),
                count: out.iter().filter(|v| !v.is_finite()).count(),
                first,
            });
        }
        Ok(out)
    }

    /// A tensor uploaded to the GPU as f32 (its own buffer, not pooled).
    pub fn tensor(
        &self,
        ctx: &GpuContext,
        name: &str,
        expected: &[usize],
    ) -> Result<Tensor, WeightError> {
        let data = self.host(name, expected)?;
        Ok(Tensor::from_slice_unpooled(ctx, &data, expected, name)?)
    }

    /// Checks a whole checkpoint before anything is uploaded: every
    /// `(name, shape)` present with that shape (the first miss is a
    /// [`WeightError::Missing`] or [`WeightError::Shape`]). Returns the names
    /// in the file that are not expected, for the caller to judge.
    pub fn check_shapes(
        &self,
        expected: &[(String, Vec<usize>)],
    ) -> Result<Vec<String>, WeightError> {
        for (name, shape) in expected {
            match self.shape_of(name) {
                // The lookup's own error carries the close-name hint.
                None => drop(self.host(name, shape)?),
                Some(found) if &found != shape => {
                    return Err(WeightError::Shape {
                        path: self.path.clone(),
                        tensor: name.clone(),
                        expected: shape.clone(),
                        found,
                    })
                }
                Some(_) => {}
            }
        }
        let known: std::collections::HashSet<&str> =
            expected.iter().map(|(n, _)| n.as_str()).collect();
        Ok(self
            .names()
            .into_iter()
            .filter(|n| !known.contains(n.as_str()))
            .collect())
    }

    /// A view that prefixes every name with `prefix.`, mirroring a PyTorch module path.
    pub fn scope(&self, prefix: impl Into<String>) -> Scope<'_> {
        Scope {
            weights: self,
            prefix: prefix.into(),
        }
    }

    fn similar_names(&self, name: &str) -> String {
        let last = name.rsplit('.').next().unwrap_or(name);
        let mut close: Vec<String> = self
            .names()
            .into_iter()
            .filter(|n| n.ends_with(last))
            .collect();
        if close.is_empty() {
            return String::new();
        }
        close.sort_by_key(|n| common_prefix(n, name));
        close.reverse();
        close.truncate(3);
        let mut hint = String::from("; names in the file ending the same way: ");
        for (i, n) in close.iter().enumerate() {
            let _ = write!(hint, "{}'{n}'", if i > 0 { ", " } else { "" });
        }
        hint
    }
}

fn common_prefix(a: &str, b: &str) -> usize {
    a.bytes().zip(b.bytes()).take_while(|(x, y)| x == y).count()
}

/// A prefix into a [`Weights`] file (`backbone.encoder.layer.3` …).
#[derive(Clone)]
pub struct Scope<'a> {
    weights: &'a Weights,
    prefix: String,
}

impl<'a> Scope<'a> {
    /// A nested scope: `self.prefix + "." + name`.
    pub fn pp(&self, name: impl std::fmt::Display) -> Scope<'a> {
        Scope {
            weights: self.weights,
            prefix: self.full(&name.to_string()),
        }
    }

    /// The full name of `name` in this scope.
    pub fn full(&self, name: &str) -> String {
        if self.prefix.is_empty() {
            name.to_string()
        } else {
            format!("{}.{name}", self.prefix)
        }
    }

    /// Whether the file has `name` in this scope.
    pub fn contains(&self, name: &str) -> bool {
        self.weights.contains(&self.full(name))
    }

    /// See [`Weights::host`].
    pub fn host(&self, name: &str, expected: &[usize]) -> Result<Vec<f32>, WeightError> {
        self.weights.host(&self.full(name), expected)
    }

    /// See [`Weights::tensor`].
    pub fn tensor(
        &self,
        ctx: &GpuContext,
        name: &str,
        expected: &[usize],
    ) -> Result<Tensor, WeightError> {
        self.weights.tensor(ctx, &self.full(name), expected)
    }
}

/// Turns a safetensors parse failure into an error that names the tensor
/// when the file is merely truncated.
fn diagnose(path: &Path, bytes: &[u8], err: safetensors::SafeTensorError) -> WeightError {
    let corrupt = |msg: String| WeightError::Corrupt {
        path: path.to_path_buf(),
        msg,
    };
    if bytes.len() < 8 {
        return corrupt(format!(
            "{} bytes, shorter than the 8-byte header length",
            bytes.len()
        ));
    }
    let n = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes")) as usize;
    let Some(header) = bytes.get(8..8usize.saturating_add(n)) else {
        return corrupt(format!(
            "the header claims {n} bytes but the file has {}: truncated or not safetensors",
            bytes.len()
        ));
    };
    let Ok(json) = serde_json::from_slice::<serde_json::Value>(header) else {
        return corrupt(err.to_string());
    };
    let available = bytes.len() - 8 - n;
    let mut worst: Option<(String, usize, usize)> = None;
    if let Some(map) = json.as_object() {
        for (name, v) in map {
            let offs = v.get("data_offsets").and_then(|o| o.as_array());
            if let Some([s, e]) = offs.map(|o| o.as_slice()) {
                let (s, e) = (
                    s.as_u64().unwrap_or(0) as usize,
                    e.as_u64().unwrap_or(0) as usize,
                );
                if e > available && worst.as_ref().is_none_or(|w| s < w.1) {
                    worst = Some((name.clone(), s, e));
                }
            }
        }
    }
    match worst {
        Some((tensor, start, end)) => WeightError::Truncated {
            path: path.to_path_buf(),
            tensor,
            start,
            end,
            available,
        },
        None => corrupt(err.to_string()),
    }
}
