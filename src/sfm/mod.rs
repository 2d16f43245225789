//! Structure from motion on the tracks alone: the classical baseline of
//! the paper (its Tables 1–6), and the depth source of footage that has
//! neither a depth sensor nor Depth-Anything's weights.
//!
//! Built as a good incremental SfM is (COLMAP's mapper is the model):
//! - initialise on a well-conditioned frame pair: five-point RANSAC on
//!   undistorted normalised points, pairs that a homography explains
//!   nearly as well deferred (a pure rotation, or a dominant plane) and
//!   taken only when no other pair qualifies, scored by how many inliers
//!   triangulate under a good angle (which a pure rotation fails);
//! - register the frame that sees the most triangulated points by P3P
//!   RANSAC and Gauss-Newton refinement; triangulate the tracks it adds
//!   (angle, cheirality and reprojection checks); retry frames that failed
//!   once more points exist;
//! - bundle-adjust globally each time the model has grown by a quarter,
//!   and at the end; drop observations that reproject badly after each;
//! - with guessed intrinsics ([`SfmOptions::refine_focal`]), refine one
//!   shared focal length in each bundle adjustment once three frames are
//!   registered (two views leave it nearly free), as COLMAP does for an
//!   unknown camera: the observations are normalised again with it, so
//!   PnP and triangulation after it use the refined camera.
//!
//! The scale is free without metric depth: the convention is that the
//! median depth of the kept observations is 1 ([`SCALE_CONVENTION`]).
//! Results are deterministic (seeded samples, ordered maps).

pub mod homography;
mod initial;
pub mod linalg;
pub mod link;
pub mod matches;
pub mod pnp;
pub mod ransac;
pub mod triangulate;
pub mod two_view;

use rustc_hash::FxHashSet as HashSet;

use glam::{DMat3, DVec2, DVec3};

use crate::geometry::{Camera, Pose};
use crate::pose::refine::{bundle_adjust, RefineOptions};
use crate::pose::simsync::FrameObservations;
use crate::seeded::splitmix64;
use crate::track::points::VisibleTracks;
use ransac::Ransac;

/// What the scale of a reconstruction without metric depth means.
pub const SCALE_CONVENTION: &str = "the median depth of the triangulated observations is 1";

/// A world-to-camera rigid transform: `p_c = R p_w + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct View {
    /// Rotation, world to camera.
    pub r: DMat3,
    /// Translation.
    pub t: DVec3,
}

impl View {
    /// The reference camera.
    pub const IDENTITY: View = View {
        r: DMat3::IDENTITY,
        t: DVec3::ZERO,
    };

    /// A world point in camera coordinates.
    pub fn apply(&self, x: DVec3) -> DVec3 {
        self.r * x + self.t
    }

    /// The camera centre in the world.
    pub fn centre(&self) -> DVec3 {
        -(self.r.transpose() * self.t)
    }

    /// The camera-to-world pose.
    pub fn pose(&self) -> Pose {
        Pose {
            rotation: self.r.transpose(),
            translation: self.centre(),
        }
    }

    /// The world-to-camera view of a camera-to-world pose.
    pub fn of(pose: &Pose) -> View {
        let r = pose.rotation.transpose();
        View {
            r,
            t: -(r * pose.translation),
        }
    }
}

/// How the reconstruction runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SfmOptions {
    /// Largest reprojection error of an inlier, pixels (COLMAP: 4).
    pub max_error_px: f64,
    /// Smallest triangulation angle of a kept point, degrees (COLMAP: 1.5).
    pub min_angle_deg: f64,
    /// A frame is registered with at least this many PnP inliers.
    pub min_inliers: usize,
    /// An initial pair whose homography explains this share of its
    /// essential inliers is deferred: taken only when no other pair
    /// qualifies (and, as every pair, only with enough triangulation angle).
    pub max_homography_ratio: f64,
    /// RANSAC samples at most.
    pub ransac_iterations: usize,
    /// Global bundle adjustment each time the registered frames grow by this factor.
    pub ba_growth: f64,
    /// Seed of every RANSAC.
    pub seed: u64,
    /// Refine the focal length (shared by every frame, the principal point
    /// kept) in bundle adjustment: the camera's intrinsics were guessed.
    /// Only for a camera without distortion (a guess has none).
    pub refine_focal: bool,
}

