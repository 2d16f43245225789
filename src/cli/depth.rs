//! `splatting-tapir depth`: Depth-Anything over an image or a folder of frames.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};

use splatting_tapir::depth::{
    output, ConfigSource, DepthEstimator, DepthKind, Preprocess, SizeRule, Version,
};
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
    /// An image, or a folder of images (processed in natural order).
    input: PathBuf,
    /// Output folder: <stem>.npy, <stem>.png (16-bit), <stem>.preview.png per frame.
    #[arg(long)]
    out: PathBuf,
    /// Recompute frames whose outputs already exist.
    #[arg(long)]
    overwrite: bool,
}

fn is_image(p: &Path) -> bool {
    p.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
}

/// Splits a name into text and number runs so `frame_2` sorts before `frame_10`.
fn natural_key(name: &str) -> Vec<(String, u128)> {
    let mut key = Vec::new();
    let mut chars = name.chars().peekable();
    while let Some(&c) = chars.peek() {
        let digit = c.is_ascii_digit();
        let mut run = String::new();
        while let Some(&c) = chars.peek() {
            if c.is_ascii_digit() != digit {
                break;
            }
            run.push(c);
            chars.next();
        }
        key.push(if digit {
            (String::new(), run.parse().unwrap_or(u128::MAX))
        } else {
            (run, 0)
        });
    }
    key
}

fn inputs(input: &Path) -> anyhow::Result<Vec<PathBuf>> {
    if input.is_file() {
        return Ok(vec![input.to_path_buf()]);
    }
    let entries =
        std::fs::read_dir(input).with_context(|| format!("cannot read {}", input.display()))?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && is_image(p))
        .collect();
    files.sort_by_key(|p| natural_key(&p.file_name().unwrap_or_default().to_string_lossy()));
    if files.is_empty() {
        bail!("{} holds no .png/.jpg images", input.display());
    }
    Ok(files)
}

/// Runs the command.
pub fn run(ctx: &GpuContext, a: DepthArgs) -> anyhow::Result<()> {
    let files = inputs(&a.input)?;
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
    let bar = ProgressBar::new(files.len() as u64).with_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} frames, {elapsed} (eta {eta}) {msg}")
            .expect("valid template"),
    );
    let mut skipped = 0;
    for file in &files {
        let stem = file.file_stem().unwrap_or_default().to_string_lossy();
        let npy = a.out.join(format!("{stem}.npy"));
        let png = a.out.join(format!("{stem}.png"));
        let preview = a.out.join(format!("{stem}.preview.png"));
        if !a.overwrite && npy.exists() && png.exists() && preview.exists() {
            skipped += 1;
            bar.inc(1);
            continue;
        }
        bar.set_message(stem.to_string());
        let image = image::open(file)
            .with_context(|| format!("cannot read frame {}", file.display()))?
            .to_rgb8();
        let map = estimator.predict(ctx, &image)?;
        output::write_npy(&map, &npy)?;
        output::write_png16(&map, &png)?;
        output::write_preview(&map, &preview)?;
        bar.inc(1);
    }
    bar.finish_with_message("done");
    if skipped > 0 {
        println!(
            "{skipped} frames already done in {} (--overwrite recomputes them)",
            a.out.display()
        );
    }
    println!("{} depth maps in {}", files.len(), a.out.display());
    Ok(())
}
