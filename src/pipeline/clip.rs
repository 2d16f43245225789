//! The `track` command's stage: point tracks through one clip (a folder of
//! frames or a video, read whole), from queries the caller chooses, written
//! in tapnet's layout (`tracks.npy`, …) with an overlay per frame. Unlike
//! the run's tracks stage ([`super::tracks`]) it does not chunk the frames,
//! and it exposes the trackers' own settings (TAPIR's temperature and query
//! chunk, tapnet torch's conventions, KLT's forward-backward limit), so its
//! outputs are what the parity tools compare.

use std::path::{Path, PathBuf};

use super::tracks::TrackerChoice;
use super::{err, file_identity, PipelineError, StageCache};
use crate::fileio::{write_png, OutputFolder};
use crate::frames::{FrameOptions, FrameSource, VideoTools};
use crate::geometry::ImageSize;
use crate::gpu::GpuContext;
use crate::seeded::fnv1a_bytes;
use crate::track::klt::anchor::AnchorOptions;
use crate::track::klt::{corner_queries, Klt, KltOptions};
use crate::track::overlay::{self, OverlayStyle};
use crate::track::{
    check_queries, encode_queries, files, read_queries, Clip, FrameResize, PatchSampling,
    PointTracker, Query, QuerySpec, Tapir, Temporal, TrackOptions, Tracker, Tracks,
};

/// Where the query points come from.
#[derive(Clone, Debug, PartialEq)]
pub enum QueryChoice {
    /// A float32 N x 3 `.npy` of (t, y, x): frame index and input pixels.
    File(PathBuf),
    /// About this many Shi-Tomasi corners, spread over frames 0, 20, 40, …
    Corners(usize),
    /// Generated points (uniform or on a jittered grid).
    Generated(QuerySpec),
}

/// How the `track` command tracks.
#[derive(Clone, Debug, PartialEq)]
pub struct ClipOptions {
    /// The tracker (TAPIR's `variant`, when given, refuses other files).
    pub tracker: TrackerChoice,
    /// The query points.
    pub queries: QueryChoice,
    /// The frames taken from the input.
    pub frames: FrameOptions,
    /// KLT: the forward-backward check's limit in pixels (`None`: off).
    pub forward_backward: Option<f32>,
    /// KLT: the drift correction (`None`: OpenCV's tracker alone).
    pub anchor: Option<AnchorOptions>,
    /// TAPIR: the cost volume's softmax temperature (`None`: the
    /// checkpoint's training config).
    pub temperature: Option<f32>,
    /// TAPIR: queries per chunk (memory depends on it, results do not).
    pub query_chunk: usize,
    /// TAPIR: tapnet torch port's sampling and resizing conventions instead
    /// of the JAX model's.
    pub torch_sampling: bool,
    /// Recompute even if the outputs of the same run exist.
    pub overwrite: bool,
}

/// What the `track` stage reports as it goes.
pub enum ClipEvent<'a> {
    /// The tracker starts: what it is and what it tracks, in words.
    Started(&'a str),
    /// `done` of `total` units of work finished.
    Step(usize, usize),
}

/// The tracks of a clip.
pub struct ClipTracks {
    /// The tracks, in the input's pixels.
    pub tracks: Tracks,
    /// The query points they were tracked from.
    pub queries: Vec<Query>,
    /// The frames' size.
    pub size: ImageSize,
    /// Whether the tracks came from the folder's cache of an identical run.
    pub reused: bool,
}

fn fail(msg: String) -> PipelineError {
    err("track")(msg)
}