impl Default for SfmOptions {
    fn default() -> Self {
        Self {
            max_error_px: 4.0,
            min_angle_deg: 1.5,
            min_inliers: 15,
            max_homography_ratio: 0.8,
            ransac_iterations: 1000,
            ba_growth: 1.25,
            seed: 0,
            refine_focal: false,
        }
    }
}

/// Why a reconstruction could not start.
#[derive(Debug, thiserror::Error)]
pub enum SfmError {
    /// No frame pair has enough parallax and shared tracks.
    #[error(
        "no pair of frames has enough parallax to triangulate from ({0}): the camera must move, \
         not only turn; more frames, more --points, or a depth source (--depth model or a folder)"
    )]
    NoInitialPair(String),
}

/// What the reconstruction found.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SfmReport {
    /// The frames it started from.
    pub initial_pair: (usize, usize),
    /// Registered frames.
    pub registered: usize,
    /// Triangulated tracks.
    pub points: usize,
    /// Observations kept.
    pub observations: usize,
    /// RMS reprojection error of the kept observations, pixels.
    pub rms_px: f64,
    /// Global bundle adjustments run.
    pub bundle_adjustments: usize,
    /// The focal length of the reconstruction in pixels (`fx`; `fy` scaled
    /// alike): the camera's, or the refined one.
    pub focal_px: f64,
    /// Whether [`SfmReport::focal_px`] was refined from the camera's.
    pub focal_refined: bool,
}

/// A reconstruction: per frame its pose (`None`: not registered), per
/// track its point (`None`: not triangulated), in the scale of
/// [`SCALE_CONVENTION`].
#[derive(Clone, Debug)]
pub struct Sfm {
    /// World to camera, per frame.
    pub views: Vec<Option<View>>,
    /// World point, per track id.
    pub points: Vec<Option<DVec3>>,
    /// Observations dropped as outliers, `(frame, track)`.
    pub outliers: HashSet<(usize, u32)>,
    /// The summary.
    pub report: SfmReport,
}

impl Sfm {
    /// Per frame, the depth (camera z) of each kept observation:
    /// `(observation index in the frame, depth)`.
    pub fn depths(&self, tracks: &VisibleTracks) -> Vec<Vec<(usize, f64)>> {
        tracks
            .frames
            .iter()
            .enumerate()
            .map(|(f, obs)| {
                let Some(view) = self.views[f] else {
                    return Vec::new();
                };
                obs.iter()
                    .enumerate()
                    .filter(|(_, o)| !self.outliers.contains(&(f, o.track)))
                    .filter_map(|(k, o)| {
                        let x = self.points[o.track as usize]?;
                        let z = view.apply(x).z;
                        (z > 0.0).then_some((k, z))
                    })
                    .collect()
            })
            .collect()
    }
}

/// The working state of an incremental reconstruction.
struct Builder<'a> {
    /// Per frame: (track, normalised undistorted point).
    frames: Vec<Vec<(u32, DVec2)>>,
    /// Per track: (frame, normalised point).
    tracks: Vec<Vec<(usize, DVec2)>>,
    views: Vec<Option<View>>,
    points: Vec<Option<DVec3>>,
    outliers: HashSet<(usize, u32)>,
    /// Registration order (the first is bundle adjustment's fixed frame).
    order: Vec<usize>,
    /// The mean of `fx` and `fy` the observations are normalised with.
    focal: f64,
    /// `fx` of the camera the observations are normalised with over the
    /// given camera's (1 until a refinement).
    focal_scale: f64,
    /// [`SfmOptions::refine_focal`] for a camera without distortion.
    refine_focal: bool,
    options: &'a SfmOptions,
    bundle_adjustments: usize,
}

