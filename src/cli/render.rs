//! `splatting-tapir render`: renders a splat PLY from cameras (a COLMAP
//! model, a transforms.json, or a TUM trajectory with intrinsics), each view
//! written as `<out>/<the camera's image name>`, and optionally a smooth
//! fly-through video through them (ffmpeg).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};

use splatting_tapir::datasets::tum::read_calibration;
use splatting_tapir::export::{ColmapModel, NerfstudioTransforms};
use splatting_tapir::fileio::{write_png, OutputFolder};
use splatting_tapir::geometry::{Camera, Distortion, Pose, Trajectory};
use splatting_tapir::gpu::GpuContext;
use splatting_tapir::splat::path::fly_through;
use splatting_tapir::splat::video::write_video;
use splatting_tapir::splat::{ply, Rasterizer, RenderOptions, SplatCamera, Splats};

/// Options of the `render` command.
#[derive(clap::Args)]
pub struct RenderArgs {
    /// A splat PLY (INRIA layout or SuperSplat compressed).
    splats: PathBuf,
    /// Cameras: a COLMAP model folder, a transforms.json, or a TUM trajectory
    /// (with --intrinsics).
    #[arg(long)]
    cameras: PathBuf,
    /// For a TUM trajectory: a calibration.txt, or fx,fy,cx,cy (OpenCV
    /// convention) with --size.
    #[arg(long)]
    intrinsics: Option<String>,
    /// Image size WxH for a TUM trajectory.
    #[arg(long, value_parser = parse_size)]
    size: Option<(u32, u32)>,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Background colour r,g,b in 0..1 (INRIA's default: black).
    #[arg(long, value_parser = super::splat::parse_rgb, default_value = "0,0,0")]
    background: [f32; 3],
    /// Also render a fly-through through the cameras into this video (ffmpeg).
    #[arg(long)]
    video: Option<PathBuf>,
    /// Frames of the fly-through (at least 2).
    #[arg(long, default_value_t = 240, value_parser = clap::value_parser!(u32).range(2..))]
    video_frames: u32,
    /// Write into a non-empty folder that `render` did not make (files of
    /// the same name are replaced; nothing else is deleted).
    #[arg(long)]
    overwrite: bool,
}

/// Parses an image size `WxH`, each side at least 1.
pub fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s.split_once('x').ok_or("expected WxH, e.g. 640x480")?;
    let side = |v: &str, what: &str| match v.trim().parse::<u32>() {
        Ok(n) if n > 0 => Ok(n),
        _ => Err(format!(
            "{what} '{v}': expected a whole number of pixels, at least 1"
        )),
    };
    Ok((side(w, "width")?, side(h, "height")?))
}

/// A named view: image name, intrinsics (OpenCV convention), camera-to-world pose.
pub type View = (String, Camera, Pose);

