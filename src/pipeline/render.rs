//! The `render` command's stage: a splat PLY rendered from the cameras of a
//! COLMAP model, a transforms.json or a TUM trajectory, each view written
//! as `<the camera's image name>.png`, and optionally a smooth fly-through
//! video through the cameras.

use std::path::{Path, PathBuf};

use super::PipelineError;
use crate::fileio::{write_png, OutputFolder};
use crate::geometry::Pose;
use crate::gpu::GpuContext;
use crate::splat::cameras::load_cameras;
use crate::splat::path::fly_through;
use crate::splat::video::write_video;
use crate::splat::{ply, Rasterizer, RenderOptions, SplatCamera, Splats};

/// How the views are rendered.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderViewsOptions {
    /// The cameras: a COLMAP model, a transforms.json or a TUM trajectory.
    pub cameras: PathBuf,
    /// Intrinsics for a trajectory (`fx,fy,cx,cy,w,h`).
    pub intrinsics: Option<String>,
    /// Render at this size instead of the cameras' own.
    pub size: Option<(u32, u32)>,
    /// The background colour.
    pub background: [f32; 3],
    /// A fly-through video through the cameras, and its frame count.
    pub video: Option<(PathBuf, usize)>,
}

/// What was rendered.
pub struct RenderedViews {
    /// Views written.
    pub views: usize,
    /// Splats in the file.
    pub splats: usize,
    /// Frames of the fly-through, when one was asked for.
    pub video_frames: Option<usize>,
}

fn fail(msg: impl ToString) -> PipelineError {
    PipelineError {
        stage: "render",
        msg: msg.to_string(),
    }
}

/// Renders the splats of `splats` from every camera into `folder`; `log`
/// gets what the user should know (`warning: ` an empty or damaged file, a
/// distortion the pinhole render ignores) and the progress of the views and
/// the video, a line each tenth of the way.
pub fn render_views(
    ctx: &GpuContext,
    splats: &Path,
    options: &RenderViewsOptions,
    folder: &mut OutputFolder,
    log: &mut dyn FnMut(&str),
) -> Result<RenderedViews, PipelineError> {
    let host = ply::read_ply(splats).map_err(fail)?;
    let finite = |i: usize| {
        (host.means[i].iter())
            .chain(&host.log_scales[i])
            .chain(&host.quats[i])
            .chain(std::iter::once(&host.opacity_logits[i]))
            .all(|v| v.is_finite())
    };
    let broken = (0..host.len()).filter(|&i| !finite(i)).count();
    if host.is_empty() {
        log(&format!(
            "warning: {} holds no splats: every render is the background",
            splats.display()
        ));
    } else if broken > 0 {
        log(&format!(
            "warning: {} of the {} splats in {} have a non-finite value (NaN or infinity): they cannot \
             render correctly; the file is damaged or came from a diverged training run",
            broken,
            host.len(),
            splats.display()
        ));
    }
    let views = load_cameras(
        &options.cameras,
        options.intrinsics.as_deref(),
        options.size,
    )
    .map_err(fail)?;
    if views.is_empty() {
        return Err(fail(format!("{}: no cameras", options.cameras.display())));
    }
    let gpu_splats = Splats::upload(ctx, &host).map_err(fail)?;
    let render = RenderOptions {
        background: options.background,
        ..RenderOptions::default()
    };
    let rast = Rasterizer::new(ctx, render);
    for (name, camera, _) in &views {
        if !camera.distortion.is_none() {
            log(&format!(
                "warning: {name}: the camera's distortion is ignored (splats render through a \
                 pinhole)"
            ));
        }
    }
    let mut views_done = super::tenths("render", "views", views.len(), &mut *log);
    for (i, (name, camera, pose)) in views.iter().enumerate() {
        let view = SplatCamera::from_camera(&camera.pinhole(), pose);
        let (_, img) = rast.render_image(ctx, &gpu_splats, &view).map_err(|e| {
            fail(format!(
                "rendering {name} at {}x{} (a smaller image fits the device): {e}",
                camera.width, camera.height
            ))
        })?;
        let path = folder.claim(&view_file(name)).map_err(fail)?;
        write_png(&path, &img).map_err(fail)?;
        views_done(i + 1);
    }
    drop(views_done);
    let video_frames = match &options.video {
        Some((video, frames)) => {
            let camera = views[0].1.pinhole();
            let keys: Vec<Pose> = views.iter().map(|v| v.2).collect();
            let path = fly_through(&keys, *frames);
            let mut frames_done = super::tenths("fly-through", "frames", path.len(), &mut *log);
            write_video(
                ctx,
                &rast,
                &gpu_splats,
                &camera,
                &path,
                video,
                &mut frames_done,
            )
            .map_err(fail)?;
            Some(path.len())
        }
        None => None,
    };
    Ok(RenderedViews {
        views: views.len(),
        splats: host.len(),
        video_frames,
    })
}

/// The file a view named `name` renders to: its name with a `.png`
/// extension, folders kept (a rig's `cam0/0001.jpg` and `cam1/0001.jpg` are
/// two views, not one written twice); a name that is absolute or climbs out
/// of the folder keeps only its file name.
fn view_file(name: &str) -> String {
    let rel = Path::new(name).with_extension("png");
    let rel = rel.to_string_lossy();
    if crate::fileio::safe_relative(&rel) {
        return rel.into_owned();
    }
    Path::new(name)
        .file_name()
        .map(|f| {
            Path::new(f)
                .with_extension("png")
                .to_string_lossy()
                .into_owned()
        })
        .unwrap_or_else(|| "view.png".to_string())
}