/// Reconstructs the frames of `tracks` seen through `camera`; frames that
/// cannot be registered stay `None` (`log` names the progress).
pub fn reconstruct(
    tracks: &VisibleTracks,
    camera: &Camera,
    options: &SfmOptions,
    log: &mut dyn FnMut(&str),
) -> Result<Sfm, SfmError> {
    let t = tracks.frames.len();
    let mut frames = vec![Vec::new(); t];
    let mut per_track = vec![Vec::new(); tracks.tracks];
    for (f, obs) in tracks.frames.iter().enumerate() {
        for o in obs {
            // Tracks are raster pixels; the camera puts pixel centres at integers.
            let pixel = DVec2::new(o.x as f64 - 0.5, o.y as f64 - 0.5);
            if let Some(n) = camera.normalise(pixel) {
                frames[f].push((o.track, n));
                per_track[o.track as usize].push((f, n));
            }
        }
    }
    let mut b = Builder {
        frames,
        tracks: per_track,
        views: vec![None; t],
        points: vec![None; tracks.tracks],
        outliers: HashSet::default(),
        order: Vec::new(),
        focal: 0.5 * (camera.fx + camera.fy),
        focal_scale: 1.0,
        refine_focal: options.refine_focal && camera.distortion.is_none(),
        options,
        bundle_adjustments: 0,
    };
    let (i, j) = b.initialise()?;
    log(&format!(
        "triangulate: started from frames {i} and {j} ({} points)",
        b.points.iter().flatten().count()
    ));
    b.bundle_adjust(false);
    let mut last_ba = 2usize;
    // Frames that failed, with the number of 2D-3D matches they had then.
    let mut failed: Vec<usize> = vec![0; t];
    loop {
        let counts: Vec<usize> = (0..t).map(|f| b.correspondences(f)).collect();
        let next = (0..t)
            .filter(|&f| b.views[f].is_none())
            .filter(|&f| counts[f] >= options.min_inliers)
            // A failed frame is retried once it sees a fifth more points.
            .filter(|&f| failed[f] == 0 || counts[f] * 5 > failed[f] * 6)
            .max_by_key(|&f| (counts[f], std::cmp::Reverse(f)));
        let Some(f) = next else { break };
        if !b.register(f) {
            failed[f] = counts[f];
            continue;
        }
        b.triangulate_frame(f);
        if b.order.len() as f64 >= last_ba as f64 * options.ba_growth {
            b.bundle_adjust(false);
            last_ba = b.order.len();
        }
    }
    b.retriangulate();
    b.bundle_adjust(true);
    b.normalise_scale();
    let mut report = b.report((i, j));
    report.focal_px = camera.fx * b.focal_scale;
    report.focal_refined = b.refine_focal;
    log(&format!(
        "triangulate: {} of {t} frames registered, {} points, reprojection RMS {:.3} px over {} \
         observations, {} bundle adjustments",
        report.registered,
        report.points,
        report.rms_px,
        report.observations,
        report.bundle_adjustments
    ));
    Ok(Sfm {
        views: b.views,
        points: b.points,
        outliers: b.outliers,
        report,
    })
}

