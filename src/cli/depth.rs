//! `splatting-tapir depth`: Depth-Anything over an image or a folder of frames.

use std::path::PathBuf;

use indicatif::{ProgressBar, ProgressStyle};

use splatting_tapir::depth::SizeRule;
use splatting_tapir::fileio::OutputFolder;
use splatting_tapir::gpu::GpuContext;
use splatting_tapir::pipeline::depth::command::{depth_maps, DepthMapsOptions};

/// Options of the `depth` command.
#[derive(clap::Args)]
pub struct DepthArgs {
    /// Checkpoint: a Hugging Face `model.safetensors` or a converted original checkpoint.
    #[arg(long)]
    weights: PathBuf,
    /// Hugging Face config.json (default: the one beside --weights, else inferred from the
    /// tensor shapes with --v1 / --metric).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Without a config.json: the checkpoint is Depth-Anything V1 (last four layers tapped).
    #[arg(long)]
    v1: bool,
    /// Without a config.json: the checkpoint is metric with this maximum depth in metres
    /// (V2 Metric-Indoor 20, Metric-Outdoor 80).
    #[arg(long)]
    metric: Option<f32>,
    /// Input size rule (default: the one the checkpoint's naming implies).
    #[arg(long, value_enum)]
    rule: Option<SizeRule>,
    /// Target side of the network input.
    #[arg(long, default_value_t = 518)]
    size: usize,
    /// An image, a folder of images (natural order), or a video (needs ffmpeg).
    input: PathBuf,
    #[command(flatten)]
    frames: super::FrameSelection,
    /// Output folder: <stem>.npy, <stem>.png (16-bit), <stem>.preview.png per frame.
    #[arg(long)]
    out: PathBuf,
    /// Recompute frames whose outputs already exist, and write into a
    /// non-empty folder that `depth` did not make (files of the same name are
    /// replaced; nothing else is deleted).
    #[arg(long)]
    overwrite: bool,
}

/// Runs the command: the output folder is checked first, and removed
/// again if the command fails before writing anything into it.
pub fn run(ctx: &GpuContext, a: DepthArgs) -> anyhow::Result<()> {
    let folder = OutputFolder::open(&a.out, Some(&a.input), "depth", a.overwrite)?;
    let options = DepthMapsOptions {
        weights: a.weights.clone(),
        config: a.config.clone(),
        v1: a.v1,
        metric: a.metric,
        rule: a.rule,
        size: a.size,
        frames: a.frames.options(),
        overwrite: a.overwrite,
    };
    let bar = ProgressBar::new(1).with_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} frames, {elapsed} (eta {eta}) {msg}")
            .expect("valid template"),
    );
    let done = depth_maps(ctx, &a.input, &options, &a.out, &mut |done, total, stem| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
        bar.set_message(stem.to_string());
    })?;
    bar.finish_and_clear();
    folder.finish()?;
    if done.reused > 0 {
        say!(
            "{} frames already done in {} (--overwrite recomputes them)",
            done.reused,
            a.out.display()
        );
    }
    say!(
        "{} depth maps written to {}",
        done.computed,
        a.out.display()
    );
    Ok(())
}
