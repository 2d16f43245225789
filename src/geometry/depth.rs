//! The one depth map type of every stage (sensor depth, Depth-Anything's
//! predictions, rendered depth) and the TUM 16-bit PNG encoding (value =
//! metres × 5000, 0 = no measurement).

use std::path::Path;

use crate::fileio::{write_png, FileError};

/// What the values of a [`DepthMap`] mean.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DepthUnit {
    /// Metres along the optical axis (sensors, metric models); 0 marks
    /// pixels without a measurement.
    Metres,
    /// A relative model's raw output (affine-invariant, larger is nearer).
    Relative,
}

/// A row-major depth map, `height` rows of `width` values.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthMap {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width * height` values, row by row.
    pub data: Vec<f32>,
    /// What the values mean.
    pub unit: DepthUnit,
}

impl DepthMap {
    /// Depth at pixel `(x, y)`.
    pub fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    /// Reads a 16-bit single-channel PNG; metres = value / `scale`.
    pub fn read_png(path: &Path, scale: f64) -> Result<Self, FileError> {
        let img = image::ImageReader::open(path)
            .map_err(|e| FileError::io(path, e))?
            .with_guessed_format()
            .map_err(|e| FileError::io(path, e))?
            .decode()
            .map_err(|e| FileError::invalid(path, format!("cannot decode depth image: {e}")))?;
        let img = match img {
            image::DynamicImage::ImageLuma16(g) => g,
            other => {
                return Err(FileError::invalid(
                    path,
                    format!(
                        "depth PNG must be 16-bit single-channel, found {:?}",
                        other.color()
                    ),
                ))
            }
        };
        let (width, height) = img.dimensions();
        let data = img
            .into_raw()
            .into_iter()
            .map(|v| (v as f64 / scale) as f32)
            .collect();
        Ok(Self {
            width: width as usize,
            height: height as usize,
            data,
            unit: DepthUnit::Metres,
        })
    }

    /// Writes a 16-bit PNG (value = metres × `scale`, rounded); invalid or
    /// out-of-range depths become 0. Atomic.
    pub fn write_png(&self, path: &Path, scale: f64) -> Result<(), FileError> {
        let raw: Vec<u16> = self
            .data
            .iter()
            .map(|&d| {
                let v = (d as f64 * scale).round();
                if d.is_finite() && d > 0.0 && v <= u16::MAX as f64 {
                    v as u16
                } else {
                    0
                }
            })
            .collect();
        let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(
            self.width as u32,
            self.height as u32,
            raw,
        )
        .expect("data has width*height values");
        write_png(path, &img)
    }
}
