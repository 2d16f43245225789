//! `splatting-tapir depth`: Depth-Anything over an image or a folder of frames.

use std::path::{Path, PathBuf};

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};

use splatting_tapir::depth::{
    output, ConfigSource, DepthEstimator, DepthKind, DepthMap, Preprocess, SizeRule, Version,
};
use splatting_tapir::fileio::OutputFolder;
use splatting_tapir::frames::{is_image, FrameSource, VideoTools};
use splatting_tapir::gpu::GpuContext;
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
        let image = image::open(input)
            .with_context(|| format!("cannot read frame {}", input.display()))?
            .to_rgb8();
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
    type Item = anyhow::Result<(String, image::RgbImage)>;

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
    let cache = std::sync::Mutex::new(cache);
    let bar = ProgressBar::new(count as u64).with_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} frames, {elapsed} (eta {eta}) {msg}")
            .expect("valid template"),
    );
    // Three stages so the GPU is not idle while frames are decoded and
    // prepared, or while results are encoded and written: a reader thread, the
    // GPU on this thread, a writer thread, joined by short queues.
    let outputs = |stem: &str| ["npy", "png", "preview.png"].map(|ext| format!("{stem}.{ext}"));
    let cache = &cache;
    let lock = || cache.lock().unwrap_or_else(|p| p.into_inner());
    let preprocess = estimator.preprocess;
    let (mut done, mut skipped) = (0, 0);
    std::thread::scope(|scope| -> anyhow::Result<()> {
        let (to_gpu, from_reader) = std::sync::mpsc::sync_channel(2);
        let (to_writer, from_gpu) = std::sync::mpsc::sync_channel::<(String, DepthMap)>(2);
        scope.spawn(move || {
            for frame in inputs {
                let job = frame.map(|(stem, image)| {
                    let done = outputs(&stem).iter().all(|o| lock().reusable(o));
                    let prepared = (!done).then(|| preprocess.prepare(&image));
                    (stem, prepared)
                });
                let failed = job.is_err();
                if to_gpu.send(job).is_err() || failed {
                    break;
                }
            }
        });
        let writer = scope.spawn(move || -> anyhow::Result<()> {
            for (stem, map) in from_gpu {
                let [npy, png, preview] = outputs(&stem);
                let encoded = [
                    output::encode_npy(&map),
                    output::encode_png16(&map)?,
                    output::encode_preview(&map)?,
                ];
                let mut cache = lock();
                for (name, bytes) in [npy, png, preview].iter().zip(encoded) {
                    cache.write(name, &bytes)?;
                }
            }
            Ok(())
        });
        let gpu = (|| -> anyhow::Result<()> {
            for job in from_reader {
                let (stem, prepared) = job?;
                bar.inc(1);
                let Some(prepared) = prepared else {
                    skipped += 1;
                    continue;
                };
                bar.set_message(stem.clone());
                let map = estimator.infer(ctx, &prepared)?;
                done += 1;
                if to_writer.send((stem, map)).is_err() {
                    break; // the writer failed; its error is reported below
                }
            }
            Ok(())
        })();
        drop(to_writer);
        let written = writer.join().expect("writer thread panicked");
        gpu.and(written)
    })?;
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
