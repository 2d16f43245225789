//! `splatting-tapir depth`: Depth-Anything over an image or a folder of frames.

use std::path::{Path, PathBuf};

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};

use splatting_tapir::depth::{
    output, ConfigSource, DepthEstimator, DepthKind, Preprocess, SizeRule, Version,
};
use splatting_tapir::fileio::OutputFolder;
use splatting_tapir::frames::{is_image, FrameSource, VideoTools};
use splatting_tapir::gpu::GpuContext;
use splatting_tapir::pipeline::depth::estimate_into;
use splatting_tapir::pipeline::{file_identity, StageCache};

/// The input size rules, as the command line names them.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Rule {
    /// transformers' rule.
    Hf,
    /// The original repositories' rule.
    LowerBound,
}

impl From<Rule> for SizeRule {
    fn from(r: Rule) -> Self {
        match r {
            Rule::Hf => SizeRule::HuggingFace,
            Rule::LowerBound => SizeRule::LowerBound,
        }
    }
}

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
    rule: Option<Rule>,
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

/// How many frames will come, and the frames with the output stem of each.
fn frames(input: &Path, a: &DepthArgs) -> anyhow::Result<(usize, Frames)> {
    if input.is_file() && is_image(input) {
        let image = splatting_tapir::frames::decode_upright(input)
            .with_context(|| format!("cannot read frame {}", input.display()))?;
        let stem = input.file_stem().unwrap_or_default().to_string_lossy();
        return Ok((1, Frames::One(Some((stem.into_owned(), image)))));
    }
    let source = FrameSource::open(input, &VideoTools::default())?;
    let options = a.frames.options();
    let count = options.select(source.len())?.len();
    Ok((count, Frames::Source(source.frames(&options)?)))
}

/// A single image or a frame source; yields (output stem, pixels).
enum Frames {
    One(Option<(String, image::RgbImage)>),
    Source(splatting_tapir::frames::Frames),
}

impl Iterator for Frames {
    type Item = Result<(String, image::RgbImage), splatting_tapir::frames::FrameError>;

    fn next(&mut self) -> Option<Self::Item> {
        match self {
            Frames::One(one) => one.take().map(Ok),
            // Folder frames keep their file stem; video frames are numbered.
            Frames::Source(frames) => frames.next().map(|f| {
                let f = f?;
                Ok((f.id.stem, f.image))
            }),
        }
    }
}

/// Runs the command: the output folder is checked first, and removed
/// again if the command fails before writing anything into it.
pub fn run(ctx: &GpuContext, a: DepthArgs) -> anyhow::Result<()> {
    let folder = OutputFolder::open(&a.out, Some(&a.input), "depth", a.overwrite)?;
    run_in(ctx, a)?;
    folder.finish()?;
    Ok(())
}

fn run_in(ctx: &GpuContext, a: DepthArgs) -> anyhow::Result<()> {
    let (count, inputs) = frames(&a.input, &a)?;
    let source = match &a.config {
        Some(p) => ConfigSource::HfJson(p),
        None => ConfigSource::Infer(
            if a.v1 { Version::V1 } else { Version::V2 },
            match a.metric {
                Some(max_depth) => DepthKind::Metric { max_depth },
                None => DepthKind::Relative,
            },
        ),
    };
    let mut estimator = DepthEstimator::load(ctx, &a.weights, source)?;
    if let Some(rule) = a.rule {
        estimator.preprocess.rule = rule.into();
    }
    estimator.preprocess = Preprocess {
        target: a.size,
        ..estimator.preprocess
    };
    // A re-run with the same checkpoint, input and settings reuses the maps
    // that were finished and are still intact.
    let key = serde_json::json!({
        "weights": file_identity(&a.weights),
        "config": format!("{:?}", estimator.model().config()),
        "preprocess": format!("{:?}", estimator.preprocess),
        "input": a.input.canonicalize().unwrap_or(a.input.clone()),
        "stride": a.frames.options().stride,
    });
    let mut cache = StageCache::open(&a.out, "depth", &key)?;
    if a.overwrite {
        cache.invalidate(&key)?;
    }
    let bar = ProgressBar::new(count as u64).with_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} frames, {elapsed} (eta {eta}) {msg}")
            .expect("valid template"),
    );
    let names = |stem: &str| {
        ["npy", "png", "preview.png"]
            .map(|ext| format!("{stem}.{ext}"))
            .to_vec()
    };
    let (done, skipped) = estimate_into(
        ctx,
        &estimator,
        inputs,
        &mut cache,
        &names,
        &|stem, map| {
            let bytes = [
                output::encode_npy(map),
                output::encode_png16(map).map_err(|e| e.to_string())?,
                output::encode_preview(map).map_err(|e| e.to_string())?,
            ];
            Ok(names(stem).into_iter().zip(bytes).collect())
        },
        &mut |stem, _| {
            bar.inc(1);
            bar.set_message(stem.to_string());
        },
    )?;
    bar.finish_and_clear();
    if skipped > 0 {
        say!(
            "{skipped} frames already done in {} (--overwrite recomputes them)",
            a.out.display()
        );
    }
    say!("{done} depth maps written to {}", a.out.display());
    Ok(())
}
