//! The poses stage: the visible tracks lifted to 3D with each frame's depth
//! and cleaned ([`crate::lift`]), SIM-Sync over every frame with GNC
//! rejecting what cleaning left, then (optionally) bundle adjustment of its
//! poses on the tracks' reprojection error; then, with those poses, loop
//! linking ([`crate::sfm::link`]: each track looked for in the frames far
//! from its own that face it) and the solve again with the new
//! observations. Seconds of CPU: recomputed on every run, never cached.

use glam::DVec3;
use image::RgbImage;

use super::depth::{DepthChoice, DepthStageOutput};
use super::{err, PipelineError};
use crate::geometry::{Camera, Trajectory};
use crate::lift::{lift_each, LiftOptions, LiftStats};
use crate::pose::refine::{bundle_adjust, RefineOptions, RefineReport};
use crate::pose::simsync::{
    synchronize, DisconnectedPolicy, FrameObservations, GncOptions, GraphConfig, Reconstruction,
    SimSyncConfig,
};
use crate::sfm::link::{LinkOptions, LinkPlan, LinkReport, LinkScene};
use crate::track::klt::anchor::Grey;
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
    /// Loop linking by guided matching after the first solve (`None`: where
    /// bundle adjustment runs, which measures the links in pixels; without
    /// it they reach SIM-Sync through [`PoseOptions::far_partners`]).
    /// Measured on the synthetic loop (60 frames of 320×240): ATE 0.0158 %
    /// -> 0.0091 % of the path triangulated, 0.0176 % -> 0.0083 % with
    /// corrupted depth maps; with exact sensor depth and no bundle
    /// adjustment 0.0180 % -> 0.0199 % (RPE-rot@10 0.043° -> 0.051°): the
    /// drift there is below what the links' own noise adds.
    pub link: Option<bool>,
    /// Guided matching's settings.
    pub link_options: LinkOptions,
    /// With linking, each frame's view-graph partners beyond its
    /// [`PoseOptions::neighbours`] in time ([`GraphConfig::far_partners`]).
    pub far_partners: usize,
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
            link: None,
            link_options: LinkOptions::default(),
            far_partners: 4,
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
    /// The tracks the poses were solved from: the stage's input, with the
    /// observations loop linking added.
    pub visible: VisibleTracks,
    /// What loop linking did, when it ran.
    pub links: Option<LinkReport>,
}

/// Lifts `visible` with `depth` through `camera`, solves SIM-Sync and,
/// where asked, bundle-adjusts; then links loops on the frames (`frame(i)`:
/// input frame `i`, read only where guided matching looks) and solves
/// again with the links. `timestamps` stamp the trajectory.
#[allow(clippy::too_many_arguments)]
pub fn pose_stage(
    visible: &VisibleTracks,
    depth: &DepthStageOutput,
    source: &DepthChoice,
    camera: &Camera,
    timestamps: &[f64],
    frame: &dyn Fn(usize) -> Result<RgbImage, PipelineError>,
    options: &PoseOptions,
    log: &mut dyn FnMut(&str),
) -> Result<PosesOutput, PipelineError> {
    let sensor = source.source().is_sensor();
    let first = solve(visible, depth, sensor, camera, timestamps, options, 0, log)?;
    if !options.link.unwrap_or(first.refine.is_some()) {
        return Ok(first);
    }
    let (links, report) = link_loops(&first, depth, camera, frame, &options.link_options)?;
    log(&format!(
        "loop links: {} of {} candidates in frames far from their tracks' own ({} hidden, {} \
         failed the alignment, {} the frame's pose), {} tracks, {} frame pairs, median {:.2} px \
         from the prediction",
        report.linked,
        report.candidates,
        report.occluded,
        report.rejected,
        report.unverified,
        report.tracks,
        report.frame_pairs,
        report.median_offset_px
    ));
    if report.linked == 0 {
        return Ok(PosesOutput {
            links: Some(report),
            ..first
        });
    }
    let mut linked = first.visible.clone();
    for (f, new) in links.into_iter().enumerate() {
        // Appended, so the indices a triangulation's depth is keyed by stay.
        linked.frames[f].extend(new);
    }
    let mut out = if depth.is_dense() {
        // The links' depth is measured like any observation's: SIM-Sync
        // sees the loop.
        solve(
            &linked,
            depth,
            sensor,
            camera,
            timestamps,
            options,
            options.far_partners,
            log,
        )?
    } else {
        // A triangulation has depth only where it triangulated; a link's
        // would be the first solve's own prediction, which tells SIM-Sync
        // nothing. Bundle adjustment measures the links in pixels.
        refine_with_links(first, linked, camera, log)?
    };
    out.links = Some(report);
    Ok(out)
}

/// Lifting, SIM-Sync and (where asked) bundle adjustment of `visible`,
/// with `far_partners` in SIM-Sync's view graph.
#[allow(clippy::too_many_arguments)]
fn solve(
    visible: &VisibleTracks,
    depth: &DepthStageOutput,
    sensor: bool,
    camera: &Camera,
    timestamps: &[f64],
    options: &PoseOptions,
    far_partners: usize,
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
    let noise_bound = options.noise_bound.unwrap_or_else(|| {
        if sensor {
            0.01
        } else {
            0.03 * median_depth(&observations)
        }
    });
    let mut config = simsync_config(options, noise_bound, None, options.neighbours);
    config.graph.far_partners = far_partners;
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
    let fused: Vec<DVec3> = rec.points.iter().map(|p| p.position).collect();
    let mut out = PosesOutput {
        observations,
        lift: stats,
        max_depth: lift_options.max_depth,
        noise_bound,
        estimate: simsync.clone(),
        simsync,
        fused,
        rec,
        refine: None,
        visible: visible.clone(),
        links: None,
    };
    if options.refine.unwrap_or(!sensor) {
        let observations = std::mem::take(&mut out.observations);
        refine(&mut out, &observations, camera, log);
        out.observations = observations;
    }
    Ok(out)
}

