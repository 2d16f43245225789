//! Videos of splats along a camera path ([`super::path`]), encoded by
//! ffmpeg (H.264, 30 fps) reading raw frames from a pipe.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use super::{Rasterizer, SplatCamera, Splats};
use crate::geometry::{Camera, Pose};
use crate::gpu::{GpuContext, GpuError};

/// Writing a video failed.
#[derive(Debug, thiserror::Error)]
pub enum VideoError {
    /// A frame could not be rendered.
    #[error(transparent)]
    Gpu(#[from] GpuError),
    /// ffmpeg is missing, refused the output, or stopped; the message
    /// carries what it said.
    #[error("{0}")]
    Ffmpeg(String),
}

/// Renders `path` through `camera` and encodes it with ffmpeg into `video`,
/// written under a temporary name and renamed when complete; on any failure
/// the partial file is removed. The video's folder is checked before the
/// first frame is rendered, and ffmpeg stopping early (no H.264 encoder, a
/// full disk) is reported with ffmpeg's own words, not as a broken pipe.
/// `progress` gets the number of frames written after each one.
pub fn write_video(
    ctx: &GpuContext,
    rast: &Rasterizer,
    splats: &Splats,
    camera: &Camera,
    path: &[Pose],
    video: &Path,
    progress: &mut dyn FnMut(usize),
) -> Result<(), VideoError> {
    let folder = match video.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    if !folder.is_dir() {
        return Err(VideoError::Ffmpeg(format!(
            "{}: the video's folder {} does not exist: create it or name another file",
            video.display(),
            folder.display()
        )));
    }
    // H.264 in yuv420p needs even sizes.
    let (w, h) = (camera.width & !1, camera.height & !1);
    if w == 0 || h == 0 {
        return Err(VideoError::Ffmpeg(format!(
            "{}: a {}x{} camera is too small for a video",
            video.display(),
            camera.width,
            camera.height
        )));
    }
    let mut tmp = video.as_os_str().to_owned();
    tmp.push(format!(".partial{}.mp4", std::process::id()));
    let tmp = PathBuf::from(tmp);
    let mut child = Command::new("ffmpeg")
        .args([
            "-y",
            "-loglevel",
            "error",
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgb24",
            "-s",
        ])
        .arg(format!("{w}x{h}"))
        .args([
            "-r", "30", "-i", "-", "-c:v", "libx264", "-pix_fmt", "yuv420p", "-f", "mp4",
        ])
        .arg(&tmp)
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| {
            VideoError::Ffmpeg(format!(
                "{}: the video needs ffmpeg on the PATH ({e}): install it (apt-get install \
                 ffmpeg), or leave the video out",
                video.display()
            ))
        })?;
    // ffmpeg's stderr is drained on its own thread, so a chatty ffmpeg
    // never blocks on a full pipe while this one writes frames.
    let mut stderr = child.stderr.take().expect("piped stderr");
    let said = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = stderr.read_to_string(&mut s);
        s
    });
    let mut stdin = child.stdin.take().expect("piped stdin");
    let mut written = Ok(());
    for (i, pose) in path.iter().enumerate() {
        let img = match rast.render_image(ctx, splats, &SplatCamera::from_camera(camera, pose)) {
            Ok((_, img)) => img,
            Err(e) => {
                drop(stdin);
                let _ = child.kill();
                let _ = child.wait();
                let _ = std::fs::remove_file(&tmp);
                return Err(e.into());
            }
        };
        let cropped = image::imageops::crop_imm(&img, 0, 0, w, h).to_image();
        // A write that fails means ffmpeg stopped reading: its exit status
        // and stderr below say why.
        written = stdin.write_all(cropped.as_raw());
        if written.is_err() {
            break;
        }
        progress(i + 1);
    }
    drop(stdin);
    let status = child.wait();
    let said = said.join().unwrap_or_default();
    let failed = match (&status, &written) {
        (Ok(s), Ok(())) if s.success() => None,
        (Ok(s), _) => Some(format!("ffmpeg stopped ({s})")),
        (Err(e), _) => Some(format!("waiting for ffmpeg: {e}")),
    };
    if let Some(why) = failed {
        let _ = std::fs::remove_file(&tmp);
        let said = said.trim();
        return Err(VideoError::Ffmpeg(format!(
            "{}: {why}{}",
            video.display(),
            if said.is_empty() {
                String::new()
            } else {
                format!(": {}", said.replace('\n', "; "))
            }
        )));
    }
    std::fs::rename(&tmp, video).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        VideoError::Ffmpeg(format!(
            "{}: renaming the finished video: {e}",
            video.display()
        ))
    })
}