impl Builder<'_> {
    fn ransac(&self, threshold_px: f64, salt: u64) -> Ransac {
        Ransac {
            threshold: threshold_px / self.focal,
            max_iterations: self.options.ransac_iterations,
            confidence: 0.9999,
            seed: splitmix64(self.options.seed, salt),
        }
    }

    /// How many of frame `f`'s tracks are triangulated (and not outliers there).
    fn correspondences(&self, f: usize) -> usize {
        self.frames[f]
            .iter()
            .filter(|(tr, _)| {
                self.points[*tr as usize].is_some() && !self.outliers.contains(&(f, *tr))
            })
            .count()
    }

    /// Registers frame `f` by PnP on its triangulated tracks; its PnP
    /// outliers are marked. False when it fails.
    fn register(&mut self, f: usize) -> bool {
        let (mut tr, mut n, mut x) = (Vec::new(), Vec::new(), Vec::new());
        for &(track, p) in &self.frames[f] {
            if let Some(w) = self.points[track as usize] {
                tr.push(track);
                n.push(p);
                x.push(w);
            }
        }
        let ransac = self.ransac(self.options.max_error_px, 0x504e50 + f as u64);
        let Some(fit) = pnp::ransac_pnp(&n, &x, &ransac) else {
            return false;
        };
        if fit.count < self.options.min_inliers || fit.count * 4 < n.len() {
            return false;
        }
        self.views[f] = Some(fit.view);
        self.order.push(f);
        for (k, &inlier) in fit.inliers.iter().enumerate() {
            if !inlier {
                self.outliers.insert((f, tr[k]));
            }
        }
        true
    }

    /// Triangulates, from every registered view, the tracks frame `f` sees
    /// that have no point yet.
    fn triangulate_frame(&mut self, f: usize) {
        let fresh: Vec<u32> = self.frames[f]
            .iter()
            .map(|p| p.0)
            .filter(|&tr| self.points[tr as usize].is_none())
            .collect();
        for track in fresh {
            self.try_triangulate(track);
        }
    }

    /// Triangulates `track` from its registered, non-outlier observations
    /// when the point passes the checks.
    fn try_triangulate(&mut self, track: u32) -> bool {
        let obs: Vec<(View, DVec2)> = self.tracks[track as usize]
            .iter()
            .filter(|(f, _)| !self.outliers.contains(&(*f, track)))
            .filter_map(|&(f, n)| self.views[f].map(|v| (v, n)))
            .collect();
        if obs.len() < 2 {
            return false;
        }
        let Some(x) = triangulate::triangulate(&obs) else {
            return false;
        };
        let t2 = (self.options.max_error_px / self.focal).powi(2);
        if !obs
            .iter()
            .all(|(v, n)| triangulate::reprojection2(v, x, *n) <= t2)
        {
            return false;
        }
        let centres: Vec<DVec3> = obs.iter().map(|(v, _)| v.centre()).collect();
        if triangulate::max_angle_deg(x, &centres) < self.options.min_angle_deg {
            return false;
        }
        self.points[track as usize] = Some(x);
        true
    }

    /// Tracks that failed while few views had them may pass with more.
    fn retriangulate(&mut self) {
        for track in 0..self.points.len() as u32 {
            if self.points[track as usize].is_none() {
                self.try_triangulate(track);
            }
        }
    }

    /// Global bundle adjustment of every registered frame and point, then
    /// the observations beyond the error bound marked and points left with
    /// fewer than two observations dropped. On the way (`full` false) a few
    /// iterations keep the model from drifting; the last one converges.
    fn bundle_adjust(&mut self, full: bool) {
        self.bundle_adjustments += 1;
        let obs: Vec<FrameObservations> = self
            .frames
            .iter()
            .enumerate()
            .map(|(f, list)| {
                let kept: Vec<&(u32, DVec2)> = list
                    .iter()
                    .filter(|(tr, _)| {
                        self.points[*tr as usize].is_some() && !self.outliers.contains(&(f, *tr))
                    })
                    .collect();
                FrameObservations {
                    points: kept.iter().map(|(_, n)| n.extend(1.0)).collect(),
                    tracks: kept.iter().map(|(tr, _)| *tr).collect(),
                    weights: None,
                }
            })
            .collect();
        let poses: Vec<Pose> = self
            .order
            .iter()
            .map(|&f| self.views[f].expect("registered").pose())
            .collect();
        let points: Vec<(u32, DVec3)> = self
            .points
            .iter()
            .enumerate()
            .filter_map(|(k, p)| p.map(|p| (k as u32, p)))
            .collect();
        let (poses, xs, refined) = bundle_adjust(
            &obs,
            &self.order,
            &poses,
            &points,
            &RefineOptions {
                focal_px: self.focal,
                inlier_px: self.options.max_error_px,
                rounds: if full { 2 } else { 1 },
                iterations: if full { 20 } else { 4 },
                refine_focal: self.refine_focal && self.order.len() >= 3,
                ..RefineOptions::default()
            },
        );
        if refined.focal_scale != 1.0 {
            self.rescale_focal(refined.focal_scale);
        }
        for (k, &f) in self.order.iter().enumerate() {
            self.views[f] = Some(View::of(&poses[k]));
        }
        for (&(track, _), x) in points.iter().zip(xs) {
            self.points[track as usize] = Some(x);
        }
        self.filter();
    }

    /// The camera's focal multiplied by `s`: every normalised observation
    /// divides by it (the principal point stays, and the guessed camera has
    /// no distortion, so normalising is linear).
    fn rescale_focal(&mut self, s: f64) {
        for list in &mut self.frames {
            list.iter_mut().for_each(|o| o.1 /= s);
        }
        for list in &mut self.tracks {
            list.iter_mut().for_each(|o| o.1 /= s);
        }
        self.focal *= s;
        self.focal_scale *= s;
    }

    /// Marks observations that reproject beyond the bound (or behind the
    /// camera) and drops points with fewer than two good observations.
    fn filter(&mut self) {
        let t2 = (self.options.max_error_px / self.focal).powi(2);
        for track in 0..self.points.len() {
            let Some(x) = self.points[track] else {
                continue;
            };
            let mut good = 0;
            for &(f, n) in &self.tracks[track] {
                let Some(v) = self.views[f] else { continue };
                if self.outliers.contains(&(f, track as u32)) {
                    continue;
                }
                if triangulate::reprojection2(&v, x, n) > t2 {
                    self.outliers.insert((f, track as u32));
                } else {
                    good += 1;
                }
            }
            if good < 2 {
                self.points[track] = None;
            }
        }
    }

    /// Scales the world so the median depth of the kept observations is 1.
    fn normalise_scale(&mut self) {
        let mut z = Vec::new();
        for (f, list) in self.frames.iter().enumerate() {
            let Some(v) = self.views[f] else { continue };
            for &(tr, _) in list {
                if let (Some(x), false) =
                    (self.points[tr as usize], self.outliers.contains(&(f, tr)))
                {
                    z.push(v.apply(x).z);
                }
            }
        }
        if z.is_empty() {
            return;
        }
        let k = z.len() / 2;
        let median = *z.select_nth_unstable_by(k, f64::total_cmp).1;
        if median.is_nan() || median <= 0.0 {
            return;
        }
        let s = 1.0 / median;
        for v in self.views.iter_mut().flatten() {
            v.t *= s;
        }
        for p in self.points.iter_mut().flatten() {
            *p *= s;
        }
    }

    fn report(&self, initial_pair: (usize, usize)) -> SfmReport {
        let (mut sq, mut count) = (0.0, 0);
        for (f, list) in self.frames.iter().enumerate() {
            let Some(v) = self.views[f] else { continue };
            for &(tr, n) in list {
                if let (Some(x), false) =
                    (self.points[tr as usize], self.outliers.contains(&(f, tr)))
                {
                    sq += triangulate::reprojection2(&v, x, n);
                    count += 1;
                }
            }
        }
        SfmReport {
            initial_pair,
            registered: self.order.len(),
            points: self.points.iter().flatten().count(),
            observations: count,
            rms_px: (sq / count.max(1) as f64).sqrt() * self.focal,
            bundle_adjustments: self.bundle_adjustments,
            ..SfmReport::default()
        }
    }
}
