//! The poses stage: the visible tracks lifted to 3D with each frame's depth
//! and cleaned ([`crate::lift`]), SIM-Sync over every frame with GNC
//! rejecting what cleaning left, then (optionally) bundle adjustment of its
//! poses on the tracks' reprojection error. Seconds of CPU: recomputed on
//! every run, never cached.

use glam::DVec3;

use super::depth::{DepthChoice, DepthStageOutput};
use super::{err, PipelineError};
use crate::geometry::{Camera, Trajectory};
use crate::lift::{lift_each, LiftOptions, LiftStats};
use crate::pose::refine::{bundle_adjust, RefineOptions, RefineReport};
use crate::pose::simsync::{
    synchronize, DisconnectedPolicy, FrameObservations, GncOptions, GraphConfig, Reconstruction,
    SimSyncConfig,
};
use crate::track::points::VisibleTracks;

/// How the poses are solved.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseOptions {
    /// Lifting and cleaning; its maximum depth is the depth source's default
    /// unless [`PoseOptions::max_depth`] is set.
    pub lift: LiftOptions,
    /// Lifting's maximum depth, overriding the depth source's default.
    pub max_depth: Option<f64>,
    /// Bundle adjustment of SIM-Sync's poses on the tracks' reprojection
    /// error (`None`: on unless the depth is a sensor's).
    pub refine: Option<bool>,
    /// SIM-Sync's view graph: partners per frame (`None`: every pair that
    /// shares enough tracks).
    pub neighbours: Option<usize>,
    /// Two frames are joined in the view graph when they share at least
    /// this many lifted tracks.
    pub min_shared_tracks: usize,
    /// Weight each correspondence by the inverse of its variance under
    /// track noise (which grows with depth): took orbit's 10-frame rotation
    /// error from 0.053° to 0.035° (BENCHMARKS.md).
    pub depth_weighted: bool,
    /// GNC's noise bound: the largest residual of an inlier, in the depth's
    /// units, fixed. `None`: estimated from the run's own residuals
    /// ([`GncOptions::estimate_noise`]), at most 1 cm for sensor depth and 3 %
    /// of the median lifted depth for a model's or a folder's.
    pub noise_bound: Option<f64>,
}

impl Default for PoseOptions {
    fn default() -> Self {
        Self {
            lift: LiftOptions::default(),
            max_depth: None,
            refine: None,
            neighbours: Some(16),
            min_shared_tracks: 12,
            depth_weighted: true,
            noise_bound: None,
        }
    }
}

/// What the poses stage hands on.
pub struct PosesOutput {
    /// The lifted observations per frame (the chain baseline reuses them).
    pub observations: Vec<FrameObservations>,
    /// Lifting's filter counts.
    pub lift: LiftStats,
    /// Lifting's maximum depth used.
    pub max_depth: f64,
    /// GNC's bound at most (estimated runs may tighten it).
    pub noise_bound: f64,
    /// SIM-Sync's largest component.
    pub rec: Reconstruction,
    /// The final camera-to-world poses of `rec.frames` (refined when
    /// bundle adjustment ran), stamped with the input's timestamps.
    pub estimate: Trajectory,
    /// SIM-Sync's own poses, before bundle adjustment.
    pub simsync: Trajectory,
    /// The fused points (refined when bundle adjustment ran), one per `rec.points`.
    pub fused: Vec<DVec3>,
    /// Bundle adjustment's report, when it ran.
    pub refine: Option<RefineReport>,
}

