//! Loop linking by guided matching: tracks are followed frame to frame, so
//! two frames far apart in time that see the same surface — the start and
//! the end of a loop, a path that comes back — share no track, and the
//! drift between them stays in the poses. With the poses and points solved
//! once, each track's point is projected into the posed frames far from
//! its own that face it, its window is aligned there from the predicted
//! position (the alignment of [`crate::track::klt::anchor`], seeded by the
//! geometry instead of by LK), checked both ways, and the new observations
//! are handed back to the pose solve, which then sees the loop.
//!
//! Why a prediction and not descriptor matching: the poses are already
//! good to a few pixels, so the search is local, the window's affine
//! distortion between the two views is known to first order from the
//! geometry, and the aligned position is sub-pixel, as LK's own are.
//! What it cannot do is join frames the first solve placed wrongly by
//! more than the alignment's reach (a few pixels at the working size).
//!
//! The checks, each for a reason: the frame must face the point (the
//! viewing rays of the reference and the target within
//! [`LinkOptions::max_angle_deg`], their distances within
//! [`LinkOptions::max_scale`]: an affine window matches only then); a
//! dense depth map, where there is one, must agree with the predicted
//! depth (otherwise something stands in front); the alignment must
//! converge with a high correlation near the prediction; aligning back
//! from the target to the reference must return to the reference's
//! observation (the forward-backward check LK's tracks pass too); and the
//! links of each target frame must agree on one pose of it (P3P RANSAC on
//! their world points: the geometric verification of loop closure).

use glam::{DVec2, DVec3};
use rayon::prelude::*;

use super::pnp::ransac_pnp;
use super::ransac::Ransac;
use crate::geometry::camera::sample_depth;
use crate::geometry::{Camera, DepthMap, Pose};
use crate::track::klt::anchor::{align_window, AnchorOptions, Grey};
use crate::track::points::{Observation, TrackId, VisibleTracks};

/// Guided matching's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkOptions {
    /// A track is looked for only in frames at least this many frames
    /// before its first observation or after its last: nearer ones are
    /// what the tracker itself followed (and lost for a reason).
    pub min_gap: usize,
    /// Largest angle between the reference's and the target's viewing
    /// rays of the point, degrees.
    pub max_angle_deg: f64,
    /// Largest ratio of the two cameras' distances to the point (either
    /// way): the window's scale change.
    pub max_scale: f64,
    /// Largest distance of the aligned position from the predicted one, pixels.
    pub max_offset_px: f32,
    /// Largest forward-backward error, pixels.
    pub max_fb_px: f32,
    /// Geometric verification: a target frame's links are kept when a pose
    /// (P3P RANSAC and refinement on the links alone) reprojects their
    /// points within this many pixels.
    pub max_reprojection_px: f64,
    /// A target frame needs at least this many aligned links to be verified
    /// (fewer are dropped: a handful of windows cannot vouch for a pose).
    pub min_per_frame: usize,
    /// Largest relative difference of a dense map's depth from the
    /// predicted depth (the point is hidden otherwise).
    pub max_depth_ratio: f64,
    /// The window alignment (window, iterations, correlation threshold).
    pub align: AnchorOptions,
    /// At most this many new observations per track (the targets facing it
    /// most squarely first), so a point seen from a long revisit does not
    /// outweigh the rest.
    pub per_track: usize,
}

impl Default for LinkOptions {
    fn default() -> Self {
        Self {
            min_gap: 10,
            max_angle_deg: 12.0,
            max_scale: 1.2,
            max_offset_px: 6.0,
            max_fb_px: 0.5,
            max_reprojection_px: 1.0,
            min_per_frame: 12,
            max_depth_ratio: 0.05,
            align: AnchorOptions {
                min_ncc: 0.95,
                ..AnchorOptions::default()
            },
            per_track: 8,
        }
    }
}