/// Named camera views read from `path`: a COLMAP model folder, a
/// transforms.json (or a folder holding one), or a TUM trajectory with
/// `intrinsics` (a calibration.txt, or fx,fy,cx,cy) and `size`.
pub fn load_cameras(
    path: &Path,
    intrinsics: Option<&str>,
    size: Option<(u32, u32)>,
) -> anyhow::Result<Vec<View>> {
    let path = &path.to_path_buf();
    if path.is_dir()
        && [path.join("images.txt"), path.join("sparse/0/images.txt")]
            .iter()
            .any(|p| p.exists())
    {
        let dir = if path.join("images.txt").exists() {
            path.clone()
        } else {
            path.join("sparse/0")
        };
        let m = ColmapModel::read(&dir)?;
        return m
            .images
            .iter()
            .map(|img| {
                let cam = m
                    .cameras
                    .iter()
                    .find(|(id, _)| *id == img.camera_id)
                    .map(|(_, c)| *c)
                    .with_context(|| {
                        format!(
                            "{}: image {} names camera {}, absent from cameras.txt",
                            dir.display(),
                            img.name,
                            img.camera_id
                        )
                    })?;
                Ok((img.name.clone(), cam, img.pose))
            })
            .collect();
    }
    let json = if path.is_dir() {
        path.join("transforms.json")
    } else {
        path.clone()
    };
    if json.extension().is_some_and(|e| e == "json") {
        let t = NerfstudioTransforms::read(&json)?;
        return Ok(t
            .frames
            .iter()
            .map(|f| {
                let name = Path::new(&f.file_path)
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_else(|| f.file_path.clone());
                (name, t.camera, f.pose)
            })
            .collect());
    }
    let traj = Trajectory::read_any(path)?;
    let Some(spec) = intrinsics else {
        bail!(
            "{}: a trajectory needs --intrinsics (calibration.txt, or fx,fy,cx,cy with --size)",
            path.display()
        );
    };
    let camera = if Path::new(spec).is_file() {
        let (w, h) = size.context("--size WxH is needed with a calibration.txt")?;
        read_calibration(Path::new(spec), w, h)?
    } else {
        let v: Vec<f64> = spec
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .with_context(|| format!("--intrinsics '{spec}': expected a file or fx,fy,cx,cy"))?;
        let [fx, fy, cx, cy] = v[..] else {
            bail!("--intrinsics '{spec}': expected fx,fy,cx,cy");
        };
        let (width, height) = size.context("--size WxH is needed with --intrinsics fx,fy,cx,cy")?;
        Camera {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            distortion: Distortion::default(),
        }
    };
    Ok(traj
        .poses
        .iter()
        .enumerate()
        .map(|(i, p)| (format!("frame_{i:06}.png"), camera, *p))
        .collect())
}

/// Runs the command: the output folder is checked first, and removed
/// again if the command fails before writing anything into it.
pub fn run(ctx: &GpuContext, a: RenderArgs) -> anyhow::Result<()> {
    if let Some(video) = &a.video {
        // Before any rendering: a video that cannot be written fails now.
        let parent = video.parent().filter(|p| !p.as_os_str().is_empty());
        if parent.is_some_and(|p| !p.is_dir()) {
            bail!(
                "--video {}: its folder does not exist: create it or name another file",
                video.display()
            );
        }
    }
    let mut folder = OutputFolder::open(&a.out, None, "render", a.overwrite)?;
    run_in(ctx, &a, &mut folder)?;
    folder.finish()?;
    Ok(())
}

fn run_in(ctx: &GpuContext, a: &RenderArgs, folder: &mut OutputFolder) -> anyhow::Result<()> {
    let host = ply::read_ply(&a.splats)?;
    let views = load_cameras(&a.cameras, a.intrinsics.as_deref(), a.size)?;
    if views.is_empty() {
        bail!("{}: no cameras", a.cameras.display());
    }
    let splats = Splats::upload(ctx, &host)?;
    let rast = Rasterizer::new(
        ctx,
        RenderOptions {
            background: a.background,
            ..RenderOptions::default()
        },
    );
    for (name, camera, pose) in &views {
        if !camera.distortion.is_none() {
            log::warn!(
                "{name}: the camera's distortion is ignored (splats render through a pinhole)"
            );
        }
        let (_, img) = rast
            .render_image(
                ctx,
                &splats,
                &SplatCamera::from_camera(&camera.pinhole(), pose),
            )
            .with_context(|| {
                format!(
                    "rendering {name} at {}x{} (a smaller image fits the device)",
                    camera.width, camera.height
                )
            })?;
        let file = Path::new(name)
            .file_name()
            .map(PathBuf::from)
            .unwrap_or_else(|| PathBuf::from(name));
        let file = file.with_extension("png");
        write_png(&folder.claim(&file.to_string_lossy())?, &img)?;
    }
    say!(
        "{} views of {} splats rendered to {}",
        views.len(),
        host.len(),
        a.out.display()
    );
    if let Some(video) = &a.video {
        let camera = views[0].1.pinhole();
        let keys: Vec<Pose> = views.iter().map(|v| v.2).collect();
        let path = fly_through(&keys, a.video_frames as usize);
        write_video(ctx, &rast, &splats, &camera, &path, video, &mut |_| {})?;
        say!("fly-through of {} frames: {}", path.len(), video.display());
    }
    Ok(())
}