/// Lifts `visible` with `depth` through `camera`, solves SIM-Sync and,
/// where asked, bundle-adjusts; `timestamps` stamp the trajectory.
pub fn pose_stage(
    visible: &VisibleTracks,
    depth: &DepthStageOutput,
    source: &DepthChoice,
    camera: &Camera,
    timestamps: &[f64],
    options: &PoseOptions,
    log: &mut dyn FnMut(&str),
) -> Result<PosesOutput, PipelineError> {
    let lift_options = LiftOptions {
        max_depth: options.max_depth.unwrap_or(depth.max_depth),
        ..options.lift
    };
    let (observations, stats) =
        lift_each(visible, |f| depth.frame(f).map(Some), camera, &lift_options)?;
    log(&format!(
        "lifting: {} observations, {} without depth, {} deeper than {:.1}, {} on discontinuities, \
         {} failed the two-view check, {} kept",
        stats.observations,
        stats.no_depth,
        stats.too_far,
        lift_options.max_depth,
        stats.discontinuity,
        stats.two_view,
        stats.kept
    ));
    if stats.kept == 0 {
        return Err(err("lifting")(format!(
            "none of the {} observations was kept ({} without depth, {} too far, {} on \
             discontinuities, {} failed the two-view check): check the depth maps (holes or \
             zeros everywhere?) and --max-depth",
            stats.observations, stats.no_depth, stats.too_far, stats.discontinuity, stats.two_view
        )));
    }
    let sensor = source.source().is_sensor();
    let noise_bound = options.noise_bound.unwrap_or_else(|| {
        if sensor {
            0.01
        } else {
            0.03 * median_depth(&observations)
        }
    });
    let config = simsync_config(options, noise_bound, None, options.neighbours);
    let rec = synchronize(&observations, &config)
        .ok()
        .and_then(largest)
        .filter(|r| r.frames.len() >= 2)
        .ok_or_else(|| {
            err("poses")(format!(
                "no two frames share {} lifted tracks: more --points, less motion per frame, or \
                 check the depth (lifting kept {} of {} observations)",
                options.min_shared_tracks, stats.kept, stats.observations
            ))
        })?;
    let simsync = trajectory(&rec, timestamps);
    let mut estimate = simsync.clone();
    let mut fused: Vec<DVec3> = rec.points.iter().map(|p| p.position).collect();
    let mut refined = None;
    if options.refine.unwrap_or(!sensor) {
        let points: Vec<(u32, DVec3)> = rec.points.iter().map(|p| (p.track, p.position)).collect();
        let (poses, xs, r) = bundle_adjust(
            &observations,
            &rec.frames,
            &estimate.poses,
            &points,
            &RefineOptions {
                focal_px: camera.fx,
                ..RefineOptions::default()
            },
        );
        estimate.poses = poses;
        fused = xs;
        refined = Some(r);
        log(&format!(
            "bundle adjustment: reprojection RMS {:.3} px over {} observations -> {:.3} px over the {} \
             inliers, {} iterations",
            r.rms_px.0, r.observations.0, r.rms_px.1, r.observations.1, r.iterations
        ));
    }
    Ok(PosesOutput {
        observations,
        lift: stats,
        max_depth: lift_options.max_depth,
        noise_bound,
        rec,
        estimate,
        simsync,
        fused,
        refine: refined,
    })
}

/// The baseline the global solve should beat: only consecutive frames
/// joined, each edge aligned on its own (on a tree SIM-Sync's solution is
/// the pairwise alignments), chained.
pub fn chain_baseline(
    poses: &PosesOutput,
    options: &PoseOptions,
    timestamps: &[f64],
) -> Option<Trajectory> {
    let config = simsync_config(options, poses.noise_bound, Some(1), None);
    synchronize(&poses.observations, &config)
        .ok()
        .and_then(largest)
        .map(|r| trajectory(&r, timestamps))
}

fn simsync_config(
    options: &PoseOptions,
    noise_bound: f64,
    window: Option<usize>,
    neighbours: Option<usize>,
) -> SimSyncConfig {
    SimSyncConfig {
        graph: GraphConfig {
            min_shared_tracks: options.min_shared_tracks,
            temporal_window: window,
            max_neighbours: neighbours,
            depth_weighted: options.depth_weighted,
        },
        gnc: Some(GncOptions {
            estimate_noise: options.noise_bound.is_none(),
            ..GncOptions::new(noise_bound)
        }),
        // Frames that share too few tracks with the rest are left unposed
        // (and named) rather than failing the run.
        disconnected: DisconnectedPolicy::PerComponent,
        ..SimSyncConfig::default()
    }
}

fn largest(recs: Vec<Reconstruction>) -> Option<Reconstruction> {
    recs.into_iter().max_by_key(|r| r.frames.len())
}

fn trajectory(r: &Reconstruction, timestamps: &[f64]) -> Trajectory {
    let mut tr = Trajectory::default();
    for (k, &f) in r.frames.iter().enumerate() {
        tr.timestamps.push(timestamps[f]);
        tr.poses.push(r.poses[k].pose());
    }
    tr
}

/// The median depth of the lifted points: the scale a relative or learned
/// depth's noise bound is set against.
fn median_depth(frames: &[FrameObservations]) -> f64 {
    let mut z: Vec<f64> = frames
        .iter()
        .flat_map(|f| f.points.iter().map(|p| p.z))
        .collect();
    if z.is_empty() {
        return 1.0;
    }
    let k = z.len() / 2;
    *z.select_nth_unstable_by(k, f64::total_cmp).1
}
