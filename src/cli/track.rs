//! `splatting-tapir track`: TAPIR / BootsTAPIR point tracks through a folder
//! of frames or a video.

use std::path::PathBuf;

use anyhow::bail;
use indicatif::{ProgressBar, ProgressStyle};

use splatting_tapir::fileio::OutputFolder;
use splatting_tapir::gpu::GpuContext;
use splatting_tapir::pipeline::clip::{track_clip, ClipEvent, ClipOptions, QueryChoice};
use splatting_tapir::pipeline::tracks::TrackerChoice;
use splatting_tapir::track::klt::anchor::AnchorOptions;
use splatting_tapir::track::{QuerySpec, TapirVariant, VisibleTracks};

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
    variant: Option<TapirVariant>,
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
    let method = match (a.method, &a.weights) {
        (Some(m), _) => m,
        (None, Some(_)) => Method::Tapir,
        (None, None) => Method::Klt,
    };
    let tracker = match (method, &a.weights) {
        (Method::Klt, _) => TrackerChoice::Klt,
        (_, Some(weights)) => TrackerChoice::Tapir {
            weights: weights.clone(),
            variant: match method {
                Method::Bootstapir => Some(TapirVariant::BootsTapir),
                _ => a.variant,
            },
        },
        (_, None) => bail!(
            "--method {} needs --weights (where to get them: weights/README.md); --method klt needs none",
            format!("{method:?}").to_lowercase()
        ),
    };
    let queries = match (&a.queries, a.corners) {
        (Some(path), _) => QueryChoice::File(path.clone()),
        (None, Some(count)) => QueryChoice::Corners(count),
        (None, None) => QueryChoice::Generated(match a.grid {
            true => QuerySpec::JitteredGrid {
                count: a.num_points,
                seed: a.seed,
            },
            false => QuerySpec::Uniform {
                count: a.num_points,
                seed: a.seed,
            },
        }),
    };
    let options = ClipOptions {
        tracker,
        queries,
        frames: a.frames.options(),
        forward_backward: (a.fb_threshold > 0.0).then_some(a.fb_threshold),
        anchor: a.klt_anchor.then(AnchorOptions::default),
        temperature: a.temperature,
        query_chunk: a.chunk,
        torch_sampling: a.torch_sampling,
        overwrite: a.overwrite,
    };
    let mut folder = OutputFolder::open(&a.out, Some(&a.input), "track", a.overwrite)?;
    let bar = ProgressBar::new(1).with_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} steps, {elapsed} (eta {eta})")
            .expect("valid template"),
    );
    let out = track_clip(ctx, &a.input, &options, &mut folder, &mut |e| match e {
        ClipEvent::Started(what) => eprintln!("{what}"),
        ClipEvent::Step(done, total) => {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        }
    })?;
    bar.finish();
    folder.finish()?;
    // Every file before the first line of output (a closed pipe ends the
    // process at its first print).
    if out.reused {
        say!(
            "reusing the tracks in {} (same weights, frames and queries)",
            a.out.display()
        );
    }
    let (tracks, size) = (&out.tracks, out.size);
    let cleaned = VisibleTracks::new(tracks, size);
    say!(
        "{} tracks over {} frames: {} visible observations ({:.1} per frame)",
        tracks.points,
        tracks.frames,
        cleaned.len(),
        cleaned.len() as f64 / tracks.frames as f64
    );
    say!(
        "outputs in {} (overlay/ and overlay_strip.png)",
        a.out.display()
    );
    Ok(())
}
