//! Lifting: the visible track points of each frame, times that frame's
//! depth, through the camera model (distortion removed), become 3D points
//! in camera coordinates with their track ids — SIM-Sync's input — after
//! the method's cleaning ([`clean`]): non-positive or missing depth, depth
//! beyond a maximum, points on depth discontinuities, and a two-view check
//! per consecutive frame pair. Each filter's count is reported.

pub mod clean;

use std::borrow::Cow;

use glam::DVec2;

use crate::geometry::camera::sample_depth;
use crate::geometry::{Camera, DepthMap};
use crate::pose::simsync::FrameObservations;
use crate::track::VisibleTracks;

pub use clean::{two_view_inliers, TwoViewOptions};

/// How tracks are lifted and cleaned.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LiftOptions {
    /// Points deeper than this (metres, or the depth source's units) are
    /// dropped: far depth is the least reliable (Depth-Anything metric
    /// indoor: 20, outdoor: 80; TUM's sensor: about 10).
    pub max_depth: f64,
    /// A point is on a discontinuity when a neighbour within one pixel
    /// differs in depth by more than this fraction.
    pub discontinuity: f64,
    /// The two-view check (`None`: off).
    pub two_view: Option<TwoViewOptions>,
}

impl Default for LiftOptions {
    fn default() -> Self {
        Self {
            max_depth: 10.0,
            discontinuity: 0.05,
            two_view: Some(TwoViewOptions::default()),
        }
    }
}

/// How many observations each filter removed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LiftStats {
    /// Visible observations in.
    pub observations: usize,
    /// No valid depth there (hole, non-positive, outside the map).
    pub no_depth: usize,
    /// Deeper than the maximum.
    pub too_far: usize,
    /// On a depth discontinuity.
    pub discontinuity: usize,
    /// Rejected by the two-view check.
    pub two_view: usize,
    /// Lifted points out.
    pub kept: usize,
}

/// Lifts `tracks` with `depths` (one map per frame, aligned with the
/// frames) through `camera`.
pub fn lift(
    tracks: &VisibleTracks,
    depths: &[DepthMap],
    camera: &Camera,
    options: &LiftOptions,
) -> (Vec<FrameObservations>, LiftStats) {
    let lifted = lift_each(
        tracks,
        |f| {
            Ok::<_, std::convert::Infallible>(
                depths.get(f).map(|m| FrameDepth::Map(Cow::Borrowed(m))),
            )
        },
        camera,
        options,
    );
    match lifted {
        Ok(l) => l,
        Err(never) => match never {},
    }
}

/// A frame's depth as lifting reads it.
#[derive(Clone, Debug)]
pub enum FrameDepth<'a> {
    /// A dense map, sampled at each observation (and checked for
    /// discontinuities around it).
    Map(Cow<'a, DepthMap>),
    /// The depth of some observations, `(index among the frame's
    /// observations, depth)` ascending: depth triangulated from the tracks,
    /// which has no neighbourhood to check.
    Observations(&'a [(usize, f64)]),
}

/// [`lift`] with each frame's depth asked for when its turn comes, so only
/// one map is held at a time (`depth_of(f)`: frame `f`'s depth, `None`
/// without one).
pub fn lift_each<'a, E>(
    tracks: &VisibleTracks,
    mut depth_of: impl FnMut(usize) -> Result<Option<FrameDepth<'a>>, E>,
    camera: &Camera,
    options: &LiftOptions,
) -> Result<(Vec<FrameObservations>, LiftStats), E> {
    let mut stats = LiftStats::default();
    // Two-view check first, on the image points: it needs no depth.
    let rejected = match &options.two_view {
        Some(tv) => clean::two_view_rejections(tracks, camera, tv),
        None => vec![Vec::new(); tracks.frames.len()],
    };
    let mut frames = Vec::with_capacity(tracks.frames.len());
    for (f, obs) in tracks.frames.iter().enumerate() {
        let mut out = FrameObservations {
            points: Vec::new(),
            tracks: Vec::new(),
            weights: None,
        };
        let depth = if obs.is_empty() { None } else { depth_of(f)? };
        for (k, o) in obs.iter().enumerate() {
            stats.observations += 1;
            if rejected[f].contains(&k) {
                stats.two_view += 1;
                continue;
            }
            // Tracks are raster pixels; depth maps and the camera put pixel
            // centres at integers.
            let pixel = DVec2::new(o.x as f64 - 0.5, o.y as f64 - 0.5);
            let z = match &depth {
                None => None,
                Some(FrameDepth::Map(map)) => sample_depth(&map.data, map.width, map.height, pixel),
                Some(FrameDepth::Observations(at)) => {
                    at.binary_search_by_key(&k, |p| p.0).ok().map(|i| at[i].1)
                }
            };
            let Some(z) = z else {
                stats.no_depth += 1;
                continue;
            };
            if z > options.max_depth {
                stats.too_far += 1;
                continue;
            }
            if let Some(FrameDepth::Map(map)) = &depth {
                if clean::on_discontinuity(map, pixel, z, options.discontinuity) {
                    stats.discontinuity += 1;
                    continue;
                }
            }
            let Some(p) = camera.lift(pixel, z) else {
                stats.no_depth += 1;
                continue;
            };
            out.points.push(p);
            out.tracks.push(o.track);
        }
        stats.kept += out.points.len();
        frames.push(out);
    }
    Ok((frames, stats))
}