/// What guided matching did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LinkReport {
    /// (track, frame) candidates that face the point and lie in the image.
    pub candidates: usize,
    /// Of those, hidden by a nearer surface of the depth map.
    pub occluded: usize,
    /// Alignments that failed (no convergence, low correlation, too far
    /// from the prediction, or the backward check).
    pub rejected: usize,
    /// Aligned, but outside the target frame's verified pose (or in a frame
    /// with too few links to verify one).
    pub unverified: usize,
    /// New observations.
    pub linked: usize,
    /// Tracks that gained at least one.
    pub tracks: usize,
    /// Frame pairs (the reference's and the target's) that share a new
    /// observation, counted once per pair.
    pub frame_pairs: usize,
    /// Median distance of the aligned positions from the predicted ones, pixels.
    pub median_offset_px: f32,
}

/// The solved scene guided matching predicts from.
pub struct LinkScene<'a> {
    /// The tracks' visible observations.
    pub visible: &'a VisibleTracks,
    /// Camera-to-world pose of each posed frame: `(frame, pose)`.
    pub poses: &'a [(usize, Pose)],
    /// World point of each solved track: `(track, point)`.
    pub points: &'a [(TrackId, DVec3)],
    /// The camera of every frame (distortion included).
    pub camera: &'a Camera,
}

/// One candidate: track `track` looked for in `target`, from its
/// observation `at` in `reference`.
struct Candidate {
    track: TrackId,
    reference: usize,
    at: [f32; 2],
    target: usize,
    /// The track's world point.
    x: DVec3,
    /// Predicted position in the target and the window's warp to it.
    c: [f32; 2],
    a: [[f32; 2]; 2],
    angle: f64,
}

/// The candidates of guided matching, found from the geometry alone:
/// which frames' images the alignment needs is known before any is read.
pub struct LinkPlan {
    candidates: Vec<Candidate>,
    report: LinkReport,
    frames: usize,
}

impl LinkPlan {
    /// Every (track, posed frame far from the track's own) pair that passes
    /// the geometric checks (see the module notes). `depth(frame)` is a
    /// dense depth map of the frame and the factor from its values to the
    /// units of `scene.poses`, or `None` (then no occlusion check is made).
    pub fn new<E>(
        scene: &LinkScene,
        mut depth: impl FnMut(usize) -> Result<Option<(DepthMap, f64)>, E>,
        options: &LinkOptions,
    ) -> Result<Self, E> {
        let mut report = LinkReport::default();
        let candidates = candidates(scene, &mut depth, options, &mut report)?;
        report.candidates = candidates.len() + report.occluded;
        Ok(Self {
            candidates,
            report,
            frames: scene.visible.frames.len(),
        })
    }

    /// The frames the alignment reads, ascending.
    pub fn frames(&self) -> Vec<usize> {
        let mut f: Vec<usize> = self
            .candidates
            .iter()
            .flat_map(|c| [c.reference, c.target])
            .collect();
        f.sort_unstable();
        f.dedup();
        f
    }

    /// Aligns every candidate on `frames` (index = frame; at least those of
    /// [`LinkPlan::frames`], at the tracks' size) and keeps what passes:
    /// each frame's new observations (none of a track the frame already
    /// has), sorted by track, and what was done.
    pub fn align(
        self,
        frames: &[Option<Grey>],
        camera: &Camera,
        options: &LinkOptions,
    ) -> (Vec<Vec<Observation>>, LinkReport) {
        let LinkPlan {
            candidates,
            mut report,
            frames: n,
        } = self;
        let aligned = align_all(frames, &candidates, options);
        let mut found: Vec<(&Candidate, [f32; 2], f32)> = Vec::new();
        for (c, r) in candidates.iter().zip(aligned) {
            match r {
                Some((x, offset)) => found.push((c, x, offset)),
                None => report.rejected += 1,
            }
        }
        let before = found.len();
        let mut found = verify(found, camera, options);
        report.unverified = before - found.len();
        // The squarest views of each track first, `per_track` of them.
        found.sort_by(|a, b| {
            (a.0.track, a.0.angle)
                .partial_cmp(&(b.0.track, b.0.angle))
                .expect("finite angles")
        });
        let mut out = vec![Vec::new(); n];
        let mut offsets = Vec::new();
        let mut pairs = std::collections::BTreeSet::new();
        let mut last = None;
        let mut taken = 0;
        for (c, x, offset) in found {
            if last != Some(c.track) {
                last = Some(c.track);
                taken = 0;
                report.tracks += 1;
            }
            if taken == options.per_track {
                continue;
            }
            taken += 1;
            // Back to the tracks' raster convention (pixel centres at +0.5).
            out[c.target].push(Observation {
                track: c.track,
                x: x[0] + 0.5,
                y: x[1] + 0.5,
            });
            offsets.push(offset);
            pairs.insert((c.reference.min(c.target), c.reference.max(c.target)));
            report.linked += 1;
        }
        report.frame_pairs = pairs.len();
        if !offsets.is_empty() {
            let k = offsets.len() / 2;
            report.median_offset_px = *offsets.select_nth_unstable_by(k, f32::total_cmp).1;
        }
        for o in &mut out {
            o.sort_by_key(|o: &Observation| o.track);
        }
        (out, report)
    }
}

