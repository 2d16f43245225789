//! The run's input: a TUM RGB-D folder, a KITTI odometry sequence, a folder
//! of frames or a video, opened into frames with their output stems and
//! timestamps, the camera, and what the input holds besides the frames
//! (sensor depth; ground truth, used only for the report).
//!
//! Frames stay on disk: each is an image file, read when a stage needs it
//! (a video's frames are decoded once into the run's `stages/frames/`), so
//! host memory holds what a stage works on, such as one chunk of frames
//! being tracked, and not the whole video.

use std::path::{Path, PathBuf};
use std::str::FromStr;

use image::RgbImage;

use super::PipelineError;
use crate::datasets::kitti::{KittiCamera, KittiSequence};
use crate::datasets::TumDataset;
use crate::fileio::write_png;
use crate::frames::{FrameOptions, FrameSource, VideoTools};
use crate::geometry::camera::Distortion;
use crate::geometry::{Camera, Trajectory};
use crate::seeded::fnv1a_bytes;

/// What kind of input a run reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputKind {
    /// A TUM RGB-D folder (`rgb.txt`, optionally `depth.txt`,
    /// `calibration.txt`, `groundtruth.txt`); `splatting-tapir synth` writes one.
    Tum,
    /// A KITTI odometry sequence folder (`sequences/NN` with `calib.txt`).
    Kitti,
    /// A folder of images, in natural order.
    Frames,
    /// A video file (decoded with ffmpeg).
    Video,
}

impl InputKind {
    /// The kind in words, for logs and the report.
    pub fn name(self) -> &'static str {
        match self {
            InputKind::Tum => "TUM RGB-D folder",
            InputKind::Kitti => "KITTI sequence",
            InputKind::Frames => "folder of frames",
            InputKind::Video => "video",
        }
    }
}

/// Pinhole intrinsics with optional OpenCV distortion, as `--intrinsics`
/// gives them: `fx,fy,cx,cy[,k1,k2,p1,p2[,k3]]` in pixels of the input
/// frames (pixel centres at integers, as OpenCV).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    /// Focal lengths and principal point.
    pub fx: f64,
    /// Vertical focal length.
    pub fy: f64,
    /// Principal point, column.
    pub cx: f64,
    /// Principal point, row.
    pub cy: f64,
    /// Lens distortion (zero when not given).
    pub distortion: Distortion,
}

impl Intrinsics {
    /// The camera of `width x height` frames.
    pub fn camera(&self, width: u32, height: u32) -> Camera {
        Camera {
            width,
            height,
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
            distortion: self.distortion,
        }
    }
}

impl FromStr for Intrinsics {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let v: Vec<f64> = s
            .split(',')
            .map(|x| {
                x.trim()
                    .parse::<f64>()
                    .map_err(|_| format!("'{x}' is not a number"))
            })
            .collect::<Result<_, _>>()?;
        if ![4, 8, 9].contains(&v.len()) {
            return Err(format!(
                "{} values; expected fx,fy,cx,cy or fx,fy,cx,cy,k1,k2,p1,p2[,k3]",
                v.len()
            ));
        }
        if v.iter().any(|x| !x.is_finite()) || v[0] <= 0.0 || v[1] <= 0.0 {
            return Err("focal lengths must be positive and every value finite".into());
        }
        if v[0] < 1.0 || v[1] < 1.0 {
            return Err(format!(
                "focal lengths {} and {} are below one pixel: give them in pixels of the frames \
                 (not normalised by the image size)",
                v[0], v[1]
            ));
        }
        Ok(Self {
            fx: v[0],
            fy: v[1],
            cx: v[2],
            cy: v[3],
            distortion: Distortion::from_coefficients(&v[4..]),
        })
    }
}

/// How the input is read.
#[derive(Clone, Debug, PartialEq)]
pub struct InputOptions {
    /// Frames used at most, from the first (all when `None`).
    pub max_frames: Option<usize>,
    /// Intrinsics that override the dataset's (and the guess).
    pub intrinsics: Option<Intrinsics>,
    /// Frame rate of a folder of frames, for the trajectory's timestamps
    /// (a video's own rate is used; datasets have timestamps).
    pub fps: f64,
    /// A video damaged part way is used up to its last decodable frame.
    pub truncated_ok: bool,
    /// A folder of frames of slightly different sizes (within 10 % of each
    /// other: photos undistorted one by one, as COLMAP's undistorter
    /// writes them) is cut to the size they share, each frame about its
    /// centre; otherwise such a folder is refused.
    pub crop_to_common: bool,
}

