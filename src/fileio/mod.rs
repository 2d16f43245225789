//! File errors shared by the dataset readers and the exporters (always
//! naming the file, and the line where there is one), and atomic writes.

use std::io::Write;
use std::path::{Path, PathBuf};

use thiserror::Error;

mod folder;
pub(crate) mod ply;
pub(crate) use folder::{remove_dead_temporaries, safe_relative};
pub use folder::{OutputFolder, JOURNAL};

/// A problem with one file.
#[derive(Debug, Error)]
pub enum FileError {
    /// The file could not be read or written.
    #[error("{path}: {error}")]
    Io {
        /// File.
        path: PathBuf,
        /// OS error.
        error: std::io::Error,
    },
    /// A line of a text file is malformed.
    #[error("{path}:{line}: {msg}")]
    Parse {
        /// File.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        msg: String,
    },
    /// The file as a whole is unusable (bad image, bad header, missing piece).
    #[error("{path}: {msg}")]
    Invalid {
        /// File.
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
}

impl FileError {
    /// An [`FileError::Invalid`] for `path`.
    pub fn invalid(path: &Path, msg: impl Into<String>) -> Self {
        FileError::Invalid {
            path: path.to_path_buf(),
            msg: msg.into(),
        }
    }

    /// A [`FileError::Parse`] for line `line` (1-based) of `path`.
    pub fn parse(path: &Path, line: usize, msg: impl Into<String>) -> Self {
        FileError::Parse {
            path: path.to_path_buf(),
            line,
            msg: msg.into(),
        }
    }

    /// A [`FileError::Io`] for `path`.
    pub fn io(path: &Path, error: std::io::Error) -> Self {
        FileError::Io {
            path: path.to_path_buf(),
            error,
        }
    }
}

/// `p` made absolute with its symbolic links resolved as far as it exists
/// (the rest appended as written), so two spellings of one folder compare equal.
pub(crate) fn resolved(p: &Path) -> PathBuf {
    let absolute = if p.is_absolute() {
        p.to_path_buf()
    } else {
        std::env::current_dir().unwrap_or_default().join(p)
    };
    let mut existing = absolute.clone();
    let mut rest = Vec::new();
    while !existing.exists() {
        match (
            existing.file_name().map(|n| n.to_os_string()),
            existing.parent(),
        ) {
            (Some(name), Some(parent)) => {
                rest.push(name);
                existing = parent.to_path_buf();
            }
            _ => break,
        }
    }
    let mut out = existing.canonicalize().unwrap_or(existing);
    for name in rest.iter().rev() {
        out.push(name);
    }
    out
}

/// Reads a whole text file.
pub fn read_text(path: &Path) -> Result<String, FileError> {
    std::fs::read_to_string(path).map_err(|e| FileError::io(path, e))
}

/// Writes `bytes` to a temporary file beside `path`, then renames it over
/// `path`, so readers never see a half-written file.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), FileError> {
    replace_file(path, bytes).map_err(|e| FileError::io(path, e))
}

/// [`write_atomically`] with the bare OS error, for callers with their own error type.
pub fn replace_file(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(format!(".tmp{}", std::process::id()));
    let tmp = PathBuf::from(tmp);
    let mut f = std::fs::File::create(&tmp)?;
    f.write_all(bytes).and_then(|_| f.sync_all())?;
    std::fs::rename(&tmp, path)
}

/// Encodes `image` as PNG (8- or 16-bit, as its pixel type says) and writes
/// it atomically.
pub fn write_png<P>(
    path: &Path,
    image: &image::ImageBuffer<P, Vec<P::Subpixel>>,
) -> Result<(), FileError>
where
    P: image::Pixel + image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
{
    let bytes = encode_png(image).map_err(|e| FileError::invalid(path, e))?;
    write_atomically(path, &bytes)
}

/// The bytes of `image` as a PNG file.
pub fn encode_png<P>(image: &image::ImageBuffer<P, Vec<P::Subpixel>>) -> Result<Vec<u8>, String>
where
    P: image::Pixel + image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
{
    let mut bytes = Vec::new();
    image
        .write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Png,
        )
        .map_err(|e| format!("encoding PNG: {e}"))?;
    Ok(bytes)
}

/// Splits a text file into its data lines: `(1-based line number, trimmed
/// text)`, skipping blank lines and `#` comments.
pub fn data_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'))
}

/// Parses whitespace-separated numbers of one line, naming the offending field.
pub fn parse_numbers(path: &Path, line: usize, text: &str) -> Result<Vec<f64>, FileError> {
    text.split_whitespace()
        .map(|f| match f.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(FileError::parse(
                path,
                line,
                format!("'{f}' is not a finite number"),
            )),
        })
        .collect()
}
