//! Query points for the tracker, and the cleaning of its output into the
//! per-frame visible observations the lifting stage uses.

use std::path::Path;

use super::clip::{Query, Tracks};
use super::config::TrackError;
use crate::geometry::ImageSize;
use crate::seeded::{fnv1a, splitmix64, unit_f32 as unit};

/// Identifies a track: the index of its query.
pub type TrackId = u32;

/// How query points are chosen (frame index and raster pixels, see [`Query`]).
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

impl QuerySpec {
    /// The queries for `frames` frames of `size`.
    pub fn generate(&self, frames: usize, size: ImageSize) -> Vec<Query> {
        let (h, w) = (size.height as f32, size.width as f32);
        match *self {
            QuerySpec::Uniform { count, seed } => {
                let s = fnv1a("queries.uniform") ^ seed;
                (0..count as u64)
                    .map(|i| {
                        let t = ((unit(s, 3 * i) * frames as f32) as usize).min(frames - 1);
                        Query {
                            frame: t,
                            y: unit(s, 3 * i + 1) * h,
                            x: unit(s, 3 * i + 2) * w,
                        }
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
                        out.push(Query {
                            frame: f,
                            y: y.min(h - 1e-3),
                            x: x.min(w - 1e-3),
                        });
                    }
                }
                out
            }
        }
    }
}

/// Checks queries (read from `path`) against the clip they are for: each
/// on one of its `frames` frames and inside its `size` image, pixel centres
/// at integers (x in 0..=W-1, y in 0..=H-1). A query off the image would be
/// tracked from the border's texture and scored as if it meant something.
pub fn check_queries(
    queries: &[Query],
    frames: usize,
    size: ImageSize,
    path: &Path,
) -> Result<(), TrackError> {
    let (w, h) = ((size.width - 1) as f32, (size.height - 1) as f32);
    for (row, q) in queries.iter().enumerate() {
        let bad = |what: String| {
            TrackError::Input(format!(
                "{}: row {row} (t {}, y {}, x {}): {what}",
                path.display(),
                q.frame,
                q.y,
                q.x
            ))
        };
        if q.frame >= frames {
            return Err(bad(format!("frame {} of a {frames}-frame clip", q.frame)));
        }
        if !(0.0..=w).contains(&q.x) || !(0.0..=h).contains(&q.y) {
            return Err(bad(format!(
                "outside the {size} image (x in 0..={w}, y in 0..={h})"
            )));
        }
    }
    Ok(())
}

/// Reads queries from a `.npy` file of float32 `N × 3` rows (t, y, x).
pub fn read_queries(path: &Path) -> Result<Vec<Query>, TrackError> {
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
    data.chunks(3)
        .enumerate()
        .map(|(row, c)| {
            let bad = |what: String| {
                TrackError::Input(format!(
                    "{}: row {row} ({}, {}, {}): {what}",
                    path.display(),
                    c[0],
                    c[1],
                    c[2]
                ))
            };
            if !(c[0].is_finite() && c[0] >= 0.0 && c[0].fract() == 0.0) {
                return Err(bad(format!("t = {} is not a frame index", c[0])));
            }
            if !(c[1].is_finite() && c[2].is_finite()) {
                return Err(bad("y and x must be finite pixel coordinates".into()));
            }
            Ok(Query {
                frame: c[0] as usize,
                y: c[1],
                x: c[2],
            })
        })
        .collect()
}

/// The bytes of a queries file: float32 `N x 3` rows of (t, y, x), as
/// [`read_queries`] reads and tapnet takes them.
pub fn encode_queries(queries: &[Query]) -> Vec<u8> {
    let rows: Vec<f32> = queries.iter().flat_map(Query::tyx).collect();
    crate::npy::encode_f32(&[queries.len(), 3], &rows)
}

/// One visible track point on one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    /// The track (its query's index).
    pub track: TrackId,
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
    /// Keeps the visible, in-image points of `tracks` on frames of `size`.
    pub fn new(tracks: &Tracks, size: ImageSize) -> Self {
        let visible = tracks.visible();
        let t = tracks.frames;
        let frames = (0..t)
            .map(|f| {
                (0..tracks.points)
                    .filter_map(|n| {
                        let i = n * t + f;
                        let (x, y) = (tracks.tracks[2 * i], tracks.tracks[2 * i + 1]);
                        (visible[i] && size.contains(x, y)).then_some(Observation {
                            track: n as TrackId,
                            x,
                            y,
                        })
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