impl Default for InputOptions {
    fn default() -> Self {
        Self {
            max_frames: None,
            intrinsics: None,
            fps: 30.0,
            truncated_ok: false,
            crop_to_common: false,
        }
    }
}

/// An opened input: every frame checked, in order, and read again from its
/// file when needed ([`RunInput::frame`]).
pub struct RunInput {
    /// The path given.
    pub root: PathBuf,
    /// What it is.
    pub kind: InputKind,
    /// Each frame's image file (for a video, its frame decoded into the
    /// run's `stages/frames/`).
    files: Vec<PathBuf>,
    /// Width and height of every frame.
    size: (u32, u32),
    /// Frames larger than [`RunInput::size`] are cut to it about their
    /// centre ([`InputOptions::crop_to_common`]).
    crop: bool,
    /// Each frame's output stem (its file stem; `frame_000012` for video frames).
    pub stems: Vec<String>,
    /// Each frame's timestamp in seconds (the dataset's, or index / fps).
    pub timestamps: Vec<f64>,
    /// The camera of the frames.
    pub camera: Camera,
    /// Where the intrinsics came from (`calibration.txt`, `calib.txt`,
    /// `--intrinsics`, or [`GUESSED`]).
    pub intrinsics_from: &'static str,
    /// Ground truth of the input, if it has one (the report's only use).
    pub groundtruth: Option<Trajectory>,
    /// FNV-1a of every frame's pixels: what the tracks and depth stages are
    /// keyed by, so any change to a frame re-runs them.
    pub frames_hash: u64,
    tum: Option<TumDataset>,
}

/// [`RunInput::intrinsics_from`] of a camera nothing told.
pub const GUESSED: &str = "guessed";

