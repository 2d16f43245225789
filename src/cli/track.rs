//! `splatting-tapir track`: TAPIR / BootsTAPIR point tracks through a folder
//! of frames or a video.

use std::path::PathBuf;

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};

use splatting_tapir::fileio::write_png;
use splatting_tapir::fileio::OutputFolder;
use splatting_tapir::frames::{FrameSource, VideoTools};
use splatting_tapir::gpu::GpuContext;
use splatting_tapir::pipeline::{file_identity, StageCache};
use splatting_tapir::seeded::fnv1a_bytes;
use splatting_tapir::track::klt::anchor::AnchorOptions;
use splatting_tapir::track::klt::{Klt, KltOptions};
use splatting_tapir::track::overlay::{self, OverlayStyle};
use splatting_tapir::track::PointTracker;
use splatting_tapir::track::{
    check_queries, encode_queries, files, read_queries, Clip, FrameResize, PatchSampling, Query,
    QuerySpec, Tapir, TapirVariant, Temporal, TrackOptions, Tracker, Tracks, VisibleTracks,
};

/// The networks, as the command line names them.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Variant {
    /// TAPIR.
    Tapir,
    /// BootsTAPIR.
    Bootstapir,
}

impl From<Variant> for TapirVariant {
    fn from(v: Variant) -> Self {
        match v {
            Variant::Tapir => TapirVariant::Tapir,
            Variant::Bootstapir => TapirVariant::BootsTapir,
        }
    }
}

/// Which tracker runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Method {
    /// TAPIR or BootsTAPIR from --weights (told apart by the tensor shapes).
    Tapir,
    /// BootsTAPIR from --weights (refused if the file is TAPIR).
    Bootstapir,
    /// Pyramidal Lucas-Kanade, no weights (OpenCV's calcOpticalFlowPyrLK).
    Klt,
}

/// Options of the `track` command.
#[derive(clap::Args)]
pub struct TrackArgs {
    /// Checkpoint converted to safetensors (tools/convert_tapir.py): TAPIR or BootsTAPIR,
    /// told apart by the tensor shapes. Not needed with --method klt.
    #[arg(long)]
    weights: Option<PathBuf>,
    /// The tracker: tapir (the default with --weights), bootstapir, or klt (the default
    /// without weights).
    #[arg(long, value_enum)]
    method: Option<Method>,
    /// KLT: this many Shi-Tomasi corners (goodFeaturesToTrack) on frames 0, 20, 40, ...
    /// instead of random queries.
    #[arg(long, conflicts_with_all = ["queries", "grid"])]
    corners: Option<usize>,
    /// KLT: the forward-backward check's limit in pixels (0 turns it off).
    #[arg(long, default_value_t = 1.0)]
    fb_threshold: f32,
    /// KLT: re-align every observation against its query frame (an affine warp with
    /// gain and bias), ending tracks no warp explains, as `run` does; false tracks as
    /// OpenCV's calcOpticalFlowPyrLK alone.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    klt_anchor: bool,
    /// Refuse the file unless it is this variant.
    #[arg(long, value_enum)]
    variant: Option<Variant>,
    /// Query points: float32 N x 3 .npy of (t, y, x), frame index and input pixels.
    #[arg(long, conflicts_with = "num_points")]
    queries: Option<PathBuf>,
    /// Number of random query points (with --seed) when no --queries file is given.
    #[arg(long, default_value_t = 256)]
    num_points: usize,
    /// Seed of the random query points.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Place the random queries on a jittered grid on each frame in turn instead of
    /// uniformly at random.
    #[arg(long)]
    grid: bool,
    /// Softmax temperature of the cost volume (default: the checkpoint's training config,
    /// 20 for TAPIR and 10 for BootsTAPIR; tapnet's torch port uses 20 for both).
    #[arg(long)]
    temperature: Option<f32>,
    /// Queries per chunk (results do not depend on it; memory does).
    #[arg(long, default_value_t = 64)]
    chunk: usize,
    /// tapnet torch port's conventions instead of those of the JAX model the checkpoints were
    /// trained with: correlation patches with x normalised by the grid height (differs on
    /// non-square inputs) and frames resized without antialiasing (differs wherever a side
    /// shrinks to a feature resolution).
    #[arg(long)]
    torch_sampling: bool,
    /// A folder of frames (natural order) or a video (needs ffmpeg).
    input: PathBuf,
    #[command(flatten)]
    frames: super::FrameSelection,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Recompute even if the outputs of the same run exist, and write into a
    /// non-empty folder that `track` did not make (files of the same name are
    /// replaced; nothing else is deleted).
    #[arg(long)]
    overwrite: bool,
}

