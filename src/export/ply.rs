//! Coloured point clouds as binary little-endian PLY (`x y z` float,
//! `red green blue` uchar), the layout splat trainers take as initial points.

use std::path::Path;

use glam::Vec3;

use crate::fileio::ply::{parse_header, Scalar};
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

/// Reads a point cloud: the `vertex` element's `x`, `y`, `z` (any scalar
/// type) and, when present, `red`, `green`, `blue` as uchar (grey without
/// them), whatever other properties or elements the file has (normals, a
/// COLMAP `fused.ply`'s, faces after the vertices). The layout [`write()`]
/// produces is one such file. Parsed by the crate's one PLY container.
pub fn read(path: &Path) -> Result<Vec<ColoredPoint>, FileError> {
    let bytes = std::fs::read(path).map_err(|e| FileError::io(path, e))?;
    let (header, body) = parse_header(&bytes, path)?;
    header.check_length(body.len(), path)?;
    let what = "a point cloud has float x, y, z (and uchar red, green, blue) per vertex";
    let index = header
        .index("vertex")
        .ok_or_else(|| FileError::invalid(path, format!("no element 'vertex': {what}")))?;
    let element = &header.elements[index];
    let [x, y, z] = element.fields(["x", "y", "z"], what, path)?;
    let colour = if element.properties.iter().any(|p| p.name == "red") {
        let c = |n: &str| element.typed_field(n, Scalar::U8, what, path);
        Some([c("red")?, c("green")?, c("blue")?])
    } else {
        None
    };
    let data = header.element_bytes(index, body, path)?;
    if element.row_size == 0 {
        return Ok(Vec::new());
    }
    Ok(data
        .chunks_exact(element.row_size)
        .map(|row| ColoredPoint {
            position: Vec3::new(x.f32(row), y.f32(row), z.f32(row)),
            color: colour.map_or([128; 3], |c| c.map(|f| f.u8(row))),
        })
        .collect())
}
