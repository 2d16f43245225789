//! `splatting-tapir render`: renders a splat PLY from cameras (a COLMAP
//! model, a transforms.json, or a TUM trajectory with intrinsics), each view
//! written as `<out>/<the camera's image name>`, and optionally a smooth
//! fly-through video through them (ffmpeg).

use std::path::PathBuf;

use anyhow::bail;

use splatting_tapir::fileio::OutputFolder;
use splatting_tapir::gpu::GpuContext;
use splatting_tapir::pipeline::render::{render_views, RenderViewsOptions};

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
    let options = RenderViewsOptions {
        cameras: a.cameras.clone(),
        intrinsics: a.intrinsics.clone(),
        size: a.size,
        background: a.background,
        video: a.video.clone().map(|v| (v, a.video_frames as usize)),
    };
    let done = render_views(ctx, &a.splats, &options, &mut folder, &mut |line| {
        eprintln!("{line}")
    })?;
    folder.finish()?;
    say!(
        "{} views of {} splats rendered to {}",
        done.views,
        done.splats,
        a.out.display()
    );
    if let (Some(frames), Some(video)) = (done.video_frames, &a.video) {
        say!("fly-through of {frames} frames: {}", video.display());
    }
    Ok(())
}