impl RunInput {
    /// Opens `path` (see [`InputKind`] for what it may be), decoding every
    /// frame once to check it and hash it; a video's frames are written to
    /// `frames_dir` as PNGs, the other inputs' are read from their own files.
    pub fn open(
        path: &Path,
        options: &InputOptions,
        frames_dir: &Path,
    ) -> Result<Self, PipelineError> {
        let e = |msg: String| PipelineError {
            stage: "input",
            msg,
        };
        if !path.exists() {
            return Err(e(format!(
                "{} does not exist: give a video, a folder of frames, a TUM RGB-D folder or a \
                 KITTI sequence folder",
                path.display()
            )));
        }
        let limit = options.max_frames.unwrap_or(usize::MAX);
        if limit == 0 {
            return Err(e("--max-frames 0: at least two frames are needed".into()));
        }
        let mut input = if path.join("rgb.txt").is_file() {
            let data = TumDataset::open(path).map_err(|x| e(x.to_string()))?;
            let n = limit.min(data.frames.len());
            let files = data.frames[..n].iter().map(|f| f.rgb.clone()).collect();
            let stems = data.frames[..n].iter().map(|f| stem_of(&f.rgb)).collect();
            let has_calibration = path.join("calibration.txt").is_file();
            Self {
                root: path.to_path_buf(),
                kind: InputKind::Tum,
                files,
                size: (0, 0),
                crop: false,
                stems,
                timestamps: data.frames[..n].iter().map(|f| f.timestamp).collect(),
                camera: data.camera,
                intrinsics_from: if has_calibration {
                    "calibration.txt"
                } else {
                    "the TUM camera the folder names (or ROS's default)"
                },
                groundtruth: data.groundtruth.clone(),
                frames_hash: 0,
                tum: Some(data),
            }
        } else if path.join("calib.txt").is_file()
            && (path.join("image_2").is_dir() || path.join("image_0").is_dir())
        {
            let (root, sequence) = match (
                path.parent().and_then(Path::parent),
                path.file_name().and_then(|n| n.to_str()),
            ) {
                (Some(r), Some(s)) => (r, s),
                _ => {
                    return Err(e(format!(
                        "{}: a KITTI sequence is read as <root>/sequences/NN",
                        path.display()
                    )))
                }
            };
            let pair = if path.join("image_2").is_dir() {
                KittiCamera::Color
            } else {
                KittiCamera::Gray
            };
            let seq = KittiSequence::open(root, sequence, pair).map_err(|x| e(x.to_string()))?;
            let n = limit.min(seq.images.len());
            // KITTI's odometry sequences are recorded at 10 Hz.
            let timestamps = match &seq.times {
                Some(t) => t[..n].to_vec(),
                None => (0..n).map(|i| i as f64 / 10.0).collect(),
            };
            let groundtruth = seq.poses.clone().map(|mut g| {
                g.timestamps = timestamps.clone();
                g.poses.truncate(n);
                g
            });
            Self {
                root: path.to_path_buf(),
                kind: InputKind::Kitti,
                stems: seq.images[..n].iter().map(|p| stem_of(p)).collect(),
                files: seq.images[..n].to_vec(),
                size: (0, 0),
                crop: false,
                timestamps,
                camera: seq.camera,
                intrinsics_from: "calib.txt",
                groundtruth,
                frames_hash: 0,
                tum: None,
            }
        } else {
            let source =
                FrameSource::open(path, &VideoTools::default()).map_err(|x| e(x.to_string()))?;
            let (kind, fps) = match &source {
                FrameSource::Video { info, .. } => (InputKind::Video, info.fps),
                FrameSource::Folder { .. } => (InputKind::Frames, options.fps),
            };
            if !(fps.is_finite() && fps > 0.0) {
                return Err(e(match kind {
                    InputKind::Video => format!(
                        "{}: the video reports a frame rate of {fps}: re-encode it, or extract \
                         its frames into a folder and give --fps",
                        path.display()
                    ),
                    _ => format!("--fps {fps}: the frame rate must be a finite number above 0"),
                }));
            }
            let selection = FrameOptions {
                max_frames: options.max_frames,
                truncated_ok: options.truncated_ok,
                ..FrameOptions::default()
            };
            let (mut files, mut stems, mut size) = (Vec::new(), Vec::new(), None);
            match &source {
                FrameSource::Folder { files: all, .. } => {
                    let n = limit.min(all.len());
                    files = all[..n].to_vec();
                    stems = crate::frames::output_stems(&files);
                }
                FrameSource::Video { .. } => {
                    std::fs::create_dir_all(frames_dir)
                        .map_err(|x| e(format!("{}: {x}", frames_dir.display())))?;
                    for f in source.frames(&selection).map_err(|x| e(x.to_string()))? {
                        let f = f.map_err(|x| e(x.to_string()))?;
                        let file = frames_dir.join(format!("{}.png", f.id.stem));
                        write_png(&file, &f.image).map_err(|x| e(x.to_string()))?;
                        size.get_or_insert(f.image.dimensions());
                        stems.push(f.id.stem);
                        files.push(file);
                    }
                }
            }
            let (w, h) = match (size, files.first()) {
                (Some(s), _) => s,
                (None, Some(first)) => read_frame(first)?.dimensions(),
                (None, None) => return Err(e(format!("{}: no frames", path.display()))),
            };
            Self {
                root: path.to_path_buf(),
                kind,
                timestamps: (0..files.len()).map(|i| i as f64 / fps).collect(),
                files,
                size: (w, h),
                crop: false,
                stems,
                // Guessed (with a warning below, once the frames' size is
                // known) when no --intrinsics replaces it.
                camera: Camera::guess(w, h),
                intrinsics_from: GUESSED,
                groundtruth: None,
                frames_hash: 0,
                tum: None,
            }
        };
        if input.files.len() < 2 {
            return Err(e(format!(
                "{}: {} frame(s); poses need at least two",
                path.display(),
                input.files.len()
            )));
        }
        // One pass over the frames, one at a time: each decodes, has the
        // first one's size (or, cropped, a size near it), and goes into the
        // hash the stages are keyed by.
        let mut hash = Vec::with_capacity(8 * input.files.len());
        let mut sizes = Vec::with_capacity(input.files.len());
        for file in &input.files {
            let f = read_frame(file)?;
            sizes.push(f.dimensions());
            hash.extend(fnv1a_bytes(f.as_raw()).to_le_bytes());
        }
        let (w, h) = sizes[0];
        input.size = (w, h);
        if let Some(i) = sizes.iter().position(|&s| s != (w, h)) {
            let common = (
                sizes.iter().map(|s| s.0).min().unwrap_or(w),
                sizes.iter().map(|s| s.1).min().unwrap_or(h),
            );
            let near = sizes
                .iter()
                .all(|s| s.0 * 10 <= common.0 * 11 && s.1 * 10 <= common.1 * 11);
            let (fw, fh) = sizes[i];
            if !(options.crop_to_common && input.kind == InputKind::Frames && near) {
                let hint = if input.kind != InputKind::Frames {
                    ""
                } else if near {
                    " (--crop-to-common cuts them to the size they share, each about its centre)"
                } else {
                    " (their sizes differ by more than 10 %: resize or rotate them to one size)"
                };
                return Err(e(format!(
                    "frame {i} ({}) is {fw}x{fh}, frame 0 is {w}x{h}: every frame must have one \
                     size{hint}",
                    input.stems[i]
                )));
            }
            input.size = common;
            input.crop = true;
            // The crop is part of what every frame is.
            hash.extend(common.0.to_le_bytes());
            hash.extend(common.1.to_le_bytes());
            input.camera = Camera::guess(common.0, common.1);
        }
        input.frames_hash = fnv1a_bytes(&hash);
        if let Some(k) = options.intrinsics {
            input.camera = k.camera(input.size.0, input.size.1);
            input.intrinsics_from = "--intrinsics";
        } else if input.intrinsics_guessed() {
            log::warn!(
                "{} (--intrinsics fx,fy,cx,cy gives them)",
                input.camera.guess_warning()
            );
        }
        Ok(input)
    }

