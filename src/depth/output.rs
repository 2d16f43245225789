//! Depth maps to files: float32 `.npy`, 16-bit PNG, colour-mapped preview.
//! Every file is written atomically (temporary file, then rename).

use std::path::Path;

use image::{ImageBuffer, Luma, Rgb, RgbImage};

use super::DepthError;
use crate::fileio::{encode_png, write_atomically, write_png};
use crate::geometry::{DepthMap, DepthUnit};

/// `H x W` float32 `.npy`.
pub fn write_npy(map: &DepthMap, path: &Path) -> Result<(), DepthError> {
    Ok(write_atomically(path, &encode_npy(map))?)
}

/// The bytes of [`write_npy`]'s file.
pub fn encode_npy(map: &DepthMap) -> Vec<u8> {
    crate::npy::encode_f32(&[map.height, map.width], &map.data)
}

/// The finite range of the map (0..1 if empty).
fn range(data: &[f32]) -> (f32, f32) {
    let (lo, hi) = data
        .iter()
        .filter(|v| v.is_finite())
        .fold((f32::MAX, f32::MIN), |(lo, hi), &v| (lo.min(v), hi.max(v)));
    if lo > hi {
        (0.0, 1.0)
    } else {
        (lo, hi)
    }
}

/// 16-bit PNG: millimetres for metric maps (saturating at 65.535 m), the
/// map's own min..max stretched to 0..65535 for relative ones.
pub fn write_png16(map: &DepthMap, path: &Path) -> Result<(), DepthError> {
    Ok(write_png(path, &png16(map))?)
}

/// The bytes of [`write_png16`]'s file.
pub fn encode_png16(map: &DepthMap) -> Result<Vec<u8>, DepthError> {
    encode_png(&png16(map)).map_err(DepthError::Input)
}

fn png16(map: &DepthMap) -> ImageBuffer<Luma<u16>, Vec<u16>> {
    let (lo, hi) = range(&map.data);
    let to_u16 = |v: f32| -> u16 {
        let x = match map.unit {
            DepthUnit::Metres => v * 1000.0,
            DepthUnit::Relative => (v - lo) / (hi - lo).max(f32::MIN_POSITIVE) * 65535.0,
        };
        if x.is_finite() {
            x.round().clamp(0.0, 65535.0) as u16
        } else {
            0
        }
    };
    ImageBuffer::from_raw(
        map.width as u32,
        map.height as u32,
        map.data.iter().map(|&v| to_u16(v)).collect(),
    )
    .expect("buffer of the right size")
}

/// Google's Turbo colour map, polynomial approximation (t in 0..1).
fn turbo(t: f32) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0) as f64;
    let poly = |c: [f64; 6]| {
        let v = c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * (c[4] + t * c[5]))));
        (v.clamp(0.0, 1.0) * 255.0).round() as u8
    };
    [
        poly([
            0.13572138,
            4.61539260,
            -42.66032258,
            132.13108234,
            -152.94239396,
            59.28637943,
        ]),
        poly([
            0.09140261,
            2.19418839,
            4.84296658,
            -14.18503333,
            4.27729857,
            2.82956604,
        ]),
        poly([
            0.10667330,
            12.64194608,
            -60.58204836,
            110.36276771,
            -89.90310912,
            27.34824973,
        ]),
    ]
}

/// A preview a person can read: near is warm, far is cold (relative maps
/// are disparity-like, so large values are near; metric maps are inverted).
pub fn preview(map: &DepthMap) -> RgbImage {
    let (lo, hi) = range(&map.data);
    let span = (hi - lo).max(f32::MIN_POSITIVE);
    RgbImage::from_fn(map.width as u32, map.height as u32, |x, y| {
        let v = map.data[y as usize * map.width + x as usize];
        let t = (v - lo) / span;
        let near = match map.unit {
            DepthUnit::Relative => t,
            DepthUnit::Metres => 1.0 - t,
        };
        Rgb(turbo(near))
    })
}

/// Writes [`preview`] as a PNG.
pub fn write_preview(map: &DepthMap, path: &Path) -> Result<(), DepthError> {
    Ok(write_png(path, &preview(map))?)
}

/// The bytes of [`write_preview`]'s file.
pub fn encode_preview(map: &DepthMap) -> Result<Vec<u8>, DepthError> {
    encode_png(&preview(map)).map_err(DepthError::Input)
}
