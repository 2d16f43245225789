//! Tracks from descriptor matches, for frames a tracker cannot follow
//! (photos taken around a scene, a video sampled with gaps): SIFT
//! descriptors ([`crate::track::sift`]) matched between frame pairs by
//! Lowe's ratio test and a cross check, each pair verified by a
//! fundamental matrix (eight-point RANSAC: the focal length may be a
//! guess), and the verified matches joined into tracks, as COLMAP's
//! feature matching and its correspondence graph do. A track that would
//! see one frame twice is dropped (two features of one frame matched to
//! the same point: one of the matches is wrong).

use glam::{DMat3, DVec2};
use rayon::prelude::*;

use super::ransac::{ransac_trials, sample, Ransac};
use super::two_view::{eight_point_rank2, sampson2};
use crate::geometry::Camera;
use crate::track::points::{Observation, VisibleTracks};
use crate::track::sift::{Descriptor, Keypoint};

/// Matching's settings (COLMAP's defaults where it has them).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MatchOptions {
    /// Lowe's ratio: the nearest descriptor closer than this times the
    /// second nearest (in distance).
    pub ratio: f32,
    /// Largest Sampson distance of an inlier to the pair's epipolar
    /// geometry, pixels.
    pub max_error_px: f64,
    /// A pair with fewer verified matches is not a pair.
    pub min_inliers: usize,
    /// Pairs matched: frames at most this far apart in order (`None`: all).
    pub window: Option<usize>,
}

impl Default for MatchOptions {
    fn default() -> Self {
        Self {
            ratio: 0.8,
            max_error_px: 4.0,
            min_inliers: 15,
            window: None,
        }
    }
}

/// One frame's features.
#[derive(Clone)]
pub struct Features {
    /// Keypoints, input pixels (centres at integers).
    pub keypoints: Vec<Keypoint>,
    /// Their descriptors.
    pub descriptors: Vec<Descriptor>,
}

/// What matching did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MatchReport {
    /// Frame pairs matched.
    pub pairs: usize,
    /// Of those, verified (at least `min_inliers` epipolar inliers).
    pub verified: usize,
    /// Verified matches over all pairs.
    pub matches: usize,
    /// Tracks made (seen in two frames or more).
    pub tracks: usize,
    /// Tracks dropped for seeing a frame twice.
    pub conflicting: usize,
    /// Frames in no verified pair.
    pub unmatched: Vec<usize>,
}

/// The mutual nearest neighbours of `a` in `b` that pass the ratio test:
/// `(index in a, index in b)`.
pub fn match_descriptors(a: &[Descriptor], b: &[Descriptor], ratio: f32) -> Vec<(u32, u32)> {
    if a.is_empty() || b.len() < 2 {
        return Vec::new();
    }
    // Unit descriptors: squared distance 2 − 2·dot, so the nearest is the
    // largest dot.
    let mut best_a = vec![(f32::MIN, f32::MIN, 0u32); a.len()];
    let mut best_b = vec![(f32::MIN, 0u32); b.len()];
    for (i, da) in a.iter().enumerate() {
        let (mut d1, mut d2, mut j1) = (f32::MIN, f32::MIN, 0u32);
        for (j, db) in b.iter().enumerate() {
            let d = dot(da, db);
            if d > d1 {
                (d2, d1, j1) = (d1, d, j as u32);
            } else if d > d2 {
                d2 = d;
            }
            if d > best_b[j].0 {
                best_b[j] = (d, i as u32);
            }
        }
        best_a[i] = (d1, d2, j1);
    }
    let dist = |d: f32| (2.0 - 2.0 * d).max(0.0).sqrt();
    best_a
        .iter()
        .enumerate()
        .filter(|(i, &(d1, d2, j))| {
            best_b[j as usize].1 == *i as u32 && dist(d1) < ratio * dist(d2)
        })
        .map(|(i, &(_, _, j))| (i as u32, j))
        .collect()
}

/// A dot product in eight lanes (so it vectorises).
fn dot(a: &Descriptor, b: &Descriptor) -> f32 {
    let mut acc = [0f32; 8];
    for (x, y) in a.chunks_exact(8).zip(b.chunks_exact(8)) {
        for k in 0..8 {
            acc[k] += x[k] * y[k];
        }
    }
    acc.iter().sum()
}

