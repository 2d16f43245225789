//! Tracks judged against ground truth with TAP-Vid's metrics (Doersch et al.
//! 2022, `compute_tapvid_metrics` in tapnet): ground-truth tracks come from
//! a sequence with exact depth and poses — each query is lifted with its
//! frame's depth, moved into every other frame with the poses, projected,
//! and counted visible where it lands in the image and agrees with that
//! frame's depth (not hidden by something nearer).

use glam::DVec2;

use crate::geometry::camera::sample_depth;
use crate::geometry::{Camera, DepthMap, Pose};
use crate::track::Query;

/// The distance thresholds of TAP-Vid, pixels of a [`TAPVID_SIZE`]² frame.
pub const THRESHOLDS: [f64; 5] = [1.0, 2.0, 4.0, 8.0, 16.0];

/// TAP-Vid scores positions in frames resized to 256×256: the thresholds
/// are pixels of that size, whatever the video's.
pub const TAPVID_SIZE: f64 = 256.0;

/// Which frames of a track are scored (tapnet's `query_mode`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum QueryMode {
    /// Every frame but the query's own (queries anywhere in the video).
    #[default]
    Strided,
    /// Only frames after the query's (TAP-Vid's "query first": the point is
    /// taken to be unseen before).
    First,
}

/// Positions `[x, y]` in a `width`×`height` frame scaled to TAP-Vid's
/// 256×256 frame (x and y each by their own factor, as its resizing does).
pub fn to_tapvid_frame(positions: &[[f64; 2]], width: usize, height: usize) -> Vec<[f64; 2]> {
    let (sx, sy) = (TAPVID_SIZE / width as f64, TAPVID_SIZE / height as f64);
    positions.iter().map(|p| [p[0] * sx, p[1] * sy]).collect()
}

/// Ground-truth tracks: `[N, T]` raster positions and visibility.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackTruth {
    /// `[N, T]` (x, y) raster pixels (undefined where not visible).
    pub positions: Vec<[f64; 2]>,
    /// `[N, T]` visible.
    pub visible: Vec<bool>,
}

/// Ground truth for `queries` from per-frame `depths` and camera-to-world
/// `poses`: visible where the projection is inside the image and the
/// frame's depth there is within `depth_tolerance` (relative) of the
/// point's depth.
pub fn ground_truth(
    queries: &[Query],
    depths: &[DepthMap],
    poses: &[Pose],
    camera: &Camera,
    depth_tolerance: f64,
) -> TrackTruth {
    let t = depths.len().min(poses.len());
    let mut positions = vec![[f64::NAN; 2]; queries.len() * t];
    let mut visible = vec![false; queries.len() * t];
    for (n, q) in queries.iter().enumerate() {
        let pixel = DVec2::new(q.x as f64 - 0.5, q.y as f64 - 0.5);
        let d = &depths[q.frame];
        let Some(z) = sample_depth(&d.data, d.width, d.height, pixel) else {
            continue;
        };
        let Some(p) = camera.lift(pixel, z) else {
            continue;
        };
        let world = poses[q.frame].rotation * p + poses[q.frame].translation;
        for f in 0..t {
            let pose = &poses[f];
            let local = pose.rotation.transpose() * (world - pose.translation);
            let Some(px) = camera.project(local) else {
                continue;
            };
            positions[n * t + f] = [px.x + 0.5, px.y + 0.5];
            let inside = px.x >= 0.0
                && px.y >= 0.0
                && px.x <= (camera.width - 1) as f64
                && px.y <= (camera.height - 1) as f64;
            if !inside {
                continue;
            }
            let dm = &depths[f];
            // A hole or a depth edge at the projection: the nearest sample decides.
            let surface = sample_depth(&dm.data, dm.width, dm.height, px).or_else(|| {
                Some(dm.at(px.x.round() as usize, px.y.round() as usize) as f64)
                    .filter(|v| *v > 0.0)
            });
            visible[n * t + f] =
                surface.is_some_and(|s| (s - local.z).abs() <= depth_tolerance * local.z);
        }
    }
    TrackTruth { positions, visible }
}

/// TAP-Vid's metrics (fractions in 0..1).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TapVidMetrics {
    /// Share of evaluated (point, frame) pairs whose visibility is predicted right.
    pub occlusion_accuracy: f64,
    /// Per threshold: share of ground-truth-visible pairs predicted within it.
    pub position_accuracy: [f64; 5],
    /// Per threshold: TP / (TP + FP + FN).
    pub jaccard: [f64; 5],
    /// Mean of `position_accuracy` (TAP-Vid's δ_avg).
    pub average_position_accuracy: f64,
    /// Mean of `jaccard` (AJ).
    pub average_jaccard: f64,
    /// Evaluated pairs (the frames the query mode scores).
    pub pairs: usize,
    /// Of them, visible in the ground truth.
    pub visible_pairs: usize,
}

/// The metrics of predicted `[N, T]` positions and visibility against the
/// truth, in the frames `mode` scores (the query frames never), with the
/// thresholds in the positions' pixels (scale them with
/// [`to_tapvid_frame`] first for TAP-Vid's numbers).
pub fn tapvid_metrics(
    predicted: &[[f64; 2]],
    predicted_visible: &[bool],
    truth: &TrackTruth,
    queries: &[Query],
    frames: usize,
    mode: QueryMode,
) -> TapVidMetrics {
    let mut m = TapVidMetrics::default();
    let (mut occ_right, mut tp, mut fp, mut correct) =
        (0usize, [0usize; 5], [0usize; 5], [0usize; 5]);
    for (n, q) in queries.iter().enumerate() {
        for f in 0..frames {
            let scored = match mode {
                QueryMode::Strided => f != q.frame,
                QueryMode::First => f > q.frame,
            };
            if !scored {
                continue;
            }
            let i = n * frames + f;
            m.pairs += 1;
            let (gv, pv) = (truth.visible[i], predicted_visible[i]);
            occ_right += (gv == pv) as usize;
            m.visible_pairs += gv as usize;
            let d2 = (predicted[i][0] - truth.positions[i][0]).powi(2)
                + (predicted[i][1] - truth.positions[i][1]).powi(2);
            for (k, thr) in THRESHOLDS.iter().enumerate() {
                let within = d2 < thr * thr;
                if within && gv {
                    correct[k] += 1;
                    if pv {
                        tp[k] += 1;
                    }
                }
                if pv && (!gv || !within) {
                    fp[k] += 1;
                }
            }
        }
    }
    let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    m.occlusion_accuracy = ratio(occ_right, m.pairs);
    for k in 0..5 {
        m.position_accuracy[k] = ratio(correct[k], m.visible_pairs);
        m.jaccard[k] = ratio(tp[k], m.visible_pairs + fp[k]);
    }
    m.average_position_accuracy = m.position_accuracy.iter().sum::<f64>() / 5.0;
    m.average_jaccard = m.jaccard.iter().sum::<f64>() / 5.0;
    m
}
