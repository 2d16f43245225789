//! Frame sources: a folder of images in natural order, or a video decoded by
//! the `ffmpeg`/`ffprobe` executables, behind one interface with frame
//! selection (stride, range, maximum count) and resizing.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};

use image::RgbImage;
use thiserror::Error;

mod names;
mod video;
pub use names::{natural_cmp, output_stems};
pub use video::{probe, VideoInfo, VideoTools};

/// Problems opening a source or decoding a frame, naming the file.
#[derive(Debug, Error)]
pub enum FrameError {
    /// A file or folder could not be read.
    #[error("{path}: {error}")]
    Io {
        /// File or folder.
        path: PathBuf,
        /// OS error.
        error: std::io::Error,
    },
    /// An image file could not be decoded.
    #[error("{path}: cannot decode image: {msg}")]
    Decode {
        /// Image file.
        path: PathBuf,
        /// Decoder message.
        msg: String,
    },
    /// A frame's size differs from the first frame's.
    #[error("{path}: frame is {got:?} pixels but the first frame ({first}) is {expected:?}")]
    SizeMismatch {
        /// The offending frame.
        path: PathBuf,
        /// Its width and height.
        got: (u32, u32),
        /// The first frame's width and height.
        expected: (u32, u32),
        /// The first frame.
        first: PathBuf,
    },
    /// A video ends (is damaged) before the frames its container lists.
    #[error("{video}: the video is damaged after frame {decoded} of the {listed} its container lists (ffmpeg: {why}); give --truncated-ok to use the {decoded} frames before the damage")]
    Truncated {
        /// The video.
        video: PathBuf,
        /// Frames decoded before the damage.
        decoded: usize,
        /// Frames (packets) the container lists.
        listed: usize,
        /// What ffmpeg said.
        why: String,
    },
    /// The folder holds no png/jpg/jpeg image, or the selection is empty.
    #[error("{path}: no frames ({why})")]
    NoFrames {
        /// Folder or video.
        path: PathBuf,
        /// Why.
        why: String,
    },
    /// `ffmpeg` or `ffprobe` is not installed (or not at the configured path).
    #[error("cannot run '{exe}' to decode {video}: {error}; install ffmpeg (e.g. `apt-get install ffmpeg`) or pass a folder of frames instead")]
    MissingTool {
        /// The executable that could not be started.
        exe: PathBuf,
        /// The video.
        video: PathBuf,
        /// OS error.
        error: std::io::Error,
    },
    /// `ffprobe` or `ffmpeg` ran but failed or said something unexpected.
    #[error("{video}: {msg}")]
    Video {
        /// The video.
        video: PathBuf,
        /// What went wrong (with the tool's stderr where there is one).
        msg: String,
    },
    /// The options are inconsistent.
    #[error("frame options: {0}")]
    Options(String),
}

/// How frames are resized after decoding (bilinear filter).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Resize {
    /// Scale so the longer side is at most this many pixels (never upscales).
    MaxSide(u32),
    /// Exactly this width and height.
    Exact(u32, u32),
}

impl Resize {
    /// The output size for an input of `width x height`.
    pub fn target(&self, width: u32, height: u32) -> (u32, u32) {
        match *self {
            Resize::Exact(w, h) => (w, h),
            Resize::MaxSide(m) => {
                let long = width.max(height);
                if long <= m {
                    (width, height)
                } else {
                    let s = m as f64 / long as f64;
                    (
                        ((width as f64 * s).round() as u32).max(1),
                        ((height as f64 * s).round() as u32).max(1),
                    )
                }
            }
        }
    }
}

/// Which frames to take and how to deliver them.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FrameOptions {
    /// Take every `stride`-th frame (1 = all).
    pub stride: usize,
    /// First frame index (in source order) to consider.
    pub start: usize,
    /// One past the last frame index to consider (`None`: to the end).
    pub end: Option<usize>,
    /// At most this many frames in total.
    pub max_frames: Option<usize>,
    /// Resize after decoding.
    pub resize: Option<Resize>,
    /// A video damaged part way ends at its last decodable frame (with a
    /// warning) instead of failing.
    pub truncated_ok: bool,
}

impl Default for FrameOptions {
    fn default() -> Self {
        Self {
            stride: 1,
            start: 0,
            end: None,
            max_frames: None,
            resize: None,
            truncated_ok: false,
        }
    }
}

impl FrameOptions {
    /// The source indices selected out of `count` frames.
    pub fn select(&self, count: usize) -> Result<Vec<usize>, FrameError> {
        if self.stride == 0 {
            return Err(FrameError::Options("stride must be at least 1".into()));
        }
        if self.max_frames == Some(0) {
            return Err(FrameError::Options(
                "--max-frames must be at least 1 (leave it out for every frame)".into(),
            ));
        }
        let end = self.end.unwrap_or(count).min(count);
        if let Some(e) = self.end {
            if e <= self.start {
                return Err(FrameError::Options(format!(
                    "empty range {}..{e}",
                    self.start
                )));
            }
        }
        Ok((self.start..end)
            .step_by(self.stride)
            .take(self.max_frames.unwrap_or(usize::MAX))
            .collect())
    }
}

