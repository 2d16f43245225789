//! Cleaning lifted tracks: depth discontinuities and the two-view check.
//!
//! The paper checks each frame pair with a homography; a homography only
//! explains a plane or a pure rotation, so on a room or an object seen from
//! moving cameras it rejects good points. The epipolar constraint holds for
//! any static scene: here each consecutive pair gets a RANSAC fit of the
//! essential matrix (the eight-point algorithm on undistorted normalised
//! coordinates, [`crate::sfm::two_view::eight_point_rank2`], refit on
//! the inliers), and a point whose
//! Sampson distance exceeds the threshold in either of its pairs is removed.

use glam::DVec2;

use crate::geometry::camera::sample_depth;
use crate::geometry::{Camera, DepthMap};
use crate::seeded::splitmix64;
use crate::sfm::two_view::{eight_point_rank2, sampson2};
use crate::track::VisibleTracks;

/// The two-view check's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TwoViewOptions {
    /// Largest Sampson distance of an inlier, pixels.
    pub threshold_px: f64,
    /// RANSAC samples per pair.
    pub iterations: usize,
    /// Pairs with fewer shared tracks are not checked.
    pub min_shared: usize,
    /// Seed of the samples.
    pub seed: u64,
}

impl Default for TwoViewOptions {
    fn default() -> Self {
        Self {
            threshold_px: 1.0,
            iterations: 200,
            min_shared: 16,
            seed: 0,
        }
    }
}

/// Whether a neighbour within one pixel of `pixel` has a depth more than
/// `fraction` away from `z` (or no depth): the point may straddle an edge.
pub fn on_discontinuity(map: &DepthMap, pixel: DVec2, z: f64, fraction: f64) -> bool {
    for (dx, dy) in [(-1.0, 0.0), (1.0, 0.0), (0.0, -1.0), (0.0, 1.0)] {
        match sample_depth(&map.data, map.width, map.height, pixel + DVec2::new(dx, dy)) {
            Some(n) if (n - z).abs() <= fraction * z => {}
            _ => return true,
        }
    }
    false
}

/// Which of the normalised correspondences `a ↔ b` are inliers of a RANSAC
/// essential matrix at `threshold` (normalised units).
pub fn two_view_inliers(
    a: &[DVec2],
    b: &[DVec2],
    threshold: f64,
    iterations: usize,
    seed: u64,
) -> Vec<bool> {
    let n = a.len();
    if n < 8 {
        return vec![true; n];
    }
    let t2 = threshold * threshold;
    let mut best: Vec<bool> = vec![false; n];
    let mut best_count = 0;
    let mut draw = 0u64;
    for _ in 0..iterations {
        let mut idx = [0usize; 8];
        let mut k = 0;
        while k < 8 {
            let c = (splitmix64(seed, draw) % n as u64) as usize;
            draw += 1;
            if !idx[..k].contains(&c) {
                idx[k] = c;
                k += 1;
            }
        }
        let sa: Vec<DVec2> = idx.iter().map(|&i| a[i]).collect();
        let sb: Vec<DVec2> = idx.iter().map(|&i| b[i]).collect();
        let Some(e) = eight_point_rank2(&sa, &sb) else {
            continue;
        };
        let inl: Vec<bool> = (0..n).map(|i| sampson2(&e, a[i], b[i]) <= t2).collect();
        let count = inl.iter().filter(|&&x| x).count();
        if count > best_count {
            best_count = count;
            best = inl;
        }
    }
    // Refit on the inliers, then re-classify.
    let (ia, ib): (Vec<DVec2>, Vec<DVec2>) =
        (0..n).filter(|&i| best[i]).map(|i| (a[i], b[i])).unzip();
    if ia.len() >= 8 {
        if let Some(e) = eight_point_rank2(&ia, &ib) {
            return (0..n).map(|i| sampson2(&e, a[i], b[i]) <= t2).collect();
        }
    }
    best
}

/// Per frame, the indices of its observations that fail the two-view check
/// with the previous or the next frame.
pub fn two_view_rejections(
    tracks: &VisibleTracks,
    camera: &Camera,
    options: &TwoViewOptions,
) -> Vec<Vec<usize>> {
    let t = tracks.frames.len();
    let mut rejected = vec![Vec::new(); t];
    let focal = 0.5 * (camera.fx + camera.fy);
    let normalised = |x: f32, y: f32| camera.normalise(DVec2::new(x as f64 - 0.5, y as f64 - 0.5));
    for f in 0..t.saturating_sub(1) {
        let next: std::collections::HashMap<u32, usize> = tracks.frames[f + 1]
            .iter()
            .enumerate()
            .map(|(k, o)| (o.track, k))
            .collect();
        let mut pairs = Vec::new();
        for (k, o) in tracks.frames[f].iter().enumerate() {
            if let Some(&m) = next.get(&o.track) {
                let q = &tracks.frames[f + 1][m];
                if let (Some(a), Some(b)) = (normalised(o.x, o.y), normalised(q.x, q.y)) {
                    pairs.push((k, m, a, b));
                }
            }
        }
        if pairs.len() < options.min_shared {
            continue;
        }
        let a: Vec<DVec2> = pairs.iter().map(|p| p.2).collect();
        let b: Vec<DVec2> = pairs.iter().map(|p| p.3).collect();
        let inl = two_view_inliers(
            &a,
            &b,
            options.threshold_px / focal,
            options.iterations,
            splitmix64(options.seed, f as u64),
        );
        for (p, ok) in pairs.iter().zip(inl) {
            if !ok {
                rejected[f].push(p.0);
                rejected[f + 1].push(p.1);
            }
        }
    }
    for r in &mut rejected {
        r.sort_unstable();
        r.dedup();
    }
    rejected
}
