//! Outputs: per-frame Sim(3) poses and the fused point cloud.

use std::collections::{HashMap, HashSet};

use glam::DVec3;

use crate::geometry::Sim3;

use super::graph::{FrameObservations, ViewGraph};

/// One track of the fused point cloud.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FusedPoint {
    /// Track id.
    pub track: u32,
    /// Weighted mean of the track's observations mapped to the world frame.
    pub position: DVec3,
    /// Root mean square distance of those mapped observations to `position`.
    pub residual: f64,
    /// Number of observations fused (observations GNC rejected as outliers are left out).
    pub observations: usize,
}

/// Observations `(local frame, track)` that take part in correspondences but in no inlier one
/// (all their correspondence weights are zero): the outliers GNC rejected.
pub(crate) fn rejected_observations(
    graph: &ViewGraph,
    weights: &[Vec<f64>],
) -> HashSet<(usize, u32)> {
    let mut inlier: HashMap<(usize, u32), bool> = HashMap::new();
    for (e, we) in graph.edges.iter().zip(weights) {
        for (c, &w) in e.correspondences.iter().zip(we) {
            for key in [(e.i, c.track), (e.j, c.track)] {
                *inlier.entry(key).or_insert(false) |= w > 0.0;
            }
        }
    }
    inlier
        .into_iter()
        .filter(|&(_, ok)| !ok)
        .map(|(key, _)| key)
        .collect()
}

/// Maps every observation of the graph's frames (except `rejected` ones) to the world with
/// `poses` and averages per track (weighted by the observation weights; unweighted if a track's
/// weights sum to zero).
pub(crate) fn fuse(
    frames: &[FrameObservations],
    graph: &ViewGraph,
    poses: &[Sim3],
    rejected: &HashSet<(usize, u32)>,
) -> Vec<FusedPoint> {
    let mut all: Vec<(u32, DVec3, f64)> = Vec::new();
    for (local, &f) in graph.frames.iter().enumerate() {
        let o = &frames[f];
        for (k, (&p, &track)) in o.points.iter().zip(&o.tracks).enumerate() {
            if rejected.contains(&(local, track)) {
                continue;
            }
            let w = o.weights.as_ref().map_or(1.0, |w| w[k]);
            all.push((track, poses[local].apply(p), w));
        }
    }
    all.sort_unstable_by_key(|e| e.0);
    let mut out = Vec::new();
    for group in all.chunk_by(|a, b| a.0 == b.0) {
        let wsum: f64 = group.iter().map(|e| e.2).sum();
        let weight = |e: &(u32, DVec3, f64)| {
            if wsum > 0.0 {
                e.2 / wsum
            } else {
                1.0 / group.len() as f64
            }
        };
        let position = group.iter().map(|e| e.1 * weight(e)).sum::<DVec3>();
        let mse = group
            .iter()
            .map(|e| (e.1 - position).length_squared())
            .sum::<f64>()
            / group.len() as f64;
        out.push(FusedPoint {
            track: group[0].0,
            position,
            residual: mse.sqrt(),
            observations: group.len(),
        });
    }
    out
}