/// Tracks `options.queries` through the frames of `input`, writing the
/// tracks and overlays into `folder` (`overlay/frame_NNNNNN.png`,
/// `overlay_strip.png`); a re-run with the same weights, frames, queries and
/// settings reuses the cached tracks.
pub fn track_clip(
    ctx: &GpuContext,
    input: &Path,
    options: &ClipOptions,
    folder: &mut OutputFolder,
    progress: &mut dyn FnMut(ClipEvent),
) -> Result<ClipTracks, PipelineError> {
    let source =
        FrameSource::open(input, &VideoTools::default()).map_err(|e| fail(e.to_string()))?;
    let mut frames = Vec::new();
    for f in source
        .frames(&options.frames)
        .map_err(|e| fail(e.to_string()))?
    {
        frames.push(f.map_err(|e| fail(e.to_string()))?.image);
    }
    let clip = Clip::new(frames).map_err(|e| fail(e.to_string()))?;
    let queries = queries(ctx, &clip, input, &options.queries)?;
    let is_klt = options.tracker == TrackerChoice::Klt;
    let variant = match &options.tracker {
        TrackerChoice::Tapir { variant, .. } => *variant,
        TrackerChoice::Klt => None,
        TrackerChoice::Sift => {
            return Err(fail(
                "SIFT matches features between frames and follows no query point: `run \
                 --tracker sift` uses it"
                    .into(),
            ))
        }
    };
    let key = serde_json::json!({
        "method": if is_klt { "Klt".to_string() } else { format!("{variant:?}") },
        "fb_threshold": options.forward_backward, "anchor": format!("{:?}", options.anchor),
        "weights": match &options.tracker {
            TrackerChoice::Tapir { weights, .. } => Some(file_identity(weights)),
            TrackerChoice::Klt | TrackerChoice::Sift => None,
        },
        "input": input.canonicalize().unwrap_or(input.to_path_buf()),
        "frames": clip.len(), "height": clip.size().height, "width": clip.size().width,
        "stride": options.frames.stride, "max_frames": options.frames.max_frames,
        "temperature": options.temperature, "torch_sampling": options.torch_sampling,
        // 3: the key of the library's stage (outputs of the command's own
        // before it are recomputed).
        "conventions": 3,
        "queries_fnv1a": fnv1a_bytes(&encode_queries(&queries)),
    });
    let mut cache =
        StageCache::open(folder.path(), "track", &key).map_err(|e| fail(e.to_string()))?;
    if options.overwrite {
        cache.invalidate(&key).map_err(|e| fail(e.to_string()))?;
    }
    // KLT has no logits to write: its occlusion and expected-distance files
    // are absent, visibility is visible.npy.
    let names = files::outputs(is_klt);
    let reused = (|| {
        names.iter().all(|o| cache.reusable(o)).then_some(())?;
        let tracks = cache.read(files::OUTPUTS[0])?;
        let (n, t) = (queries.len(), clip.len());
        if is_klt {
            files::decode_klt(&tracks, &cache.read(files::OUTPUTS[3])?, n, t).ok()
        } else {
            let occ = cache.read(files::OUTPUTS[1])?;
            let exp = cache.read(files::OUTPUTS[2])?;
            files::decode([&tracks, &occ, &exp], n, t).ok()
        }
    })();
    let was_reused = reused.is_some();
    let tracks = match reused {
        Some(tracks) => tracks,
        None => {
            let tracks = compute(ctx, options, &clip, &queries, progress)?;
            for (name, bytes) in files::encode(&tracks, &queries) {
                if names.contains(&name) {
                    cache.write(name, &bytes).map_err(|e| fail(e.to_string()))?;
                }
            }
            tracks
        }
    };
    let drawn = overlay::draw(clip.frames(), &tracks, &queries, &OverlayStyle::default());
    let io = |e: crate::fileio::FileError| fail(e.to_string());
    for (i, f) in drawn.iter().enumerate() {
        write_png(
            &folder
                .claim(&format!("overlay/frame_{i:06}.png"))
                .map_err(io)?,
            f,
        )
        .map_err(|e| fail(e.to_string()))?;
    }
    let strip = folder.claim("overlay_strip.png").map_err(io)?;
    write_png(&strip, &overlay::strip(&drawn, 6)).map_err(|e| fail(e.to_string()))?;
    Ok(ClipTracks {
        tracks,
        queries,
        size: clip.size(),
        reused: was_reused,
    })
}

