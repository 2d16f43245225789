//! `splatting-tapir render`: renders a splat PLY from cameras (a COLMAP
//! model, a transforms.json, or a TUM trajectory with intrinsics), each view
//! written as `<out>/<the camera's image name>`, and optionally a smooth
//! fly-through video through them (ffmpeg).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};

use splatting_tapir::fileio::{write_png, OutputFolder};
use splatting_tapir::geometry::Pose;
use splatting_tapir::gpu::GpuContext;
use splatting_tapir::splat::cameras::load_cameras;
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
    let broken = (0..host.len())
        .filter(|&i| {
            !(host.means[i]
                .iter()
                .chain(&host.log_scales[i])
                .chain(&host.quats[i]))
            .chain(std::iter::once(&host.opacity_logits[i]))
            .all(|v| v.is_finite())
        })
        .count();
    if host.is_empty() {
        eprintln!(
            "warning: {} holds no splats: every render is the background",
            a.splats.display()
        );
    } else if broken > 0 {
        eprintln!(
            "warning: {} of the {} splats in {} have a non-finite value (NaN or infinity): \
             they cannot render correctly; the file is damaged or came from a diverged training run",
            broken,
            host.len(),
            a.splats.display()
        );
    }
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