/// The matches of a pair consistent with one fundamental matrix
/// (eight-point RANSAC on the Sampson distance, in the camera's normalised
/// coordinates, which need not be the true ones), or none when fewer than
/// `min_inliers` are.
pub fn verify(
    a: &[Keypoint],
    b: &[Keypoint],
    matches: &[(u32, u32)],
    camera: &Camera,
    options: &MatchOptions,
) -> Vec<(u32, u32)> {
    let norm = |k: &Keypoint| {
        DVec2::new(
            (k.x as f64 - camera.cx) / camera.fx,
            (k.y as f64 - camera.cy) / camera.fy,
        )
    };
    let pa: Vec<DVec2> = matches.iter().map(|m| norm(&a[m.0 as usize])).collect();
    let pb: Vec<DVec2> = matches.iter().map(|m| norm(&b[m.1 as usize])).collect();
    let n = matches.len();
    if n < options.min_inliers.max(8) {
        return Vec::new();
    }
    let r = Ransac {
        threshold: options.max_error_px / camera.fx,
        max_iterations: 2000,
        confidence: 0.999,
        seed: 0x5eed,
    };
    let t2 = r.threshold * r.threshold;
    let classify =
        |f: &DMat3| -> Vec<bool> { (0..n).map(|i| sampson2(f, pa[i], pb[i]) <= t2).collect() };
    let (mut best, mut count) = (vec![false; n], 0usize);
    let (mut draw, mut trials, mut done) = (0u64, r.max_iterations, 0);
    while done < trials {
        done += 1;
        let idx = sample::<8>(n, r.seed, &mut draw);
        let Some(f) = eight_point_rank2(&idx.map(|i| pa[i]), &idx.map(|i| pb[i])) else {
            continue;
        };
        let inliers = classify(&f);
        let c = inliers.iter().filter(|&&x| x).count();
        if c > count {
            (best, count) = (inliers, c);
            trials = ransac_trials(c as f64 / n as f64, 8, r.confidence, 100, r.max_iterations);
        }
    }
    // Refitted on the inliers, kept when it explains at least as many.
    let (ia, ib): (Vec<DVec2>, Vec<DVec2>) =
        (0..n).filter(|&i| best[i]).map(|i| (pa[i], pb[i])).unzip();
    if let Some(f) = eight_point_rank2(&ia, &ib) {
        let inliers = classify(&f);
        let c = inliers.iter().filter(|&&x| x).count();
        if c >= count {
            (best, count) = (inliers, c);
        }
    }
    if count < options.min_inliers {
        return Vec::new();
    }
    matches
        .iter()
        .zip(&best)
        .filter(|(_, &k)| k)
        .map(|(m, _)| *m)
        .collect()
}

/// The frame pairs `options.window` allows among `frames`, `(i, j)` with `i < j`.
pub fn pairs(frames: usize, options: &MatchOptions) -> Vec<(usize, usize)> {
    let w = options.window.unwrap_or(frames);
    (0..frames)
        .flat_map(|i| (i + 1..frames.min(i + w + 1)).map(move |j| (i, j)))
        .collect()
}

/// A frame pair and its verified matches (none when it failed).
type VerifiedPair = (usize, usize, Vec<(u32, u32)>);

/// Matches and verifies every pair of [`pairs`] (on every core), then joins
/// the verified matches into tracks: each frame's observations (raster
/// pixels, as trackers give them) and what was done.
pub fn match_frames(
    features: &[Features],
    camera: &Camera,
    options: &MatchOptions,
) -> (VisibleTracks, MatchReport) {
    match_pairs(features, &pairs(features.len(), options), camera, options)
}

/// [`match_frames`] on the given pairs `(i, j)` of `features`' indices.
pub fn match_pairs(
    features: &[Features],
    pairs: &[(usize, usize)],
    camera: &Camera,
    options: &MatchOptions,
) -> (VisibleTracks, MatchReport) {
    let one = |&(i, j): &(usize, usize)| {
        let (a, b) = (&features[i], &features[j]);
        let m = match_descriptors(&a.descriptors, &b.descriptors, options.ratio);
        (
            i,
            j,
            verify(&a.keypoints, &b.keypoints, &m, camera, options),
        )
    };
    let verified: Vec<VerifiedPair> = pairs.par_iter().map(one).collect();
    let mut report = MatchReport {
        pairs: pairs.len(),
        ..MatchReport::default()
    };
    // Union-find over every (frame, keypoint).
    let offset: Vec<usize> = features
        .iter()
        .scan(0, |acc, f| {
            let o = *acc;
            *acc += f.keypoints.len();
            Some(o)
        })
        .collect();
    let total = features.iter().map(|f| f.keypoints.len()).sum();
    let mut parent: Vec<usize> = (0..total).collect();
    fn root(parent: &mut [usize], mut x: usize) -> usize {
        while parent[x] != x {
            parent[x] = parent[parent[x]];
            x = parent[x];
        }
        x
    }
    let mut matched = vec![false; features.len()];
    for (i, j, m) in &verified {
        if m.is_empty() {
            continue;
        }
        report.verified += 1;
        report.matches += m.len();
        matched[*i] = true;
        matched[*j] = true;
        for &(a, b) in m {
            let (ra, rb) = (
                root(&mut parent, offset[*i] + a as usize),
                root(&mut parent, offset[*j] + b as usize),
            );
            if ra != rb {
                parent[ra.max(rb)] = ra.min(rb);
            }
        }
    }
    report.unmatched = (0..features.len()).filter(|&f| !matched[f]).collect();
    // Each component's members, frames ascending; those with two or more
    // are the tracks, in order of their first node.
    let mut members: std::collections::BTreeMap<usize, Vec<(usize, usize)>> = Default::default();
    for (f, feat) in features.iter().enumerate() {
        for k in 0..feat.keypoints.len() {
            let r = root(&mut parent, offset[f] + k);
            members.entry(r).or_default().push((f, k));
        }
    }
    let mut frames: Vec<Vec<Observation>> = vec![Vec::new(); features.len()];
    let mut id = 0u32;
    for m in members.values() {
        if m.len() < 2 {
            continue;
        }
        if m.windows(2).any(|w| w[0].0 == w[1].0) {
            report.conflicting += 1;
            continue;
        }
        for &(f, k) in m {
            let kp = &features[f].keypoints[k];
            frames[f].push(Observation {
                track: id,
                x: kp.x + 0.5,
                y: kp.y + 0.5,
            });
        }
        id += 1;
    }
    report.tracks = id as usize;
    (
        VisibleTracks {
            frames,
            tracks: id as usize,
        },
        report,
    )
}