/// One decoded frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Which frame this is.
    pub id: FrameId,
    /// The pixels.
    pub image: RgbImage,
}

/// A frame's identity: its place in the source and the stem its outputs are
/// named after.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct FrameId {
    /// Index in source order (before stride/range selection).
    pub index: usize,
    /// The image's file stem for a folder (`frame_2` for `frame_2.png`),
    /// `frame_000012` for frame 12 of a video.
    pub stem: String,
}

impl FrameId {
    /// The id of video frame `index`.
    pub fn numbered(index: usize) -> Self {
        Self {
            index,
            stem: format!("frame_{index:06}"),
        }
    }
}

/// Decodes an image file (its format told by its bytes) as RGB, turned
/// upright as its EXIF orientation says: phones store a portrait photo as
/// landscape pixels with an orientation tag, which every viewer applies, so
/// a frame read as stored would be sideways (or mirrored) against the
/// user's other frames and intrinsics.
pub fn decode_upright(path: &Path) -> Result<RgbImage, FrameError> {
    use image::ImageDecoder;
    let io = |error| FrameError::Io {
        path: path.to_path_buf(),
        error,
    };
    let bad = |e: image::ImageError| FrameError::Decode {
        path: path.to_path_buf(),
        msg: e.to_string(),
    };
    let mut decoder = image::ImageReader::open(path)
        .map_err(io)?
        .with_guessed_format()
        .map_err(io)?
        .into_decoder()
        .map_err(bad)?;
    // A damaged EXIF block is not a damaged image: read it as stored.
    let orientation = decoder
        .orientation()
        .unwrap_or(image::metadata::Orientation::NoTransforms);
    let mut image = image::DynamicImage::from_decoder(decoder).map_err(bad)?;
    image.apply_orientation(orientation);
    Ok(image.into_rgb8())
}

/// Whether a path names an image the frame sources read (png, jpg, jpeg; any case).
pub fn is_image(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
}

/// Where frames come from.
#[derive(Clone, Debug, PartialEq)]
pub enum FrameSource {
    /// Image files of a folder, in natural order.
    Folder {
        /// The folder.
        dir: PathBuf,
        /// Its images, sorted naturally.
        files: Vec<PathBuf>,
    },
    /// A video file.
    Video {
        /// The video.
        path: PathBuf,
        /// Its stream properties.
        info: VideoInfo,
        /// The decoder executables.
        tools: VideoTools,
    },
}

impl FrameSource {
    /// A folder of images, or a video file (decoded with `tools`).
    pub fn open(path: impl AsRef<Path>, tools: &VideoTools) -> Result<Self, FrameError> {
        let path = path.as_ref();
        let meta = std::fs::metadata(path).map_err(|error| FrameError::Io {
            path: path.to_path_buf(),
            error,
        })?;
        if meta.is_dir() {
            Self::folder(path)
        } else {
            Self::video(path, tools)
        }
    }

    /// The png/jpg/jpeg files (any case) of `dir`, in natural order.
    pub fn folder(dir: impl AsRef<Path>) -> Result<Self, FrameError> {
        let dir = dir.as_ref();
        let io = |error| FrameError::Io {
            path: dir.to_path_buf(),
            error,
        };
        let mut files = Vec::new();
        for entry in std::fs::read_dir(dir).map_err(io)? {
            let p = entry.map_err(io)?.path();
            if is_image(&p) && p.is_file() {
                files.push(p);
            }
        }
        if files.is_empty() {
            return Err(FrameError::NoFrames {
                path: dir.to_path_buf(),
                why: "no .png, .jpg or .jpeg file".into(),
            });
        }
        files.sort_by(|a, b| {
            let name = |p: &Path| {
                p.file_name()
                    .unwrap_or_default()
                    .to_string_lossy()
                    .into_owned()
            };
            natural_cmp(&name(a), &name(b))
        });
        Ok(FrameSource::Folder {
            dir: dir.to_path_buf(),
            files,
        })
    }

    /// A video file, probed with `ffprobe`.
    pub fn video(path: impl AsRef<Path>, tools: &VideoTools) -> Result<Self, FrameError> {
        let path = path.as_ref();
        let info = probe(path, tools)?;
        Ok(FrameSource::Video {
            path: path.to_path_buf(),
            info,
            tools: tools.clone(),
        })
    }

    /// Number of frames in the source (before selection).
    pub fn len(&self) -> usize {
        match self {
            FrameSource::Folder { files, .. } => files.len(),
            FrameSource::Video { info, .. } => info.frames,
        }
    }

