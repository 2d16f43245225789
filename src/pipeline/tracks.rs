//! The tracks stage: point tracks through the whole input in chunks of
//! frames (TAPIR-50's chunk of 50 by default), each chunk tracked on its
//! own (its frames read from their files for it) so the GPU's memory and
//! the frames in host memory are bounded by the chunk, not the video. Chunks
//! overlap; the points visible on a chunk's first frame in the chunk before
//! are queried again there under the same track id, which links the tracks
//! across chunks, and fresh queries top the live tracks up to the budget.
//! Every chunk's tracks are cached on their own (`stages/tracks/chunk-NNNN/`),
//! so a killed run resumes at the chunk it was in.
//!
//! Large frames (4K video, a camera's photos) are tracked at a working
//! resolution ([`TrackStageOptions::max_side`]) and the tracks scaled back
//! to the frames' pixels, so every later stage (the camera, depth, splats)
//! stays at the frames' own size: Lucas-Kanade's pyramid and corners cost
//! grows with the pixels, while a track's error in the frames' pixels grows
//! with the scale (TAPIR resizes to its own 256x256 in any case).

use std::collections::HashSet;
use std::ops::Range;
use std::path::{Path, PathBuf};

use super::input::RunInput;
use super::PipelineError;
use super::{file_identity, StageCache};
use crate::gpu::GpuContext;
use crate::npy;
use crate::seeded::fnv1a_bytes;
use crate::track::klt::anchor::AnchorOptions;
use crate::track::klt::{corner_queries, corners_away_from, CornerOptions, Klt, KltOptions};
use crate::track::{
    encode_queries, files, Clip, Observation, PointTracker, Query, QuerySpec, Tapir, TapirVariant,
    Temporal, VisibleTracks,
};

/// Which tracker runs.
#[derive(Clone, Debug, PartialEq)]
pub enum TrackerChoice {
    /// Pyramidal Lucas-Kanade on Shi-Tomasi corners; no weights.
    Klt,
    /// TAPIR or BootsTAPIR from a safetensors checkpoint, on random
    /// (jittered-grid) query points as the method samples them.
    Tapir {
        /// The checkpoint (weights/README.md says where to get it).
        weights: PathBuf,
        /// Refuse the file unless it is this variant (`None`: either).
        variant: Option<TapirVariant>,
    },
    /// SIFT features matched between frame pairs and verified, joined into
    /// tracks (the features stage, `sift_stage`): for photos taken around a scene, which
    /// no tracker follows from shot to shot. No weights.
    Sift,
}

impl TrackerChoice {
    /// The tracker in words.
    pub fn name(&self) -> String {
        match self {
            TrackerChoice::Klt => "KLT (pyramidal Lucas-Kanade on Shi-Tomasi corners)".into(),
            TrackerChoice::Sift => "SIFT features matched between frame pairs".into(),
            TrackerChoice::Tapir { weights, variant } => format!(
                "{} from {}",
                match variant {
                    Some(TapirVariant::BootsTapir) => "BootsTAPIR",
                    Some(TapirVariant::Tapir) => "TAPIR",
                    None => "TAPIR / BootsTAPIR",
                },
                weights.display()
            ),
        }
    }
}

impl TrackerChoice {
    /// The tracker, ready to track (TAPIR's weights loaded; KLT with the
    /// drift correction `anchor`).
    pub fn open(
        &self,
        ctx: &GpuContext,
        anchor: Option<AnchorOptions>,
    ) -> Result<Box<dyn PointTracker>, PipelineError> {
        Ok(match self {
            TrackerChoice::Klt => Box::new(Klt {
                options: KltOptions {
                    anchor,
                    ..KltOptions::default()
                },
            }),
            TrackerChoice::Tapir { weights, variant } => {
                Box::new(Tapir::load(ctx, weights, *variant, Temporal::Offline).map_err(err)?)
            }
            TrackerChoice::Sift => {
                return Err(err(
                    "SIFT matches features between frames; it does not follow query points \
                     (run --tracker sift, not track)",
                ))
            }
        })
    }

    /// Fails, saying where to get them, when the weights are missing: a
    /// run checks this before any work.
    pub fn check(&self) -> Result<(), PipelineError> {
        match self {
            TrackerChoice::Tapir { weights, .. } if !weights.is_file() => Err(err(format!(
                "--track-weights {}: no such file. TAPIR / BootsTAPIR checkpoints and how to \
                 convert them to safetensors: weights/README.md (or --tracker klt, which needs \
                 no weights)",
                weights.display()
            ))),
            _ => Ok(()),
        }
    }
}

