//! The `depth` command's stage: Depth-Anything over one image, a folder of
//! frames or a video, each map written as `<stem>.npy` (metres or relative
//! inverse depth, as the checkpoint gives), `<stem>.png` (16-bit) and
//! `<stem>.preview.png`, through the same overlapped loop as the run's
//! model depth ([`estimate_into`]); finished maps are reused on a re-run.

use std::path::{Path, PathBuf};

use super::estimate_into;
use crate::depth::{output, ConfigSource, DepthEstimator, DepthKind, SizeRule, Version};
use crate::frames::{decode_upright, is_image, FrameError, FrameOptions, FrameSource, VideoTools};
use crate::gpu::GpuContext;
use crate::pipeline::{file_identity, PipelineError, StageCache};

/// How the `depth` command estimates.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthMapsOptions {
    /// The checkpoint.
    pub weights: PathBuf,
    /// Hugging Face `config.json` (`None`: beside the weights, else
    /// inferred from the tensor shapes with `v1` and `metric`).
    pub config: Option<PathBuf>,
    /// Without a config: the checkpoint is Depth-Anything V1.
    pub v1: bool,
    /// Without a config: the checkpoint is metric with this maximum depth.
    pub metric: Option<f32>,
    /// The input size rule (`None`: the one the checkpoint implies).
    pub rule: Option<SizeRule>,
    /// Target side of the network input.
    pub size: usize,
    /// The frames taken from a folder or video.
    pub frames: FrameOptions,
    /// Recompute maps that exist.
    pub overwrite: bool,
}

/// What [`depth_maps`] did.
pub struct DepthMapsOutput {
    /// Maps computed.
    pub computed: usize,
    /// Maps found finished and kept.
    pub reused: usize,
}

fn fail(msg: String) -> PipelineError {
    PipelineError {
        stage: "depth",
        msg,
    }
}

/// Depth maps of every frame of `input` into the folder `out`;
/// `progress(done, total, stem)` per frame.
pub fn depth_maps(
    ctx: &GpuContext,
    input: &Path,
    options: &DepthMapsOptions,
    out: &Path,
    progress: &mut dyn FnMut(usize, usize, &str),
) -> Result<DepthMapsOutput, PipelineError> {
    let (count, frames) = frames(input, &options.frames)?;
    let source = match &options.config {
        Some(p) => ConfigSource::HfJson(p),
        None => ConfigSource::Infer(
            if options.v1 { Version::V1 } else { Version::V2 },
            match options.metric {
                Some(max_depth) => DepthKind::Metric { max_depth },
                None => DepthKind::Relative,
            },
        ),
    };
    let mut estimator =
        DepthEstimator::load(ctx, &options.weights, source).map_err(|e| fail(e.to_string()))?;
    if let Some(rule) = options.rule {
        estimator.preprocess.rule = rule;
    }
    estimator.preprocess.target = options.size;
    // A re-run with the same checkpoint, input and settings reuses the maps
    // that were finished and are still intact.
    let key = serde_json::json!({
        "weights": file_identity(&options.weights),
        "config": format!("{:?}", estimator.model().config()),
        "preprocess": format!("{:?}", estimator.preprocess),
        "input": input.canonicalize().unwrap_or(input.to_path_buf()),
        "stride": options.frames.stride,
    });
    let mut cache = StageCache::open(out, "depth", &key).map_err(|e| fail(e.to_string()))?;
    if options.overwrite {
        cache.invalidate(&key).map_err(|e| fail(e.to_string()))?;
    }
    let names = |stem: &str| {
        ["npy", "png", "preview.png"]
            .map(|ext| format!("{stem}.{ext}"))
            .to_vec()
    };
    let mut done = 0;
    let (computed, reused) = estimate_into(
        ctx,
        &estimator,
        frames,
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
            done += 1;
            progress(done, count, stem)
        },
    )?;
    Ok(DepthMapsOutput { computed, reused })
}

/// How many frames will come, and the frames with the output stem of each.
fn frames(input: &Path, options: &FrameOptions) -> Result<(usize, Frames), PipelineError> {
    if input.is_file() && is_image(input) {
        let image = decode_upright(input)
            .map_err(|e| fail(format!("cannot read frame {}: {e}", input.display())))?;
        let stem = input.file_stem().unwrap_or_default().to_string_lossy();
        return Ok((1, Frames::One(Some((stem.into_owned(), image)))));
    }
    let open = || -> Result<_, FrameError> {
        let source = FrameSource::open(input, &VideoTools::default())?;
        let count = options.select(source.len())?.len();
        Ok((count, Frames::Source(source.frames(options)?)))
    };
    open().map_err(|e| fail(e.to_string()))
}

/// A single image or a frame source; yields (output stem, pixels).
enum Frames {
    One(Option<(String, image::RgbImage)>),
    Source(crate::frames::Frames),
}

impl Iterator for Frames {
    type Item = Result<(String, image::RgbImage), FrameError>;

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
