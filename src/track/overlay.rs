//! Tracks drawn on their frames, as the method's figures show them: each
//! track a colour (a rainbow over its query's x position), a fading trail of
//! its recent positions, a filled dot where it is visible and a hollow ring
//! where the network thinks it is occluded.

use image::{Rgb, RgbImage};

use super::clip::Query;
use super::clip::Tracks;

/// Drawing options.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OverlayStyle {
    /// Frames of trail behind the current position.
    pub trail: usize,
    /// Dot radius in pixels.
    pub radius: f32,
}

impl Default for OverlayStyle {
    fn default() -> Self {
        Self {
            trail: 8,
            radius: 3.0,
        }
    }
}

fn hue(h: f32) -> [f32; 3] {
    let h = h.rem_euclid(1.0) * 6.0;
    let x = 1.0 - ((h % 2.0) - 1.0).abs();
    match h as usize {
        0 => [1.0, x, 0.0],
        1 => [x, 1.0, 0.0],
        2 => [0.0, 1.0, x],
        3 => [0.0, x, 1.0],
        4 => [x, 0.0, 1.0],
        _ => [1.0, 0.0, x],
    }
}

fn blend(img: &mut RgbImage, x: i64, y: i64, c: [f32; 3], a: f32) {
    if x < 0 || y < 0 || x >= img.width() as i64 || y >= img.height() as i64 {
        return;
    }
    let p = img.get_pixel_mut(x as u32, y as u32);
    for k in 0..3 {
        p[k] = (p[k] as f32 * (1.0 - a) + c[k] * 255.0 * a).round() as u8;
    }
}

/// A disc (or a ring of width 1.5 px) with soft edges.
fn disc(img: &mut RgbImage, cx: f32, cy: f32, r: f32, c: [f32; 3], ring: bool) {
    let reach = r.ceil() as i64 + 1;
    for y in cy as i64 - reach..=cy as i64 + reach {
        for x in cx as i64 - reach..=cx as i64 + reach {
            let d = ((x as f32 + 0.5 - cx).powi(2) + (y as f32 + 0.5 - cy).powi(2)).sqrt();
            let a = if ring {
                (1.0 - ((d - r + 0.75).abs() - 0.75).max(0.0)).clamp(0.0, 1.0)
            } else {
                (r + 0.5 - d).clamp(0.0, 1.0)
            };
            if a > 0.0 {
                blend(img, x, y, c, a);
            }
        }
    }
}

fn line(img: &mut RgbImage, (x0, y0): (f32, f32), (x1, y1): (f32, f32), c: [f32; 3]) {
    let steps = ((x1 - x0).abs().max((y1 - y0).abs()) * 2.0).ceil().max(1.0) as usize;
    for s in 0..=steps {
        let t = s as f32 / steps as f32;
        let (x, y) = (x0 + (x1 - x0) * t, y0 + (y1 - y0) * t);
        disc(img, x, y, 0.8, c, false);
    }
}

/// The frames with the tracks drawn on them.
pub fn draw(
    frames: &[RgbImage],
    tracks: &Tracks,
    queries: &[Query],
    style: &OverlayStyle,
) -> Vec<RgbImage> {
    let t = tracks.frames;
    let visible = tracks.visible();
    let width = frames.first().map_or(1, |f| f.width()) as f32;
    let at = |n: usize, f: usize| {
        (
            tracks.tracks[2 * (n * t + f)],
            tracks.tracks[2 * (n * t + f) + 1],
        )
    };
    frames
        .iter()
        .enumerate()
        .map(|(f, frame)| {
            let mut img = frame.clone();
            for n in 0..tracks.points {
                let colour = hue(queries[n].x / width * 0.85);
                let first = f.saturating_sub(style.trail);
                for g in first..f {
                    if visible[n * t + g] && visible[n * t + g + 1] {
                        let fade = (g + 1 - first) as f32 / (f - first + 1) as f32;
                        let dim = colour.map(|v| v * (0.4 + 0.6 * fade));
                        line(&mut img, at(n, g), at(n, g + 1), dim);
                    }
                }
                let (x, y) = at(n, f);
                if visible[n * t + f] {
                    disc(&mut img, x, y, style.radius + 1.0, [0.0; 3], false);
                    disc(&mut img, x, y, style.radius, colour, false);
                } else {
                    disc(&mut img, x, y, style.radius, colour, true);
                }
            }
            img
        })
        .collect()
}

/// Up to `count` frames, evenly spaced, side by side with a 4-pixel gap.
pub fn strip(frames: &[RgbImage], count: usize) -> RgbImage {
    let k = count.clamp(1, frames.len().max(1));
    let pick: Vec<usize> = (0..k)
        .map(|i| i * (frames.len() - 1) / (k - 1).max(1))
        .collect();
    let (w, h) = frames[0].dimensions();
    let gap = 4;
    let mut out = RgbImage::from_pixel(k as u32 * (w + gap) - gap, h, Rgb([255, 255, 255]));
    for (i, &f) in pick.iter().enumerate() {
        image::imageops::replace(&mut out, &frames[f], (i as u32 * (w + gap)) as i64, 0);
    }
    out
}