/// How the tracks stage runs.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackStageOptions {
    /// The tracker.
    pub tracker: TrackerChoice,
    /// Query points per chunk (live linked tracks count towards it).
    pub points: usize,
    /// Fresh queries on a chunk's frames at most this far apart, its first
    /// and last included ([`query_frames`]; KLT's tracks end at occlusions,
    /// so they are re-seeded more often than once a chunk).
    pub query_every: usize,
    /// Frames per chunk.
    pub chunk: usize,
    /// Frames a chunk shares with the next (at least 1: the linking frame).
    pub overlap: usize,
    /// Seed of TAPIR's random queries.
    pub seed: u64,
    /// Frames whose longer side exceeds this are tracked downscaled to it
    /// (`None`: at the frames' size).
    pub max_side: Option<u32>,
    /// With [`TrackerChoice::Sift`]: frames matched with those at most this
    /// far from them in order (`None`: every pair).
    pub match_window: Option<usize>,
    /// With a tracker: where consecutive frames share too few tracks (a
    /// jump the tracker did not follow), SIFT is matched across the gap.
    pub bridge_gaps: bool,
    /// KLT's drift correction ([`crate::track::klt::anchor`]); `None` is
    /// OpenCV's tracker as it is. TAPIR matches every frame against its
    /// query's features already and ignores this.
    pub anchor: Option<AnchorOptions>,
}

/// The working resolution's default longer side.
/// 1080p phone video is tracked at its own size (on lavapipe KLT takes about
/// a second a frame there), 4K at half, a 24 MP photo at about a third.
pub const MAX_SIDE: u32 = 1920;

impl Default for TrackStageOptions {
    fn default() -> Self {
        Self {
            tracker: TrackerChoice::Klt,
            points: 5000,
            query_every: 20,
            chunk: 50,
            overlap: 5,
            seed: 0,
            max_side: Some(MAX_SIDE),
            match_window: None,
            bridge_gaps: true,
            anchor: Some(AnchorOptions::default()),
        }
    }
}

/// The size frames of `size` are tracked at under `max_side`: the aspect
/// kept, each side rounded to whole pixels.
pub fn working_size(size: (u32, u32), max_side: Option<u32>) -> (u32, u32) {
    let (w, h) = size;
    match max_side {
        Some(m) if w.max(h) > m => {
            let s = m as f64 / w.max(h) as f64;
            (
                ((w as f64 * s).round() as u32).max(1),
                ((h as f64 * s).round() as u32).max(1),
            )
        }
        _ => (w, h),
    }
}

/// What the tracks stage hands on.
#[derive(Clone, Debug)]
pub struct TrackStageOutput {
    /// Visible observations per frame, by global track id.
    pub visible: VisibleTracks,
    /// The chunks' frame ranges.
    pub chunks: Vec<Range<usize>>,
    /// Tracks carried from a chunk into the next, summed over the boundaries.
    pub linked: usize,
    /// Whether every chunk came from the cache.
    pub reused: bool,
}

/// The frame ranges of `frames` frames in chunks of `length` overlapping by
/// `overlap` (clamped to 1..length): `[0, L)`, `[L-O, 2L-O)`, ..., the last
/// ending at the last frame.
pub fn chunk_ranges(frames: usize, length: usize, overlap: usize) -> Vec<Range<usize>> {
    let length = length.max(2);
    let overlap = overlap.clamp(1, length - 1);
    let mut out = Vec::new();
    let mut start = 0;
    loop {
        let end = (start + length).min(frames);
        out.push(start..end);
        if end == frames {
            return out;
        }
        start = end - overlap;
    }
}

fn err(msg: impl std::fmt::Display) -> PipelineError {
    PipelineError {
        stage: "tracks",
        msg: msg.to_string(),
    }
}