/// Bundle adjustment of `out`'s poses and points on `observations`, from
/// where they are.
fn refine(
    out: &mut PosesOutput,
    observations: &[FrameObservations],
    camera: &Camera,
    log: &mut dyn FnMut(&str),
) {
    let points = solved_points(out);
    let (poses, xs, r) = bundle_adjust(
        observations,
        &out.rec.frames,
        &out.estimate.poses,
        &points,
        &RefineOptions {
            focal_px: camera.fx,
            ..RefineOptions::default()
        },
    );
    out.estimate.poses = poses;
    out.fused = xs;
    out.refine = Some(r);
    log(&format!(
        "bundle adjustment: reprojection RMS {:.3} px over {} observations -> {:.3} px over the {} \
         inliers, {} iterations",
        r.rms_px.0, r.observations.0, r.rms_px.1, r.observations.1, r.iterations
    ));
}

/// Each solved track's point, `(track, point)`: SIM-Sync's fused points,
/// or bundle adjustment's where it ran.
fn solved_points(out: &PosesOutput) -> Vec<(u32, DVec3)> {
    out.rec
        .points
        .iter()
        .zip(&out.fused)
        .map(|(p, &x)| (p.track, x))
        .collect()
}

/// Guided matching on the first solve: the links per frame and the report.
fn link_loops(
    first: &PosesOutput,
    depth: &DepthStageOutput,
    camera: &Camera,
    frame: &dyn Fn(usize) -> Result<RgbImage, PipelineError>,
    options: &LinkOptions,
) -> Result<(Vec<Vec<crate::track::Observation>>, LinkReport), PipelineError> {
    let posed: Vec<(usize, crate::geometry::Pose)> = first
        .rec
        .frames
        .iter()
        .copied()
        .zip(first.estimate.poses.iter().copied())
        .collect();
    let points = solved_points(first);
    let scene = LinkScene {
        visible: &first.visible,
        poses: &posed,
        points: &points,
        camera,
    };
    let plan = LinkPlan::new(
        &scene,
        |f| {
            if !depth.is_dense() {
                return Ok(None);
            }
            let map = depth.map(f)?;
            Ok(map_scale(&scene, f, &map).map(|s| (map, s)))
        },
        options,
    )?;
    let mut frames: Vec<Option<Grey>> = (0..first.visible.frames.len()).map(|_| None).collect();
    for f in plan.frames() {
        frames[f] = Some(Grey::of(&frame(f)?));
    }
    Ok(plan.align(&frames, camera, options))
}

/// The factor from frame `f`'s depth map to the solve's units: the median
/// ratio of its solved points' depths to the map's at their observations
/// (a relative map's scale is the frame's own, and even a sensor's world
/// is scaled by the solve's gauge). `None` with fewer than 10 to go by.
fn map_scale(scene: &LinkScene, f: usize, map: &crate::geometry::DepthMap) -> Option<f64> {
    let pose = scene.poses.iter().find(|p| p.0 == f)?.1;
    let point: std::collections::HashMap<u32, DVec3> = scene.points.iter().copied().collect();
    let mut ratios: Vec<f64> = scene.visible.frames[f]
        .iter()
        .filter_map(|o| {
            let x = point.get(&o.track)?;
            let z = (pose.rotation.transpose() * (*x - pose.translation)).z;
            let pixel = glam::DVec2::new(o.x as f64 - 0.5, o.y as f64 - 0.5);
            let m = crate::geometry::camera::sample_depth(&map.data, map.width, map.height, pixel)?;
            (m > 0.0 && z > 0.0).then_some(z / m)
        })
        .collect();
    if ratios.len() < 10 {
        return None;
    }
    let k = ratios.len() / 2;
    Some(*ratios.select_nth_unstable_by(k, f64::total_cmp).1)
}

/// The triangulated case: the first solve's observations with the links
/// lifted at their predicted depth (bundle adjustment reads only their
/// directions), bundle-adjusted from the first solve's poses and points.
fn refine_with_links(
    mut first: PosesOutput,
    linked: VisibleTracks,
    camera: &Camera,
    log: &mut dyn FnMut(&str),
) -> Result<PosesOutput, PipelineError> {
    let mut observations = first.observations.clone();
    let point: std::collections::HashMap<u32, DVec3> = solved_points(&first).into_iter().collect();
    for (k, &f) in first.rec.frames.iter().enumerate() {
        let pose = first.estimate.poses[k];
        let known = first.visible.frames[f].len();
        for o in &linked.frames[f][known..] {
            let Some(x) = point.get(&o.track) else {
                continue;
            };
            let z = (pose.rotation.transpose() * (*x - pose.translation)).z;
            let pixel = glam::DVec2::new(o.x as f64 - 0.5, o.y as f64 - 0.5);
            if let Some(p) = camera.lift(pixel, z) {
                observations[f].points.push(p);
                observations[f].tracks.push(o.track);
                if let Some(w) = &mut observations[f].weights {
                    w.push(1.0);
                }
            }
        }
    }
    if first.refine.is_none() {
        return Ok(first);
    }
    refine(&mut first, &observations, camera, log);
    first.visible = linked;
    Ok(first)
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
            far_partners: 0,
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