    /// Whether the source has no frames.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The selected frames, decoded one at a time in order.
    pub fn frames(&self, options: &FrameOptions) -> Result<Frames, FrameError> {
        let selected = options.select(self.len())?;
        if selected.is_empty() {
            let path = match self {
                FrameSource::Folder { dir, .. } => dir,
                FrameSource::Video { path, .. } => path,
            };
            return Err(FrameError::NoFrames {
                path: path.clone(),
                why: format!("the selection {options:?} is empty"),
            });
        }
        let decoder = match self {
            FrameSource::Folder { files, .. } => Decoder::Folder {
                stems: output_stems(files),
                files: files.clone(),
                first: None,
            },
            FrameSource::Video { path, info, tools } => {
                let mut child = Command::new(&tools.ffmpeg)
                    .args(["-v", "error", "-nostdin", "-i"])
                    .arg(path)
                    .args(["-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
                    .stdin(Stdio::null())
                    .stdout(Stdio::piped())
                    .stderr(Stdio::piped())
                    .spawn()
                    .map_err(|error| FrameError::MissingTool {
                        exe: tools.ffmpeg.clone(),
                        video: path.clone(),
                        error,
                    })?;
                let stdout = child.stdout.take().expect("stdout is piped");
                Decoder::Video {
                    path: path.clone(),
                    info: *info,
                    child,
                    stdout,
                    next: 0,
                }
            }
        };
        Ok(Frames {
            selected: selected.into_iter(),
            resize: options.resize,
            truncated_ok: options.truncated_ok,
            decoder,
        })
    }
}

/// Iterator over selected frames (see [`FrameSource::frames`]).
pub struct Frames {
    selected: std::vec::IntoIter<usize>,
    resize: Option<Resize>,
    truncated_ok: bool,
    decoder: Decoder,
}

enum Decoder {
    Folder {
        files: Vec<PathBuf>,
        stems: Vec<String>,
        first: Option<(PathBuf, (u32, u32))>,
    },
    Video {
        path: PathBuf,
        info: VideoInfo,
        child: Child,
        stdout: ChildStdout,
        next: usize,
    },
}

impl Decoder {
    fn decode(&mut self, index: usize) -> Result<Frame, FrameError> {
        match self {
            Decoder::Folder {
                files,
                stems,
                first,
            } => {
                let path = &files[index];
                let image = decode_upright(path)?;
                let size = image.dimensions();
                match first {
                    None => *first = Some((path.clone(), size)),
                    Some((first_path, expected)) if *expected != size => {
                        return Err(FrameError::SizeMismatch {
                            path: path.clone(),
                            got: size,
                            expected: *expected,
                            first: first_path.clone(),
                        })
                    }
                    Some(_) => {}
                }
                Ok(Frame {
                    id: FrameId {
                        index,
                        stem: stems[index].clone(),
                    },
                    image,
                })
            }
            Decoder::Video {
                path,
                info,
                child,
                stdout,
                next,
            } => {
                let mut buf = vec![0u8; info.width as usize * info.height as usize * 3];
                while *next <= index {
                    if let Err(e) = stdout.read_exact(&mut buf) {
                        let mut stderr = String::new();
                        if let Some(mut s) = child.stderr.take() {
                            let _ = s.read_to_string(&mut stderr);
                        }
                        let why = match stderr.trim() {
                            "" => e.to_string(),
                            said => said.replace('\n', "; "),
                        };
                        if *next == 0 {
                            return Err(FrameError::Video {
                                video: path.clone(),
                                msg: format!("ffmpeg decoded no frame of it ({why})"),
                            });
                        }
                        return Err(FrameError::Truncated {
                            video: path.clone(),
                            decoded: *next,
                            listed: info.frames,
                            why,
                        });
                    }
                    *next += 1;
                }
                Ok(Frame {
                    id: FrameId::numbered(index),
                    image: RgbImage::from_raw(info.width, info.height, buf)
                        .expect("buffer has width*height*3 bytes"),
                })
            }
        }
    }
}

impl Iterator for Frames {
    type Item = Result<Frame, FrameError>;

    fn next(&mut self) -> Option<Self::Item> {
        let index = self.selected.next()?;
        let frame = self.decoder.decode(index).map(|mut f| {
            if let Some(r) = self.resize {
                let (w, h) = r.target(f.image.width(), f.image.height());
                if (w, h) != f.image.dimensions() {
                    f.image = image::imageops::resize(
                        &f.image,
                        w,
                        h,
                        image::imageops::FilterType::Triangle,
                    );
                }
            }
            f
        });
        if frame.is_err() {
            // No frame after a failed one: the caller sees the error and the end.
            self.selected = Vec::new().into_iter();
        }
        match frame {
            Err(FrameError::Truncated {
                video,
                decoded,
                listed,
                why,
            }) if self.truncated_ok && decoded > 0 => {
                log::warn!(
                    "{}: damaged after frame {decoded} of {listed} ({why}): using the {decoded} \
                     frames before it",
                    video.display()
                );
                None
            }
            other => Some(other),
        }
    }
}

impl Drop for Frames {
    fn drop(&mut self) {
        if let Decoder::Video { child, .. } = &mut self.decoder {
            // ffmpeg may still be writing frames nobody will read.
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}