/// Runs (or reuses) the tracks stage of `input` in `dir`.
pub fn track_stage(
    ctx: &GpuContext,
    input: &RunInput,
    options: &TrackStageOptions,
    dir: &Path,
    log: &mut dyn FnMut(&str),
) -> Result<TrackStageOutput, PipelineError> {
    if options.tracker == TrackerChoice::Sift {
        return Err(err(
            "SIFT's tracks are matched, not tracked: the features stage (sift_stage) makes them",
        ));
    }
    let t = input.len();
    let ranges = chunk_ranges(t, options.chunk, options.overlap);
    let full = input.size();
    let work = working_size(full, options.max_side);
    // Working pixels to the frames' pixels (raster coordinates: a plain scale).
    let (sx, sy) = (full.0 as f32 / work.0 as f32, full.1 as f32 / work.1 as f32);
    if work != full {
        log(&format!(
            "tracks: {}x{} frames tracked at {}x{} (--track-max-side {}), the tracks scaled back",
            full.0,
            full.1,
            work.0,
            work.1,
            work.0.max(work.1)
        ));
    }
    let tracker_key = match &options.tracker {
        TrackerChoice::Klt => match &options.anchor {
            None => serde_json::json!("klt"),
            // Every setting of the correction, whatever fields it grows.
            Some(a) => serde_json::json!({"klt": {"anchor": format!("{a:?}")}}),
        },
        TrackerChoice::Tapir { weights, variant } => {
            options.tracker.check()?;
            // "conventions" 2: frames resized with JAX's antialiasing and BootsTAPIR at its
            // training temperature 10; tracks cached before that are not reused.
            serde_json::json!({"weights": file_identity(weights), "variant": format!("{variant:?}"),
                               "conventions": 2})
        }
        TrackerChoice::Sift => serde_json::json!("sift"),
    };
    // Opened (TAPIR's weights loaded) only when a chunk is not in the cache.
    let mut tracker: Option<Box<dyn PointTracker>> = None;
    let mut frames: Vec<Vec<Observation>> = vec![Vec::new(); t];
    let mut seen: Vec<HashSet<u32>> = vec![HashSet::new(); t];
    let mut carried: Vec<(u32, [f32; 2])> = Vec::new();
    let mut next_id = 0u32;
    let (mut linked, mut reused) = (0, true);
    for (c, range) in ranges.iter().enumerate() {
        let carried_bytes: Vec<u8> = carried
            .iter()
            .flat_map(|(id, p)| [*id as f32, p[0], p[1]])
            .flat_map(f32::to_le_bytes)
            .collect();
        let key = serde_json::json!({
            "frames_fnv1a": input.frames_hash, "tracker": tracker_key, "points": options.points,
            "query_every": options.query_every, "range": [range.start, range.end],
            "seed": options.seed, "carried_fnv1a": fnv1a_bytes(&carried_bytes), "version": 3,
            "working_size": [work.0, work.1],
        });
        let mut cache =
            StageCache::open(&dir.join(format!("chunk-{c:04}")), "tracks", &key).map_err(err)?;
        let names = [files::OUTPUTS[0], files::OUTPUTS[3], files::OUTPUTS[4], IDS];
        let cached = (|| {
            names.iter().all(|o| cache.reusable(o)).then_some(())?;
            let (shape, ids) = npy::decode_f32(&cache.read(IDS)?).ok()?;
            let n = *shape.first()?;
            let tracks = files::decode_klt(
                &cache.read(files::OUTPUTS[0])?,
                &cache.read(files::OUTPUTS[3])?,
                n,
                range.len(),
            )
            .ok()?;
            Some((tracks, ids.iter().map(|&i| i as u32).collect::<Vec<_>>()))
        })();
        let (tracks, ids) = match cached {
            Some(hit) => hit,
            None => {
                reused = false;
                // Read only for a chunk that is tracked, not for a cached one.
                let mut images = input.frames(range.clone())?;
                if work != full {
                    for image in &mut images {
                        // Triangle: image's resize widens the filter by the
                        // ratio, so the downscale is antialiased.
                        *image = image::imageops::resize(
                            image,
                            work.0,
                            work.1,
                            image::imageops::FilterType::Triangle,
                        );
                    }
                }
                let clip = Clip::new(images).map_err(err)?;
                // Carried points are in the frames' pixels, the clip in working ones.
                let carried_work: Vec<(u32, [f32; 2])> = carried
                    .iter()
                    .map(|(id, p)| (*id, [p[0] / sx, p[1] / sy]))
                    .collect();
                let fresh = fresh_queries(ctx, &clip, options, c, &carried_work)?;
                let mut queries: Vec<Query> = carried_work
                    .iter()
                    .map(|(_, p)| Query {
                        frame: 0,
                        x: p[0],
                        y: p[1],
                    })
                    .collect();
                queries.extend(fresh);
                if queries.is_empty() {
                    return Err(err(format!(
                        "no point to track in frames {}..{} ({} to {}): the frames have no \
                         texture to track (blank or out of focus?)",
                        range.start,
                        range.end,
                        input.stems[range.start],
                        input.stems[range.end - 1]
                    )));
                }
                if tracker.is_none() {
                    tracker = Some(options.tracker.open(ctx, options.anchor)?);
                }
                let mut tracks = tracker
                    .as_ref()
                    .expect("opened above")
                    .track(ctx, &clip, &queries)
                    .map_err(err)?;
                // Cached and handed on in the frames' pixels.
                for xy in tracks.tracks.chunks_exact_mut(2) {
                    xy[0] *= sx;
                    xy[1] *= sy;
                }
                for q in &mut queries {
                    q.x *= sx;
                    q.y *= sy;
                }
                // Ids: the carried tracks keep theirs, fresh ones get the next.
                let ids: Vec<u32> = carried
                    .iter()
                    .map(|(id, _)| *id)
                    .chain((0..(queries.len() - carried.len()) as u32).map(|k| next_id + k))
                    .collect();
                let n = queries.len();
                let visible = tracks.visible();
                let ids_f32: Vec<f32> = ids.iter().map(|&i| i as f32).collect();
                for (name, bytes) in [
                    (
                        files::OUTPUTS[0],
                        npy::encode_f32(&[n, range.len(), 2], &tracks.tracks),
                    ),
                    (
                        files::OUTPUTS[3],
                        npy::encode_bool(&[n, range.len()], &visible),
                    ),
                    (files::OUTPUTS[4], encode_queries(&queries)),
                    (IDS, npy::encode_f32(&[n], &ids_f32)),
                ] {
                    cache.write(name, &bytes).map_err(err)?;
                }
                (tracks, ids)
            }
        };
        next_id = next_id.max(ids.iter().max().map_or(0, |m| m + 1));
        let (w, h) = input.size();
        let size = crate::geometry::ImageSize {
            width: w as usize,
            height: h as usize,
        };
        let local = VisibleTracks::new(&tracks, size);
        for (l, obs) in local.frames.iter().enumerate() {
            let g = range.start + l;
            for o in obs {
                let id = ids[o.track as usize];
                // A frame shared with the chunk before keeps what that chunk saw.
                if seen[g].insert(id) {
                    frames[g].push(Observation { track: id, ..*o });
                }
            }
        }
        carried = match ranges.get(c + 1) {
            Some(next) => {
                let l = next.start - range.start;
                local.frames[l]
                    .iter()
                    .map(|o| (ids[o.track as usize], [o.x, o.y]))
                    .collect()
            }
            None => Vec::new(),
        };
        linked += carried.len();
        log(&format!(
            "tracks: chunk {}/{} (frames {}..{}): {} points{}",
            c + 1,
            ranges.len(),
            range.start,
            range.end,
            ids.len(),
            if ranges.len() > 1 {
                format!(", {} carried into the next chunk", carried.len())
            } else {
                String::new()
            }
        ));
    }
    for f in &mut frames {
        f.sort_by_key(|o| o.track);
    }
    Ok(TrackStageOutput {
        visible: VisibleTracks {
            frames,
            tracks: next_id as usize,
        },
        chunks: ranges,
        linked,
        reused,
    })
}

