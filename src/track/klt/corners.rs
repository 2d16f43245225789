//! Shi-Tomasi corners as OpenCV's `goodFeaturesToTrack` chooses them: the
//! minimum eigenvalue of the gradient matrix on the GPU, then the
//! threshold, the non-maximum suppression and the minimum distance on the
//! CPU; and the query points the trackers start from.

use image::RgbImage;

use super::{dispatch, grey, KltParams, MIN_EIGEN};
use crate::geometry::ImageSize;
use crate::gpu::{GpuContext, Result as GpuResult, Tensor};
use crate::track::clip::{Clip, Query, Tracks};

/// How corners are chosen (`goodFeaturesToTrack`'s parameters).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CornerOptions {
    /// Most corners.
    pub max_corners: usize,
    /// Kept where the minimum eigenvalue is at least this share of the largest.
    pub quality: f32,
    /// Least distance between corners, pixels.
    pub min_distance: f32,
}

impl Default for CornerOptions {
    fn default() -> Self {
        Self {
            max_corners: 1000,
            quality: 0.01,
            min_distance: 5.0,
        }
    }
}

/// `cornerMinEigenVal` (block 3, Sobel 3) of grey values on the GPU.
pub fn min_eigen_map(ctx: &GpuContext, grey: &Tensor, size: ImageSize) -> GpuResult<Vec<f32>> {
    let out = Tensor::uninit(ctx, &[size.height, size.width])?;
    let p = KltParams {
        width: size.width as u32,
        height: size.height as u32,
        ..Default::default()
    };
    dispatch(ctx, &MIN_EIGEN, &p, &[grey, &out], size.pixels())?;
    out.to_vec(ctx)
}

/// Shi-Tomasi corners as `goodFeaturesToTrack` selects them from the
/// minimum-eigenvalue map: above `quality` × the largest value, local
/// maxima of a 3×3 neighbourhood (not on the 1-pixel border), strongest
/// first, none within `min_distance` of a stronger one, at most
/// `max_corners`. Positions in OpenCV's convention.
pub fn select_corners(eig: &[f32], size: ImageSize, options: &CornerOptions) -> Vec<[f32; 2]> {
    let (w, h) = (size.width, size.height);
    let max = eig.iter().copied().fold(0.0f32, f32::max);
    let threshold = max * options.quality;
    let mut candidates: Vec<(f32, usize)> = Vec::new();
    for y in 1..h.saturating_sub(1) {
        for x in 1..w.saturating_sub(1) {
            let v = eig[y * w + x];
            if v <= threshold {
                continue;
            }
            let mut is_max = true;
            for dy in 0..3 {
                for dx in 0..3 {
                    if eig[(y + dy - 1) * w + x + dx - 1] > v {
                        is_max = false;
                    }
                }
            }
            if is_max {
                candidates.push((v, y * w + x));
            }
        }
    }
    // Strongest first; equal values with the later pixel first, as OpenCV's
    // sort of pointers into the map leaves them.
    candidates.sort_by(|a, b| b.0.total_cmp(&a.0).then(b.1.cmp(&a.1)));
    let d = options.min_distance.max(0.0);
    let cell = d.max(1.0);
    let (gw, gh) = (
        (w as f32 / cell).ceil() as usize + 1,
        (h as f32 / cell).ceil() as usize + 1,
    );
    let mut grid: Vec<Vec<[f32; 2]>> = vec![Vec::new(); gw * gh];
    let mut out = Vec::new();
    for (_, at) in candidates {
        if out.len() >= options.max_corners {
            break;
        }
        let (x, y) = ((at % w) as f32, (at / w) as f32);
        let (cx, cy) = ((x / cell) as usize, (y / cell) as usize);
        let mut free = true;
        'scan: for gy in cy.saturating_sub(1)..=(cy + 1).min(gh - 1) {
            for gx in cx.saturating_sub(1)..=(cx + 1).min(gw - 1) {
                for p in &grid[gy * gw + gx] {
                    if (p[0] - x).powi(2) + (p[1] - y).powi(2) < d * d {
                        free = false;
                        break 'scan;
                    }
                }
            }
        }
        if free {
            grid[cy * gw + cx].push([x, y]);
            out.push([x, y]);
        }
    }
    out
}

/// Corners of an RGB frame (OpenCV's convention).
pub fn corners(
    ctx: &GpuContext,
    image: &RgbImage,
    options: &CornerOptions,
) -> GpuResult<Vec<[f32; 2]>> {
    let size = ImageSize::of(image);
    let g = grey(ctx, image)?;
    Ok(select_corners(
        &min_eigen_map(ctx, &g, size)?,
        size,
        options,
    ))
}

/// Corner queries on `frames` of `clip` (`per_frame` each), in raster
/// pixels, and on later frames fresh corners away from the live tracks are
/// added by the caller with [`redetect`].
pub fn corner_queries(
    ctx: &GpuContext,
    clip: &Clip,
    frames: &[usize],
    per_frame: usize,
    options: &CornerOptions,
) -> GpuResult<Vec<Query>> {
    let mut out = Vec::new();
    for &f in frames {
        let Some(image) = clip.frames().get(f) else {
            continue;
        };
        let opts = CornerOptions {
            max_corners: per_frame,
            ..*options
        };
        for c in corners(ctx, image, &opts)? {
            out.push(Query {
                frame: f,
                x: c[0] + 0.5,
                y: c[1] + 0.5,
            });
        }
    }
    Ok(out)
}

/// New corner queries on frame `frame` at least `options.min_distance`
/// from every point visible there in `tracks`, up to `wanted` of them: how
/// a long video keeps enough live tracks.
pub fn redetect(
    ctx: &GpuContext,
    clip: &Clip,
    tracks: &Tracks,
    frame: usize,
    wanted: usize,
    options: &CornerOptions,
) -> GpuResult<Vec<Query>> {
    let Some(image) = clip.frames().get(frame) else {
        return Ok(Vec::new());
    };
    let visible = tracks.visible();
    let live: Vec<[f32; 2]> = (0..tracks.points)
        .filter(|&n| visible[n * tracks.frames + frame])
        .map(|n| {
            let i = n * tracks.frames + frame;
            [tracks.tracks[2 * i], tracks.tracks[2 * i + 1]]
        })
        .collect();
    corners_away_from(ctx, image, frame, &live, wanted, options)
}

/// Up to `wanted` corner queries on `image` (frame `frame`) at least
/// `options.min_distance` from each of the `live` points (raster pixels):
/// [`redetect`] for points that are not a [`Tracks`], such as the tracks a
/// chunk of a long video hands to the next.
pub fn corners_away_from(
    ctx: &GpuContext,
    image: &RgbImage,
    frame: usize,
    live: &[[f32; 2]],
    wanted: usize,
    options: &CornerOptions,
) -> GpuResult<Vec<Query>> {
    // Corners are in OpenCV's pixel-centre coordinates, the live points raster.
    let live: Vec<[f32; 2]> = live.iter().map(|p| [p[0] - 0.5, p[1] - 0.5]).collect();
    let d2 = options.min_distance * options.min_distance;
    let all = corners(
        ctx,
        image,
        &CornerOptions {
            max_corners: usize::MAX,
            ..*options
        },
    )?;
    Ok(all
        .into_iter()
        .filter(|c| {
            live.iter()
                .all(|p| (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) >= d2)
        })
        .take(wanted)
        .map(|c| Query {
            frame,
            x: c[0] + 0.5,
            y: c[1] + 0.5,
        })
        .collect())
}
