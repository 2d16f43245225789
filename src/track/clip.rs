//! What every point tracker takes and gives: a [`Clip`] of frames of one
//! size and [`Query`] points on them, and [`Tracks`] of query points through it (positions and the two
//! visibility logits tapnet's trackers emit; KLT gives the same layout), so
//! TAPIR, BootsTAPIR and Lucas-Kanade plug into one seam ([`PointTracker`]).

use image::RgbImage;

use super::config::TrackError;
use crate::geometry::ImageSize;
use crate::gpu::{GpuContext, Result as GpuResult, Tensor};

/// A point to track: a frame and raster pixels of that frame ((0, 0) is the
/// top-left corner of the top-left pixel). Query files keep tapnet's
/// `(t, y, x)` row order; only the TAPIR code uses that order inside.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Query {
    /// Frame index.
    pub frame: usize,
    /// Column, in pixels.
    pub x: f32,
    /// Row, in pixels.
    pub y: f32,
}

impl Query {
    /// tapnet's `(t, y, x)`.
    pub fn tyx(&self) -> [f32; 3] {
        [self.frame as f32, self.y, self.x]
    }
}

/// A point tracker: where each query point is in every frame of a clip, and
/// whether it is visible there. The pipeline's tracks stage, the `track`
/// command and the benchmarks drive every tracker through this.
pub trait PointTracker {
    /// Tracks `queries` (frame indices local to the clip) through `clip`,
    /// calling `progress(done, total)` as work finishes.
    fn track_with_progress(
        &self,
        ctx: &GpuContext,
        clip: &Clip,
        queries: &[Query],
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Tracks, TrackError>;

    /// [`PointTracker::track_with_progress`] without progress.
    fn track(
        &self,
        ctx: &GpuContext,
        clip: &Clip,
        queries: &[Query],
    ) -> Result<Tracks, TrackError> {
        self.track_with_progress(ctx, clip, queries, &mut |_, _| {})
    }
}

/// A video as the tracker takes it: RGB frames of one size.
#[derive(Clone, Debug)]
pub struct Clip {
    frames: Vec<RgbImage>,
}

impl Clip {
    /// Frames of equal size (at least one).
    pub fn new(frames: Vec<RgbImage>) -> Result<Self, TrackError> {
        let first = frames
            .first()
            .ok_or_else(|| TrackError::Input("no frames".into()))?;
        let size = first.dimensions();
        if let Some((i, f)) = frames
            .iter()
            .enumerate()
            .find(|(_, f)| f.dimensions() != size)
        {
            return Err(TrackError::Input(format!(
                "frame {i} is {}x{}, frame 0 is {}x{}",
                f.width(),
                f.height(),
                size.0,
                size.1
            )));
        }
        Ok(Self { frames })
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Never true (a clip has a frame).
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// The frames' size.
    pub fn size(&self) -> ImageSize {
        ImageSize::of(&self.frames[0])
    }

    /// The frames.
    pub fn frames(&self) -> &[RgbImage] {
        &self.frames
    }

    /// Frames `range` as `[F, 3, H, W]` in [-1, 1] (uint8 / 255 · 2 − 1, as tapnet).
    pub(crate) fn upload(
        &self,
        ctx: &GpuContext,
        range: std::ops::Range<usize>,
    ) -> GpuResult<Tensor> {
        let ImageSize {
            width: w,
            height: h,
        } = self.size();
        let mut data = vec![0f32; range.len() * 3 * h * w];
        for (k, f) in self.frames[range.clone()].iter().enumerate() {
            let planes = &mut data[k * 3 * h * w..(k + 1) * 3 * h * w];
            for (i, p) in f.pixels().enumerate() {
                for c in 0..3 {
                    planes[c * h * w + i] = p[c] as f32 / 255.0 * 2.0 - 1.0;
                }
            }
        }
        Tensor::from_slice(ctx, &data, &[range.len(), 3, h, w])
    }
}

/// Tracker outputs for N queries over T frames, in input pixels.
#[derive(Clone, Debug, PartialEq)]
pub struct Tracks {
    /// Queries.
    pub points: usize,
    /// Frames.
    pub frames: usize,
    /// `[N, T, 2]`: x then y, raster pixels of the input (0, 0 is the top-left corner).
    pub tracks: Vec<f32>,
    /// `[N, T]` occlusion logits (higher: more likely occluded).
    pub occlusion: Vec<f32>,
    /// `[N, T]` logits of the position being far off (higher: less reliable).
    pub expected_dist: Vec<f32>,
}

impl Tracks {
    /// Writes (or adds `weight` times) a chunk's tracks starting at query `q0`.
    pub(crate) fn set(&mut self, q0: usize, chunk: &Tracks, weight: f32, add: bool) {
        let o = q0 * self.frames;
        let put = |dst: &mut [f32], src: &[f32]| {
            for (d, &v) in dst.iter_mut().zip(src) {
                *d = if add { *d + weight * v } else { weight * v };
            }
        };
        put(&mut self.tracks[2 * o..], &chunk.tracks);
        put(&mut self.occlusion[o..], &chunk.occlusion);
        put(&mut self.expected_dist[o..], &chunk.expected_dist);
    }

    /// `[N, T]`: (1 − σ(occlusion)) · (1 − σ(expected_dist)) > ½, tapnet's rule.
    pub fn visible(&self) -> Vec<bool> {
        let s = |x: f32| 1.0 / (1.0 + (-x).exp());
        self.occlusion
            .iter()
            .zip(&self.expected_dist)
            .map(|(&o, &e)| (1.0 - s(o)) * (1.0 - s(e)) > 0.5)
            .collect()
    }
}