/// Every (track, posed frame) pair that passes the geometric checks, with
/// its reference observation and predicted warp.
fn candidates<E>(
    scene: &LinkScene,
    depth: &mut impl FnMut(usize) -> Result<Option<(DepthMap, f64)>, E>,
    options: &LinkOptions,
    report: &mut LinkReport,
) -> Result<Vec<Candidate>, E> {
    let camera = scene.camera;
    let n = scene.visible.frames.len();
    let mut pose_of: Vec<Option<Pose>> = vec![None; n];
    for &(f, p) in scene.poses {
        pose_of[f] = Some(p);
    }
    // Each track's observations in posed frames: (frame, position, pixel
    // centres at integers as the camera and the alignment have them).
    let mut seen: Vec<Vec<(usize, [f32; 2])>> = vec![Vec::new(); scene.visible.tracks];
    for (f, obs) in scene.visible.frames.iter().enumerate() {
        if pose_of[f].is_none() {
            continue;
        }
        for o in obs {
            seen[o.track as usize].push((f, [o.x - 0.5, o.y - 0.5]));
        }
    }
    let margin = (options.align.window / 2 + 2) as f64;
    let inside = |p: DVec2| {
        p.x >= margin
            && p.y >= margin
            && p.x <= camera.width as f64 - 1.0 - margin
            && p.y <= camera.height as f64 - 1.0 - margin
    };
    let max_cos = options.max_angle_deg.to_radians().cos();
    let mut out = Vec::new();
    for (target, pose) in pose_of.iter().enumerate() {
        let Some(pose) = pose else { continue };
        let mut map = None;
        for &(track, x) in scene.points {
            let obs = &seen[track as usize];
            let (Some(first), Some(last)) = (obs.first(), obs.last()) else {
                continue;
            };
            if target + options.min_gap > first.0 && target < last.0 + options.min_gap {
                continue;
            }
            let p = pose.rotation.transpose() * (x - pose.translation);
            let Some(c) = camera.project(p).filter(|&c| inside(c)) else {
                continue;
            };
            let ray = x - pose.translation;
            // The observation seen most nearly along the same ray.
            let (reference, at, cos, distance) = obs
                .iter()
                .map(|&(f, at)| {
                    let r = x - pose_of[f].expect("observed frames are posed").translation;
                    (f, at, r.dot(ray) / (r.length() * ray.length()), r.length())
                })
                .max_by(|a, b| a.2.total_cmp(&b.2))
                .expect("a track with a point has observations");
            let scale = ray.length() / distance;
            if cos < max_cos || scale > options.max_scale || scale < 1.0 / options.max_scale {
                continue;
            }
            if map.is_none() {
                map = Some(depth(target)?);
            }
            if let Some(Some((m, factor))) = &map {
                if let Some(z) = sample_depth(&m.data, m.width, m.height, c) {
                    if (z * factor - p.z).abs() > options.max_depth_ratio * p.z {
                        report.occluded += 1;
                        continue;
                    }
                }
            }
            let reference_pose = pose_of[reference].expect("observed frames are posed");
            let Some(a) = window_warp(camera, &reference_pose, pose, at, x) else {
                continue;
            };
            out.push(Candidate {
                track,
                reference,
                at,
                target,
                x,
                c: [c.x as f32, c.y as f32],
                a,
                angle: cos.min(1.0).acos(),
            });
        }
    }
    Ok(out)
}

