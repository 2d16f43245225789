//! The files a run writes: one [`OutputLayout`] names every path (the
//! stage caches and each final output), and the writers of the exports
//! (the COLMAP model with its images, `transforms.json`, the coloured cloud,
//! the fly-through) claim each file in the run's [`OutputFolder`] before
//! writing it, so a re-run removes what an earlier one left and this one did
//! not write, and never touches a file of the user's.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use glam::DVec3;

use super::input::RunInput;
use super::{err, PipelineError, StageCache};
use crate::export::ply::ColoredPoint;
use crate::export::{ColmapImage, ColmapModel, ColmapPoint, NerfstudioFrame, NerfstudioTransforms};
use crate::fileio::{write_atomically, write_png, FileError, OutputFolder};
use crate::geometry::{Camera, Trajectory};
use crate::gpu::GpuContext;
use crate::seeded::fnv1a_bytes;
use crate::splat::path::fly_through;
use crate::splat::video::write_video;
use crate::splat::{Rasterizer, RenderOptions, Splats};
use crate::track::points::VisibleTracks;

/// Every path of a run's folder, relative to it.
pub struct OutputLayout;

impl OutputLayout {
    /// The stage caches' parent.
    pub const STAGES: &'static str = "stages";
    /// The estimated trajectory (TUM, camera to world).
    pub const TRAJECTORY: &'static str = "trajectory.txt";
    /// The trajectory beside the ground truth.
    pub const EVAL_PLOT: &'static str = "trajectory.eval.png";
    /// The coloured SIM-Sync cloud.
    pub const POINTS: &'static str = "points.ply";
    /// The COLMAP model's folder.
    pub const SPARSE: &'static str = "sparse/0";
    /// The COLMAP model's files.
    pub const SPARSE_FILES: [&'static str; 3] = [
        "sparse/0/cameras.txt",
        "sparse/0/images.txt",
        "sparse/0/points3D.txt",
    ];
    /// nerfstudio's cameras.
    pub const TRANSFORMS: &'static str = "transforms.json";
    /// The trained splats (INRIA's PLY).
    pub const SPLATS: &'static str = "splats.ply";
    /// The fly-through video.
    pub const FLYTHROUGH: &'static str = "flythrough.mp4";
    /// What the run measured.
    pub const REPORT: &'static str = "report.json";

    /// The cache folder of stage `name` (`frames`, `tracks`, `depth`, `splats`).
    pub fn stage(root: &Path, name: &str) -> PathBuf {
        root.join(Self::STAGES).join(name)
    }

    /// A posed frame's image beside the COLMAP model.
    pub fn image(stem: &str) -> String {
        format!("images/{stem}.png")
    }

    /// A held-out view's render.
    pub fn render(name: &str) -> String {
        format!("renders/test/{name}.png")
    }
}

/// Writes the coloured cloud (`points.ply`): each fused track's colour
/// where it was first seen, reading each of those frames once; returns the
/// cloud for the exports.
pub fn write_points(
    folder: &mut OutputFolder,
    inp: &RunInput,
    visible: &VisibleTracks,
    tracks: &[u32],
    fused: &[DVec3],
) -> Result<Vec<(DVec3, [u8; 3])>, PipelineError> {
    let camera = inp.camera;
    let mut first_seen: HashMap<u32, (usize, u32, u32)> = HashMap::new();
    for (f, obs) in visible.frames.iter().enumerate() {
        for o in obs {
            first_seen.entry(o.track).or_insert((
                f,
                (o.x as u32).min(camera.width - 1),
                (o.y as u32).min(camera.height - 1),
            ));
        }
    }
    let mut cloud: Vec<(DVec3, [u8; 3])> = fused.iter().map(|&p| (p, [128; 3])).collect();
    let mut by_frame: Vec<(usize, usize, u32, u32)> = tracks
        .iter()
        .enumerate()
        .filter_map(|(i, t)| first_seen.get(t).map(|&(f, x, y)| (f, i, x, y)))
        .collect();
    by_frame.sort_unstable();
    for group in by_frame.chunk_by(|a, b| a.0 == b.0) {
        let frame = inp.frame(group[0].0)?;
        for &(_, i, x, y) in group {
            cloud[i].1 = frame.get_pixel(x, y).0;
        }
    }
    let points: Vec<ColoredPoint> = cloud
        .iter()
        .map(|(p, c)| ColoredPoint {
            position: p.as_vec3(),
            color: *c,
        })
        .collect();
    let fail = |x: FileError| err("poses")(x.to_string());
    crate::export::ply::write(&folder.claim(OutputLayout::POINTS).map_err(fail)?, &points)
        .map_err(fail)?;
    Ok(cloud)
}