    /// Frames.
    pub fn len(&self) -> usize {
        self.files.len()
    }

    /// Never true (an input has at least two frames).
    pub fn is_empty(&self) -> bool {
        self.files.is_empty()
    }

    /// Width and height of the frames.
    pub fn size(&self) -> (u32, u32) {
        self.size
    }

    /// Frame `i`, read from its file.
    pub fn frame(&self, i: usize) -> Result<RgbImage, PipelineError> {
        let f = read_frame(&self.files[i])?;
        let (w, h) = self.size;
        if !self.crop || f.dimensions() == (w, h) {
            return Ok(f);
        }
        let (x, y) = ((f.width() - w) / 2, (f.height() - h) / 2);
        Ok(image::imageops::crop_imm(&f, x, y, w, h).to_image())
    }

    /// Frames `range`, read from their files.
    pub fn frames(&self, range: std::ops::Range<usize>) -> Result<Vec<RgbImage>, PipelineError> {
        range.map(|i| self.frame(i)).collect()
    }

    /// Whether nothing told the intrinsics: [`Camera::guess`]'s, which a
    /// depth source may refine.
    pub fn intrinsics_guessed(&self) -> bool {
        self.intrinsics_from == GUESSED
    }

    /// Whether the input has a depth sensor's maps (a TUM folder with `depth.txt`).
    pub fn has_sensor_depth(&self) -> bool {
        self.tum
            .as_ref()
            .is_some_and(|d| d.frames.iter().any(|f| f.depth.is_some()))
    }

    /// The sensor's depth map file of frame `i` (a 16-bit PNG at TUM's 5000
    /// per metre), `None` where the dataset has none for it or has no sensor
    /// at all.
    pub fn sensor_depth_file(&self, i: usize) -> Option<&Path> {
        self.tum
            .as_ref()
            .and_then(|d| d.frames[i].depth.as_ref())
            .map(|(_, p)| p.as_path())
    }
}

/// A frame's image file as RGB (its format told by its bytes, as the frame
/// sources read folders).
fn read_frame(path: &Path) -> Result<RgbImage, PipelineError> {
    // FrameError's messages name the file.
    crate::frames::decode_upright(path).map_err(|x| PipelineError {
        stage: "input",
        msg: x.to_string(),
    })
}

fn stem_of(p: &Path) -> String {
    p.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}