/// Runs the command: the output folder is checked first, and removed
/// again if the command fails before writing anything into it.
pub fn run(ctx: &GpuContext, a: TrackArgs) -> anyhow::Result<()> {
    let mut folder = OutputFolder::open(&a.out, Some(&a.input), "track", a.overwrite)?;
    run_in(ctx, a, &mut folder)?;
    folder.finish()?;
    Ok(())
}

fn run_in(ctx: &GpuContext, a: TrackArgs, folder: &mut OutputFolder) -> anyhow::Result<()> {
    let source = FrameSource::open(&a.input, &VideoTools::default())?;
    let options = a.frames.options();
    let mut frames = Vec::new();
    for f in source.frames(&options)? {
        frames.push(f?.image);
    }
    let clip = Clip::new(frames)?;
    let (t, size) = (clip.len(), clip.size());
    let method = match (a.method, &a.weights) {
        (Some(m), _) => m,
        (None, Some(_)) => Method::Tapir,
        (None, None) => Method::Klt,
    };
    if method != Method::Klt && a.weights.is_none() {
        bail!(
            "--method {} needs --weights (where to get them: weights/README.md); --method klt needs none",
            format!("{method:?}").to_lowercase()
        );
    }
    let queries = match &a.queries {
        Some(path) => {
            let queries = read_queries(path)?;
            check_queries(&queries, t, size, path)?;
            queries
        }
        None if a.corners.is_some() => {
            let frames: Vec<usize> = (0..t).step_by(20).collect();
            let per = a.corners.unwrap_or(0).div_ceil(frames.len().max(1));
            splatting_tapir::track::klt::corner_queries(
                ctx,
                &clip,
                &frames,
                per,
                &Default::default(),
            )?
        }
        None if a.grid => QuerySpec::JitteredGrid {
            count: a.num_points,
            seed: a.seed,
        }
        .generate(t, size),
        None => QuerySpec::Uniform {
            count: a.num_points,
            seed: a.seed,
        }
        .generate(t, size),
    };
    if queries.is_empty() {
        match (&a.queries, a.corners) {
            (Some(path), _) => bail!("{}: the file holds no queries", path.display()),
            (None, Some(_)) => bail!(
                "no Shi-Tomasi corner on the detection frames of {}: the frames have no texture \
                 to track (blank or out of focus?); check them, or give --num-points for random queries",
                a.input.display()
            ),
            (None, None) => bail!("--num-points 0: give at least one query point"),
        }
    }
    let variant = match method {
        Method::Bootstapir => Some(TapirVariant::BootsTapir),
        _ => a.variant.map(TapirVariant::from),
    };
    // A re-run with the same weights, frames and settings reuses the outputs.
    let inputs = serde_json::json!({
        "method": format!("{method:?}"), "fb_threshold": a.fb_threshold,
        "klt_anchor": a.klt_anchor,
        "weights": a.weights.as_deref().map(file_identity),
        "input": a.input.canonicalize().unwrap_or(a.input.clone()),
        "frames": t, "height": size.height, "width": size.width,
        "stride": options.stride, "max_frames": options.max_frames, "temperature": a.temperature,
        "torch_sampling": a.torch_sampling, "variant": format!("{variant:?}"),
        // 2: frames resized with JAX's antialiasing unless --torch-sampling, BootsTAPIR's
        // default temperature 10; outputs written before that are recomputed.
        "conventions": 2,
        "queries_fnv1a": fnv1a_bytes(&encode_queries(&queries)),
    });
    let mut cache = StageCache::open(&a.out, "track", &inputs)?;
    if a.overwrite {
        cache.invalidate(&inputs)?;
    }
    // KLT has no logits to write: its occlusion and expected-distance
    // files are absent, visibility is visible.npy.
    let names = files::outputs(method == Method::Klt);
    let reused = (|| {
        names.iter().all(|o| cache.reusable(o)).then_some(())?;
        let tracks = cache.read(files::OUTPUTS[0])?;
        match method {
            Method::Klt => {
                files::decode_klt(&tracks, &cache.read(files::OUTPUTS[3])?, queries.len(), t).ok()
            }
            _ => {
                let occ = cache.read(files::OUTPUTS[1])?;
                let exp = cache.read(files::OUTPUTS[2])?;
                files::decode([&tracks, &occ, &exp], queries.len(), t).ok()
            }
        }
    })();
    let was_reused = reused.is_some();
    let tracks = match reused {
        Some(tracks) => tracks,
        None => {
            let tracks = match method {
                Method::Klt => compute_klt(ctx, &a, &clip, &queries)?,
                _ => compute(ctx, &a, variant, &clip, &queries)?,
            };
            for (name, bytes) in files::encode(&tracks, &queries) {
                if names.contains(&name) {
                    cache.write(name, &bytes)?;
                }
            }
            tracks
        }
    };
    // Every file before the first line of output (a closed pipe ends the
    // process at its first print).
    let drawn = overlay::draw(clip.frames(), &tracks, &queries, &OverlayStyle::default());
    for (i, f) in drawn.iter().enumerate() {
        write_png(&folder.claim(&format!("overlay/frame_{i:06}.png"))?, f)?;
    }
    write_png(
        &folder.claim("overlay_strip.png")?,
        &overlay::strip(&drawn, 6),
    )?;
    if was_reused {
        say!(
            "reusing the tracks in {} (same weights, frames and queries)",
            a.out.display()
        );
    }
    let cleaned = VisibleTracks::new(&tracks, size);
    say!(
        "{} tracks over {t} frames: {} visible observations ({:.1} per frame)",
        tracks.points,
        cleaned.len(),
        cleaned.len() as f64 / t as f64
    );
    say!(
        "outputs in {} (overlay/ and overlay_strip.png)",
        a.out.display()
    );
    Ok(())
}

