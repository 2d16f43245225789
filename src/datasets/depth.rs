//! Depth maps and their 16-bit PNG encoding (TUM: value = metres × 5000,
//! 0 = no measurement).

use std::path::Path;

use crate::fileio::{write_png, FileError};

/// A row-major depth map in metres; 0 marks pixels without a measurement.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthMap {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width * height` depths, row by row.
    pub data: Vec<f32>,
}

impl DepthMap {
    /// Depth at pixel `(x, y)`.
    pub fn at(&self, x: u32, y: u32) -> f32 {
        self.data[(y * self.width + x) as usize]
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
            width,
            height,
            data,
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
            self.width,
            self.height,
            raw,
        )
        .expect("data has width*height values");
        write_png(path, &img)
    }
}
