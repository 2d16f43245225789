//! Query points for the tracker, and the cleaning of its output into the
//! per-frame visible observations the lifting stage uses.

use std::path::Path;

use super::config::TrackError;
use super::tracker::Tracks;
use crate::gpu::synthetic::{fnv1a, splitmix64};

/// How query points are chosen. Queries are (t, y, x): a frame index and
/// raster pixels of that frame ((0, 0) is the top-left corner of the
/// top-left pixel), tapnet's convention.
#[derive(Clone, Debug, PartialEq)]
pub enum QuerySpec {
    /// `count` points uniform over the frames and the image, from `seed`.
    Uniform {
        /// Points.
        count: usize,
        /// PRNG seed (the same seed gives the same points).
        seed: u64,
    },
    /// `count` points spread over the frames in turn, each frame's points in
    /// the cells of a grid with a seeded jitter inside each cell: even
    /// coverage without the clumps of uniform sampling.
    JitteredGrid {
        /// Points.
        count: usize,
        /// PRNG seed.
        seed: u64,
    },
}

/// Uniform in [0, 1) from stream `name` at index `i`.
fn unit(state: u64, i: u64) -> f32 {
    (splitmix64(state, i) >> 40) as f32 / (1u32 << 24) as f32
}

impl QuerySpec {
    /// The queries for `frames` frames of `size` (height, width).
    pub fn generate(&self, frames: usize, size: (usize, usize)) -> Vec<[f32; 3]> {
        let (h, w) = (size.0 as f32, size.1 as f32);
        match *self {
            QuerySpec::Uniform { count, seed } => {
                let s = fnv1a("queries.uniform") ^ seed;
                (0..count as u64)
                    .map(|i| {
                        let t = ((unit(s, 3 * i) * frames as f32) as usize).min(frames - 1);
                        [t as f32, unit(s, 3 * i + 1) * h, unit(s, 3 * i + 2) * w]
                    })
                    .collect()
            }
            QuerySpec::JitteredGrid { count, seed } => {
                let s = fnv1a("queries.grid") ^ seed;
                let mut out = Vec::with_capacity(count);
                let mut draw = 0u64;
                for f in 0..frames {
                    let k = count / frames + usize::from(f < count % frames);
                    if k == 0 {
                        continue;
                    }
                    let cols = ((k as f32 * w / h).sqrt().ceil() as usize).max(1);
                    let rows = k.div_ceil(cols);
                    // A seeded shuffle of the cells picks k of them.
                    let mut cells: Vec<usize> = (0..rows * cols).collect();
                    for i in (1..cells.len()).rev() {
                        let j = (splitmix64(s, draw) % (i as u64 + 1)) as usize;
                        draw += 1;
                        cells.swap(i, j);
                    }
                    for &c in &cells[..k] {
                        let (r, col) = (c / cols, c % cols);
                        let y = (r as f32 + unit(s, draw)) * h / rows as f32;
                        let x = (col as f32 + unit(s, draw + 1)) * w / cols as f32;
                        draw += 2;
                        out.push([f as f32, y.min(h - 1e-3), x.min(w - 1e-3)]);
                    }
                }
                out
            }
        }
    }
}

/// Reads queries from a `.npy` file of float32 `N × 3` rows (t, y, x).
pub fn read_queries(path: &Path) -> Result<Vec<[f32; 3]>, TrackError> {
    let bytes = std::fs::read(path)
        .map_err(|e| TrackError::Input(format!("cannot read queries {}: {e}", path.display())))?;
    let (shape, data) = crate::npy::decode_f32(&bytes)
        .map_err(|e| TrackError::Input(format!("{}: {e}", path.display())))?;
    if shape.len() != 2 || shape[1] != 3 {
        return Err(TrackError::Input(format!(
            "{}: queries must be float32 N x 3 rows of (t, y, x), got shape {shape:?}",
            path.display()
        )));
    }
    Ok(data.chunks(3).map(|c| [c[0], c[1], c[2]]).collect())
}

/// One visible track point on one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    /// Index of the query (the track).
    pub track: usize,
    /// x in input pixels.
    pub x: f32,
    /// y in input pixels.
    pub y: f32,
}

/// The tracker's output cleaned for lifting: per frame, the tracks visible
/// there (tapnet's visibility rule) whose position lies inside the image.
#[derive(Clone, Debug, PartialEq)]
pub struct VisibleTracks {
    /// `frames[t]` lists the observations on frame t, by track index.
    pub frames: Vec<Vec<Observation>>,
    /// Tracks in the input.
    pub tracks: usize,
}

impl VisibleTracks {
    /// Keeps the visible, in-image points of `tracks` on frames of `size` (height, width).
    pub fn new(tracks: &Tracks, size: (usize, usize)) -> Self {
        let visible = tracks.visible();
        let t = tracks.frames;
        let frames = (0..t)
            .map(|f| {
                (0..tracks.points)
                    .filter_map(|n| {
                        let i = n * t + f;
                        let (x, y) = (tracks.tracks[2 * i], tracks.tracks[2 * i + 1]);
                        let inside =
                            (0.0..size.1 as f32).contains(&x) && (0.0..size.0 as f32).contains(&y);
                        (visible[i] && inside).then_some(Observation { track: n, x, y })
                    })
                    .collect()
            })
            .collect();
        Self {
            frames,
            tracks: tracks.points,
        }
    }

    /// Observations over all frames.
    pub fn len(&self) -> usize {
        self.frames.iter().map(Vec::len).sum()
    }

    /// No observation at all.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}