fn compute_klt(
    ctx: &GpuContext,
    a: &TrackArgs,
    clip: &Clip,
    queries: &[Query],
) -> anyhow::Result<Tracks> {
    let klt = Klt {
        options: KltOptions {
            forward_backward: (a.fb_threshold > 0.0).then_some(a.fb_threshold),
            anchor: a.klt_anchor.then(AnchorOptions::default),
            ..KltOptions::default()
        },
    };
    eprintln!(
        "KLT (pyramidal Lucas-Kanade, {} levels, 21x21 window{}): {} queries, {} frames of {}",
        klt.level_count(clip.size()),
        if a.klt_anchor {
            ", drift-corrected against the query frames"
        } else {
            ""
        },
        queries.len(),
        clip.len(),
        clip.size()
    );
    let bar = ProgressBar::new(1).with_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} frame pairs, {elapsed} (eta {eta})")
            .expect("valid template"),
    );
    let tracks = klt.track_with_progress(ctx, clip, queries, &mut |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish();
    Ok(tracks)
}

fn compute(
    ctx: &GpuContext,
    a: &TrackArgs,
    variant: Option<TapirVariant>,
    clip: &Clip,
    queries: &[Query],
) -> anyhow::Result<Tracks> {
    let weights = a.weights.as_ref().context("--weights")?;
    let mut model = Tapir::load(ctx, weights, variant, Temporal::Offline)?;
    if let Some(t) = a.temperature {
        model.config_mut().softmax_temperature = t;
    }
    let options = TrackOptions {
        query_chunk_size: a.chunk,
        sampling: if a.torch_sampling {
            PatchSampling::TorchHeightOnly
        } else {
            PatchSampling::Raster
        },
        resize: if a.torch_sampling {
            FrameResize::Torch
        } else {
            FrameResize::Jax
        },
        ..TrackOptions::default()
    };
    let tracker = Tracker::new(ctx, &model, clip.len(), clip.size(), options)?;
    eprintln!(
        "{:?}: {} queries, {} frames of {}x{}, resolutions {:?}, chunks of {}",
        model.config().variant,
        queries.len(),
        clip.len(),
        clip.size().width,
        clip.size().height,
        tracker.resolutions(),
        tracker.query_chunk_size()
    );
    let bar = ProgressBar::new(1).with_style(
        ProgressStyle::with_template(
            "{bar:40} {pos}/{len} steps (frame slabs, query chunks), {elapsed} (eta {eta})",
        )
        .expect("valid template"),
    );
    let tracks = tracker.track_with_progress(ctx, clip, queries, &mut |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish();
    Ok(tracks)
}
