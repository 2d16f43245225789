//! What a video is, as `ffprobe` reports it, and where the tools are: the
//! size frames decode at (rotation applied), frame rate and count.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use super::FrameError;

/// Paths of the video tools (defaults: `ffmpeg` and `ffprobe` on `PATH`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct VideoTools {
    /// The `ffmpeg` executable.
    pub ffmpeg: PathBuf,
    /// The `ffprobe` executable.
    pub ffprobe: PathBuf,
}

impl Default for VideoTools {
    fn default() -> Self {
        Self {
            ffmpeg: "ffmpeg".into(),
            ffprobe: "ffprobe".into(),
        }
    }
}

/// What `ffprobe` reports about a video's first stream.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VideoInfo {
    /// Width in pixels, as the frames are shown (and decoded: ffmpeg applies
    /// the stream's rotation).
    pub width: u32,
    /// Height in pixels, as shown.
    pub height: u32,
    /// The stream's display rotation in degrees (phones store portrait video
    /// as landscape with a 90° tag); `width` and `height` already include it.
    pub rotation: i32,
    /// Frames per second.
    pub fps: f64,
    /// Number of frames.
    pub frames: usize,
}

/// Asks `ffprobe` for the first video stream's size, rotation, frame rate
/// and frame count. ffprobe's `width` and `height` are the coded size, but
/// ffmpeg decodes a rotated stream rotated, so a quarter turn swaps them:
/// the size returned is the decoded frames' (reading a portrait phone video
/// with the coded size would mis-stride every row).
pub fn probe(video: &Path, tools: &VideoTools) -> Result<VideoInfo, FrameError> {
    let out = Command::new(&tools.ffprobe)
        .args([
            "-v",
            "error",
            "-select_streams",
            "v:0",
            "-count_packets",
            "-show_entries",
            "stream=width,height,r_frame_rate,nb_read_packets:stream_side_data=rotation:stream_tags=rotate",
            "-of",
            "default=noprint_wrappers=1",
        ])
        .arg(video)
        .stdin(Stdio::null())
        .output()
        .map_err(|error| FrameError::MissingTool {
            exe: tools.ffprobe.clone(),
            video: video.to_path_buf(),
            error,
        })?;
    let err = |msg: String| FrameError::Video {
        video: video.to_path_buf(),
        msg,
    };
    if !out.status.success() {
        return Err(err(format!(
            "ffprobe failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        )));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let field = |key: &str| -> Result<&str, FrameError> {
        text.lines()
            .find_map(|l| l.trim().strip_prefix(key)?.strip_prefix('='))
            .ok_or_else(|| {
                err(format!(
                    "ffprobe reported no {key} (is there a video stream?)"
                ))
            })
    };
    let int = |key: &str| -> Result<u64, FrameError> {
        let v = field(key)?;
        v.parse()
            .map_err(|_| err(format!("ffprobe {key}='{v}' is not a whole number")))
    };
    let rate = field("r_frame_rate")?;
    let fps = match rate.split_once('/') {
        Some((n, d)) => n
            .parse::<f64>()
            .ok()
            .zip(d.parse::<f64>().ok())
            .map(|(n, d)| n / d),
        None => rate.parse().ok(),
    }
    .filter(|f| f.is_finite() && *f > 0.0)
    .ok_or_else(|| err(format!("ffprobe r_frame_rate='{rate}' is not a rate")))?;
    let (width, height) = (int("width")?, int("height")?);
    if width == 0 || height == 0 || width > 1 << 15 || height > 1 << 15 {
        return Err(err(format!("unusable frame size {width}x{height}")));
    }
    // The display matrix's rotation (side data, ffmpeg 5 and later), else
    // the older `rotate` tag.
    let rotation = ["rotation", "TAG:rotate"]
        .iter()
        .find_map(|k| field(k).ok())
        .map(|v| {
            v.trim()
                .parse::<f64>()
                .map_err(|_| err(format!("ffprobe rotation='{v}' is not a number of degrees")))
        })
        .transpose()?
        .map_or(0, |r| r.round() as i32);
    let quarter = rotation.rem_euclid(180) == 90;
    let (width, height) = if quarter {
        (height, width)
    } else {
        (width, height)
    };
    Ok(VideoInfo {
        width: width as u32,
        height: height as u32,
        rotation,
        fps,
        frames: int("nb_read_packets")? as usize,
    })
}