/// The COLMAP model (`sparse/0/`, `images/`) and `transforms.json` of the
/// estimate: posed frame `k` is input frame `frames[k]`; cloud point `i` is
/// track `tracks[i]`, whose observations in `visible` the model carries (see
/// `observations`).
pub fn write_exports(
    folder: &mut OutputFolder,
    inp: &RunInput,
    frames: &[usize],
    estimate: &Trajectory,
    cloud: &[(DVec3, [u8; 3])],
    visible: &VisibleTracks,
    tracks: &[u32],
) -> Result<(), PipelineError> {
    let fail = |x: FileError| err("export")(x.to_string());
    let camera: Camera = inp.camera;
    let mut model = ColmapModel {
        cameras: vec![(1, camera)],
        ..Default::default()
    };
    let mut transforms = NerfstudioTransforms {
        camera,
        frames: Vec::new(),
        ply_file_path: Some(OutputLayout::POINTS.into()),
    };
    for (k, &f) in frames.iter().enumerate() {
        let rel = OutputLayout::image(&inp.stems[f]);
        write_png(&folder.claim(&rel).map_err(fail)?, &inp.frame(f)?).map_err(fail)?;
        let name = format!("{}.png", inp.stems[f]);
        model.images.push(ColmapImage {
            id: k as u32 + 1,
            camera_id: 1,
            name,
            pose: estimate.poses[k],
            points2d: Vec::new(),
        });
        transforms.frames.push(NerfstudioFrame {
            file_path: rel,
            pose: estimate.poses[k],
            camera: None,
        });
    }
    model.points = cloud
        .iter()
        .enumerate()
        .map(|(i, (p, c))| ColmapPoint {
            id: i as u64 + 1,
            position: *p,
            color: *c,
            error: 0.0,
            track: Vec::new(),
        })
        .collect();
    observations(&mut model, &camera, frames, estimate, visible, tracks);
    for rel in OutputLayout::SPARSE_FILES {
        folder.claim(rel).map_err(fail)?;
    }
    model
        .write(&folder.path().join(OutputLayout::SPARSE))
        .map_err(fail)?;
    transforms
        .write(&folder.claim(OutputLayout::TRANSFORMS).map_err(fail)?)
        .map_err(fail)
}

/// Reprojection error above which an observation is left out of the COLMAP
/// model, pixels: COLMAP's own `filter_max_reproj_error`.
const MAX_REPROJECTION_PX: f64 = 4.0;

/// Gives `model`'s images their keypoints and its points their tracks, as
/// COLMAP's own models have them (its bundle adjuster, point triangulator
/// and MVS read them; splat trainers do not): every visible observation of
/// a cloud point on a posed frame that reprojects within
/// [`MAX_REPROJECTION_PX`] (the lifting's and bundle adjustment's outliers
/// do not), in COLMAP's pixel convention; each point's error is the mean
/// over its observations.
fn observations(
    model: &mut ColmapModel,
    camera: &Camera,
    frames: &[usize],
    estimate: &Trajectory,
    visible: &VisibleTracks,
    tracks: &[u32],
) {
    let index: HashMap<u32, usize> = tracks.iter().enumerate().map(|(i, &t)| (t, i)).collect();
    let mut errors = vec![0.0f64; model.points.len()];
    for (k, &f) in frames.iter().enumerate() {
        let pose = estimate.poses[k];
        let world_to_camera = pose.rotation.transpose();
        for o in visible.frames.get(f).into_iter().flatten() {
            let Some(&i) = index.get(&o.track) else {
                continue;
            };
            let local = world_to_camera * (model.points[i].position - pose.translation);
            let Some(px) = camera.project(local) else {
                continue;
            };
            let e = px.distance(glam::DVec2::new(o.x as f64, o.y as f64));
            if e.is_nan() || e > MAX_REPROJECTION_PX {
                continue;
            }
            let image = &mut model.images[k];
            let idx = image.points2d.len() as u32;
            // COLMAP puts the top-left pixel's centre at (0.5, 0.5).
            image
                .points2d
                .push((o.x as f64 + 0.5, o.y as f64 + 0.5, i as i64 + 1));
            model.points[i].track.push((image.id, idx));
            errors[i] += e;
        }
    }
    for (p, e) in model.points.iter_mut().zip(errors) {
        if !p.track.is_empty() {
            p.error = e / p.track.len() as f64;
        }
    }
}

/// Frames of the fly-through: 120 between the trajectory's ends.
pub const FLYTHROUGH_FRAMES: usize = 120;

/// Renders the fly-through (`flythrough.mp4`) along a smooth path through
/// the estimated poses, through the pinhole of the input's camera; a re-run
/// with the same splats (`splats_fingerprint`), camera and poses reuses the
/// video from its stage cache instead. Returns whether it was reused.
pub fn write_flythrough(
    ctx: &GpuContext,
    folder: &mut OutputFolder,
    camera: &Camera,
    poses: &Trajectory,
    splats: &Splats,
    splats_fingerprint: u64,
    progress: &mut dyn FnMut(usize),
) -> Result<bool, PipelineError> {
    let fail = |x: String| err("fly-through")(x);
    let pinhole = camera.pinhole();
    let key = serde_json::json!({
        "splats_fnv1a": splats_fingerprint,
        "poses_fnv1a": fnv1a_bytes(poses.to_tum().as_bytes()),
        "camera": [pinhole.width, pinhole.height, pinhole.fx, pinhole.fy, pinhole.cx, pinhole.cy],
        "frames": FLYTHROUGH_FRAMES, "version": 1,
    });
    let dir = OutputLayout::stage(folder.path(), "flythrough");
    let mut cache = StageCache::open(&dir, "flythrough", &key).map_err(|x| fail(x.to_string()))?;
    let video = folder
        .claim(OutputLayout::FLYTHROUGH)
        .map_err(|x| fail(x.to_string()))?;
    if let Some(bytes) = cache.read(OutputLayout::FLYTHROUGH) {
        write_atomically(&video, &bytes).map_err(|x| fail(x.to_string()))?;
        return Ok(true);
    }
    let rast = Rasterizer::new(ctx, RenderOptions::default());
    let path = fly_through(&poses.poses, FLYTHROUGH_FRAMES);
    write_video(ctx, &rast, splats, &pinhole, &path, &video, progress)
        .map_err(|x| fail(x.to_string()))?;
    // The stage keeps its own copy (a few MB), as the splats stage keeps
    // splats.ply: the output folder's may be replaced or deleted by the user.
    let bytes = std::fs::read(&video).map_err(|e| fail(FileError::io(&video, e).to_string()))?;
    cache
        .write(OutputLayout::FLYTHROUGH, &bytes)
        .map_err(|x| fail(x.to_string()))?;
    Ok(false)
}
