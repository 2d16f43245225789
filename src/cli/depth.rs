//! `splatting-tapir depth`: Depth-Anything over an image or a folder of frames.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};

use splatting_tapir::depth::{
    output, ConfigSource, DepthEstimator, DepthKind, DepthMap, Preprocess, SizeRule, Version,
};
use splatting_tapir::frames::{is_image, FrameSource, VideoTools};
use splatting_tapir::gpu::GpuContext;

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
    /// Input size rule: `hf` (transformers) or `lower-bound` (the original repositories).
    #[arg(long)]
    rule: Option<String>,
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
    /// Recompute frames whose outputs already exist.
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
            Frames::Source(frames) => frames.next().map(|f| {
                let f = f?;
                // Folder frames keep their file stem; video frames are numbered.
                let stem = match f.name.split_once('#') {
                    Some(_) => format!("frame_{:06}", f.index),
                    None => Path::new(&f.name)
                        .file_stem()
                        .unwrap_or_default()
                        .to_string_lossy()
                        .into_owned(),
                };
                Ok((stem, f.image))
            }),
        }
    }
}

/// Runs the command.
pub fn run(ctx: &GpuContext, a: DepthArgs) -> anyhow::Result<()> {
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
    if let Some(rule) = &a.rule {
        estimator.preprocess.rule = match rule.as_str() {
            "hf" => SizeRule::HuggingFace,
            "lower-bound" => SizeRule::LowerBound,
            other => bail!("--rule '{other}': expected hf or lower-bound"),
        };
    }
    estimator.preprocess = Preprocess {
        target: a.size,
        ..estimator.preprocess
    };
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let bar = ProgressBar::new(count as u64).with_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} frames, {elapsed} (eta {eta}) {msg}")
            .expect("valid template"),
    );
    // Three stages so the GPU is not idle while frames are decoded and
    // prepared, or while results are encoded and written: a reader thread, the
    // GPU on this thread, a writer thread, joined by short queues.
    let outputs =
        |stem: &str| ["npy", "png", "preview.png"].map(|ext| a.out.join(format!("{stem}.{ext}")));
    let preprocess = estimator.preprocess;
    let (mut done, mut skipped) = (0, 0);
    std::thread::scope(|scope| -> anyhow::Result<()> {
        let (to_gpu, from_reader) = std::sync::mpsc::sync_channel(2);
        let (to_writer, from_gpu) = std::sync::mpsc::sync_channel::<(String, DepthMap)>(2);
        scope.spawn(move || {
            for frame in inputs {
                let job = frame.map(|(stem, image)| {
                    let exists = outputs(&stem).iter().all(|p| p.exists());
                    let prepared = (a.overwrite || !exists).then(|| preprocess.prepare(&image));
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
                output::write_npy(&map, &npy)?;
                output::write_png16(&map, &png)?;
                output::write_preview(&map, &preview)?;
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
        println!(
            "{skipped} frames already done in {} (--overwrite recomputes them)",
            a.out.display()
        );
    }
    println!("{done} depth maps written to {}", a.out.display());
    Ok(())
}