/// The global track id of each of a chunk's queries, as float32 (exact
/// below 2^24 tracks), so every stage file is a plain `.npy`.
pub const IDS: &str = "ids.npy";

/// The frames of a chunk of `len` frames that get fresh queries: spread
/// evenly at most `every` apart, the first and the last included, so the
/// chunk's end is seeded as its start is (tracks run both ways from their
/// query, and KLT's anchored tracks end where no warp explains the query's
/// window: a short clip queried on its first frame alone would see its
/// last frames through few tracks).
pub fn query_frames(len: usize, every: usize) -> Vec<usize> {
    if len <= 1 {
        return vec![0];
    }
    let gaps = (len - 1).div_ceil(every.max(1));
    let mut frames: Vec<usize> = (0..=gaps)
        .map(|k| ((k * (len - 1)) as f64 / gaps as f64).round() as usize)
        .collect();
    frames.dedup();
    frames
}

/// A chunk's fresh queries (local frame indices): KLT corners away from the
/// carried points on the chunk's first frame and corners on the other
/// [`query_frames`]; TAPIR's random points on the same frames.
fn fresh_queries(
    ctx: &GpuContext,
    clip: &Clip,
    options: &TrackStageOptions,
    chunk: usize,
    carried: &[(u32, [f32; 2])],
) -> Result<Vec<Query>, PipelineError> {
    let query_frames = query_frames(clip.len(), options.query_every);
    let per = options.points.div_ceil(query_frames.len());
    let first = per.saturating_sub(carried.len());
    match &options.tracker {
        TrackerChoice::Klt => {
            let live: Vec<[f32; 2]> = carried.iter().map(|(_, p)| *p).collect();
            let corners = CornerOptions::default();
            let mut out = corners_away_from(ctx, &clip.frames()[0], 0, &live, first, &corners)
                .map_err(err)?;
            out.extend(corner_queries(ctx, clip, &query_frames[1..], per, &corners).map_err(err)?);
            Ok(out)
        }
        TrackerChoice::Tapir { .. } => {
            let size = clip.size();
            let mut out = Vec::new();
            for (k, &f) in query_frames.iter().enumerate() {
                let count = if k == 0 { first } else { per };
                let seed = options.seed ^ ((chunk as u64) << 32 | f as u64);
                out.extend(
                    QuerySpec::JitteredGrid { count, seed }
                        .generate(1, size)
                        .into_iter()
                        .map(|q| Query { frame: f, ..q }),
                );
            }
            Ok(out)
        }
        TrackerChoice::Sift => Err(err("SIFT has no queries")),
    }
}