/// The query points `choice` names, checked against the clip.
fn queries(
    ctx: &GpuContext,
    clip: &Clip,
    input: &Path,
    choice: &QueryChoice,
) -> Result<Vec<Query>, PipelineError> {
    let (t, size) = (clip.len(), clip.size());
    let queries = match choice {
        QueryChoice::File(path) => {
            let queries = read_queries(path).map_err(|e| fail(e.to_string()))?;
            check_queries(&queries, t, size, path).map_err(|e| fail(e.to_string()))?;
            if queries.is_empty() {
                return Err(fail(format!(
                    "{}: the file holds no queries",
                    path.display()
                )));
            }
            queries
        }
        QueryChoice::Corners(count) => {
            let frames: Vec<usize> = (0..t).step_by(20).collect();
            let per = count.div_ceil(frames.len().max(1));
            let queries = corner_queries(ctx, clip, &frames, per, &Default::default())
                .map_err(|e| fail(e.to_string()))?;
            if queries.is_empty() {
                return Err(fail(format!(
                    "no Shi-Tomasi corner on the detection frames of {}: the frames have no \
                     texture to track (blank or out of focus?); check them, or give --num-points \
                     for random queries",
                    input.display()
                )));
            }
            queries
        }
        QueryChoice::Generated(spec) => {
            let queries = spec.generate(t, size);
            if queries.is_empty() {
                return Err(fail("--num-points 0: give at least one query point".into()));
            }
            queries
        }
    };
    Ok(queries)
}

fn compute(
    ctx: &GpuContext,
    options: &ClipOptions,
    clip: &Clip,
    queries: &[Query],
    progress: &mut dyn FnMut(ClipEvent),
) -> Result<Tracks, PipelineError> {
    let tracks = match &options.tracker {
        TrackerChoice::Klt => {
            let klt = Klt {
                options: KltOptions {
                    forward_backward: options.forward_backward,
                    anchor: options.anchor,
                    ..KltOptions::default()
                },
            };
            let description = format!(
                "KLT (pyramidal Lucas-Kanade, {} levels, 21x21 window{}): {} queries, {} frames of {}",
                klt.level_count(clip.size()),
                if options.anchor.is_some() {
                    ", drift-corrected against the query frames"
                } else {
                    ""
                },
                queries.len(),
                clip.len(),
                clip.size()
            );
            progress(ClipEvent::Started(&description));
            klt.track_with_progress(ctx, clip, queries, &mut |done, total| {
                progress(ClipEvent::Step(done, total))
            })
        }
        TrackerChoice::Tapir { weights, variant } => {
            let mut model = Tapir::load(ctx, weights, *variant, Temporal::Offline)
                .map_err(|e| fail(e.to_string()))?;
            if let Some(t) = options.temperature {
                model.config_mut().softmax_temperature = t;
            }
            let (sampling, resize) = if options.torch_sampling {
                (PatchSampling::TorchHeightOnly, FrameResize::Torch)
            } else {
                (PatchSampling::Raster, FrameResize::Jax)
            };
            let track_options = TrackOptions {
                query_chunk_size: options.query_chunk,
                sampling,
                resize,
                ..TrackOptions::default()
            };
            let tracker = Tracker::new(ctx, &model, clip.len(), clip.size(), track_options)
                .map_err(|e| fail(e.to_string()))?;
            let description = format!(
                "{:?}: {} queries, {} frames of {}, resolutions {:?}, chunks of {}",
                model.config().variant,
                queries.len(),
                clip.len(),
                clip.size(),
                tracker.resolutions(),
                tracker.query_chunk_size()
            );
            progress(ClipEvent::Started(&description));
            tracker.track_with_progress(ctx, clip, queries, &mut |done, total| {
                progress(ClipEvent::Step(done, total))
            })
        }
        TrackerChoice::Sift => return Err(fail("SIFT follows no query point".into())),
    };
    tracks.map_err(|e| fail(e.to_string()))
}
