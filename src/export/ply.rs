//! Coloured point clouds as binary little-endian PLY (`x y z` float,
//! `red green blue` uchar), the layout splat trainers take as initial points.

use std::path::Path;

use glam::Vec3;

use crate::fileio::{write_atomically, FileError};

/// A point with a colour.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ColoredPoint {
    /// Position.
    pub position: Vec3,
    /// RGB colour.
    pub color: [u8; 3],
}

const PROPERTIES: [&str; 6] = [
    "property float x",
    "property float y",
    "property float z",
    "property uchar red",
    "property uchar green",
    "property uchar blue",
];

/// The PLY file's bytes.
pub fn encode(points: &[ColoredPoint]) -> Vec<u8> {
    let mut out = format!(
        "ply\nformat binary_little_endian 1.0\nelement vertex {}\n{}\nend_header\n",
        points.len(),
        PROPERTIES.join("\n")
    )
    .into_bytes();
    out.reserve(points.len() * 15);
    for p in points {
        for v in p.position.to_array() {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&p.color);
    }
    out
}

/// Writes `points` atomically.
pub fn write(path: &Path, points: &[ColoredPoint]) -> Result<(), FileError> {
    write_atomically(path, &encode(points))
}

/// Reads a file with exactly the layout [`write()`] produces.
pub fn read(path: &Path) -> Result<Vec<ColoredPoint>, FileError> {
    let bytes = std::fs::read(path).map_err(|e| FileError::io(path, e))?;
    let end = b"end_header\n";
    let header_len = bytes
        .windows(end.len())
        .position(|w| w == end)
        .map(|p| p + end.len())
        .ok_or_else(|| FileError::invalid(path, "no 'end_header' line"))?;
    let header = std::str::from_utf8(&bytes[..header_len])
        .map_err(|_| FileError::invalid(path, "header is not text"))?;
    let lines: Vec<&str> = header
        .lines()
        .map(str::trim)
        .filter(|l| !l.starts_with("comment"))
        .collect();
    let count = match lines.as_slice() {
        ["ply", "format binary_little_endian 1.0", vertex, props @ .., "end_header"]
            if props == PROPERTIES =>
        {
            vertex
                .strip_prefix("element vertex ")
                .and_then(|n| n.parse::<usize>().ok())
                .ok_or_else(|| FileError::invalid(path, format!("bad element line '{vertex}'")))?
        }
        _ => {
            return Err(FileError::invalid(
                path,
                "expected a binary little-endian PLY with float x y z and uchar red green blue",
            ))
        }
    };
    let body = &bytes[header_len..];
    if body.len() != count * 15 {
        return Err(FileError::invalid(
            path,
            format!(
                "{} data bytes for {count} vertices (expected {})",
                body.len(),
                count * 15
            ),
        ));
    }
    Ok(body
        .chunks_exact(15)
        .map(|c| {
            let f = |i: usize| f32::from_le_bytes(c[4 * i..4 * i + 4].try_into().expect("4 bytes"));
            ColoredPoint {
                position: Vec3::new(f(0), f(1), f(2)),
                color: [c[12], c[13], c[14]],
            }
        })
        .collect())
}