/// Geometric verification, per target frame: the links a single pose of
/// that frame explains (P3P RANSAC on the links' world points and aligned
/// positions, then refined), the rest dropped. A window that matched the
/// wrong surface — the background beside an occluding edge, a repeated
/// texture — aligns well but does not fit the pose the others agree on.
fn verify<'a>(
    mut found: Vec<(&'a Candidate, [f32; 2], f32)>,
    camera: &Camera,
    options: &LinkOptions,
) -> Vec<(&'a Candidate, [f32; 2], f32)> {
    found.sort_by_key(|f| f.0.target);
    let ransac = Ransac {
        threshold: options.max_reprojection_px / camera.fx,
        max_iterations: 500,
        confidence: 0.999,
        seed: 0x100b,
    };
    let mut kept = Vec::with_capacity(found.len());
    for group in found.chunk_by(|a, b| a.0.target == b.0.target) {
        if group.len() < options.min_per_frame {
            continue;
        }
        let (n, x): (Vec<DVec2>, Vec<DVec3>) = group
            .iter()
            .filter_map(|(c, at, _)| {
                let n = camera.normalise(DVec2::new(at[0] as f64, at[1] as f64))?;
                Some((n, c.x))
            })
            .unzip();
        if n.len() != group.len() {
            continue;
        }
        let Some(fit) = ransac_pnp(&n, &x, &ransac) else {
            continue;
        };
        if fit.count >= options.min_per_frame {
            kept.extend(
                group
                    .iter()
                    .zip(&fit.inliers)
                    .filter(|(_, &i)| i)
                    .map(|(f, _)| *f),
            );
        }
    }
    kept
}

/// The first-order map of window offsets around `at` in the reference onto
/// the target: the window taken as a plane facing the reference camera at
/// the point's depth, moved to the target by the poses (the derivative of
/// the plane-induced homography, by central differences of one pixel).
fn window_warp(
    camera: &Camera,
    reference: &Pose,
    target: &Pose,
    at: [f32; 2],
    x: DVec3,
) -> Option<[[f32; 2]; 2]> {
    let z = (reference.rotation.transpose() * (x - reference.translation)).z;
    let map = |du: f64, dv: f64| -> Option<DVec2> {
        let p = camera.lift(DVec2::new(at[0] as f64 + du, at[1] as f64 + dv), z)?;
        let w = reference.rotation * p + reference.translation;
        camera.project(target.rotation.transpose() * (w - target.translation))
    };
    let dx = (map(1.0, 0.0)? - map(-1.0, 0.0)?) * 0.5;
    let dy = (map(0.0, 1.0)? - map(0.0, -1.0)?) * 0.5;
    Some([[dx.x as f32, dy.x as f32], [dx.y as f32, dy.y as f32]])
}

/// Aligns every candidate (on every core): the aligned position and its
/// distance from the prediction, or `None` where a check failed.
fn align_all(
    frames: &[Option<Grey>],
    candidates: &[Candidate],
    options: &LinkOptions,
) -> Vec<Option<([f32; 2], f32)>> {
    let one = |c: &Candidate| -> Option<([f32; 2], f32)> {
        let reference = frames[c.reference]
            .as_ref()
            .expect("the plan's frames are read");
        let target = frames[c.target]
            .as_ref()
            .expect("the plan's frames are read");
        let (x, a, _) = align_window(reference, c.at, target, c.a, c.c, &options.align)?;
        let offset = (x[0] - c.c[0]).hypot(x[1] - c.c[1]);
        if offset > options.max_offset_px {
            return None;
        }
        // Backwards: the target's window, by the inverse warp, must land
        // on the reference's observation.
        let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
        if det.abs() < 1e-6 {
            return None;
        }
        let inv = [
            [a[1][1] / det, -a[0][1] / det],
            [-a[1][0] / det, a[0][0] / det],
        ];
        let (back, _, _) = align_window(target, x, reference, inv, c.at, &options.align)?;
        ((back[0] - c.at[0]).hypot(back[1] - c.at[1]) <= options.max_fb_px).then_some((x, offset))
    };
    candidates.par_iter().map(one).collect()
}
