//! `splatting-tapir track`: TAPIR / BootsTAPIR point tracks through a folder
//! of frames or a video.

use std::path::PathBuf;

use anyhow::bail;
use indicatif::{ProgressBar, ProgressStyle};

use splatting_tapir::fileio::write_png;
use splatting_tapir::frames::{FrameSource, VideoTools};
use splatting_tapir::gpu::GpuContext;
use splatting_tapir::pipeline::StageCache;
use splatting_tapir::seeded::fnv1a_bytes;
use splatting_tapir::track::overlay::{self, OverlayStyle};
use splatting_tapir::track::{
    encode_queries, files, read_queries, Clip, PatchSampling, Query, QuerySpec, Tapir,
    TapirVariant, Temporal, TrackOptions, Tracker, Tracks, VisibleTracks,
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

/// Options of the `track` command.
#[derive(clap::Args)]
pub struct TrackArgs {
    /// Checkpoint converted to safetensors (tools/convert_tapir.py): TAPIR or BootsTAPIR,
    /// told apart by the tensor shapes.
    #[arg(long)]
    weights: PathBuf,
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
    /// Softmax temperature of the cost volume: 20 is the torch code's default and what
    /// TAPIR was trained with; the JAX BootsTAPIR config uses 10.
    #[arg(long, default_value_t = 20.0)]
    temperature: f32,
    /// Queries per chunk (results do not depend on it; memory does).
    #[arg(long, default_value_t = 64)]
    chunk: usize,
    /// Sample correlation patches as the torch port does (x normalised by the grid height;
    /// differs from the JAX model on non-square inputs).
    #[arg(long)]
    torch_sampling: bool,
    /// A folder of frames (natural order) or a video (needs ffmpeg).
    input: PathBuf,
    #[command(flatten)]
    frames: super::FrameSelection,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Recompute even if the outputs of the same run exist.
    #[arg(long)]
    overwrite: bool,
}

/// Runs the command.
pub fn run(ctx: &GpuContext, a: TrackArgs) -> anyhow::Result<()> {
    let source = FrameSource::open(&a.input, &VideoTools::default())?;
    let options = a.frames.options();
    let mut frames = Vec::new();
    for f in source.frames(&options)? {
        frames.push(f?.image);
    }
    let clip = Clip::new(frames)?;
    let (t, size) = (clip.len(), clip.size());
    let queries = match &a.queries {
        Some(path) => read_queries(path)?,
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
        bail!("no query points");
    }
    let variant = a.variant.map(TapirVariant::from);
    // A re-run with the same weights, frames and settings reuses the outputs.
    let inputs = serde_json::json!({
        "weights": a.weights.canonicalize().unwrap_or(a.weights.clone()),
        "weights_bytes": std::fs::metadata(&a.weights).map(|m| m.len()).unwrap_or(0),
        "input": a.input.canonicalize().unwrap_or(a.input.clone()),
        "frames": t, "height": size.height, "width": size.width,
        "stride": options.stride, "max_frames": options.max_frames, "temperature": a.temperature,
        "torch_sampling": a.torch_sampling, "variant": format!("{variant:?}"),
        "queries_fnv1a": fnv1a_bytes(&encode_queries(&queries)),
    });
    let mut cache = StageCache::open(&a.out, "track", &inputs)?;
    if a.overwrite {
        cache.invalidate(&inputs)?;
    }
    let reused = (|| {
        let [tr, occ, exp] = [0, 1, 2].map(|i| cache.read(files::OUTPUTS[i]));
        files::OUTPUTS[3..]
            .iter()
            .all(|o| cache.reusable(o))
            .then_some(())?;
        files::decode([&tr?, &occ?, &exp?], queries.len(), t).ok()
    })();
    let tracks = match reused {
        Some(tracks) => {
            println!(
                "reusing the tracks in {} (same weights, frames and queries)",
                a.out.display()
            );
            tracks
        }
        None => {
            let tracks = compute(ctx, &a, variant, &clip, &queries)?;
            for (name, bytes) in files::encode(&tracks, &queries) {
                cache.write(name, &bytes)?;
            }
            tracks
        }
    };
    let cleaned = VisibleTracks::new(&tracks, size);
    println!(
        "{} tracks over {t} frames: {} visible observations ({:.1} per frame)",
        tracks.points,
        cleaned.len(),
        cleaned.len() as f64 / t as f64
    );
    let drawn = overlay::draw(clip.frames(), &tracks, &queries, &OverlayStyle::default());
    let dir = a.out.join("overlay");
    std::fs::create_dir_all(&dir)?;
    for (i, f) in drawn.iter().enumerate() {
        write_png(&dir.join(format!("frame_{i:06}.png")), f)?;
    }
    write_png(&a.out.join("overlay_strip.png"), &overlay::strip(&drawn, 6))?;
    println!(
        "outputs in {} (overlay/ and overlay_strip.png)",
        a.out.display()
    );
    Ok(())
}

fn compute(
    ctx: &GpuContext,
    a: &TrackArgs,
    variant: Option<TapirVariant>,
    clip: &Clip,
    queries: &[Query],
) -> anyhow::Result<Tracks> {
    let mut model = Tapir::load(ctx, &a.weights, variant, Temporal::Offline)?;
    model.config_mut().softmax_temperature = a.temperature;
    let options = TrackOptions {
        query_chunk_size: a.chunk,
        sampling: if a.torch_sampling {
            PatchSampling::TorchHeightOnly
        } else {
            PatchSampling::Raster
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
