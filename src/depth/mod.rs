//! Monocular depth: Depth-Anything V1/V2 (relative and metric) as WGSL
//! inference on the engine's ops, loading the published safetensors.
//!
//! [`DepthEstimator`] is the stage the pipeline uses: an RGB frame in, a depth
//! map at the frame's resolution out. [`DepthModel`] is the network itself,
//! for callers that prepare their own input tensors.

#![deny(missing_docs)]

pub mod config;
pub mod model;
pub mod naming;
pub mod output;
pub mod preprocess;

use std::path::{Path, PathBuf};

use image::RgbImage;
use thiserror::Error;

pub use config::{DepthConfig, DepthKind, EncoderSize, Version};
pub use model::{DepthModel, PosInterpolation, Stages};
pub use naming::Naming;
pub use preprocess::{Prepared, Preprocess, SizeRule};

pub use crate::geometry::DepthMap;
use crate::gpu::{GpuContext, GpuError, Tensor, WeightError, Weights};
use crate::ops::Resize;

/// Everything that can go wrong in the depth stage, naming the file involved.
#[derive(Debug, Error)]
pub enum DepthError {
    /// The weights file is missing a tensor, has a wrong shape, or is damaged.
    #[error(transparent)]
    Weights(#[from] WeightError),
    /// The configuration is invalid or does not describe the weights.
    #[error("{path}: {msg}")]
    Config {
        /// The config or weights file.
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
    /// A file could not be read or written.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: PathBuf,
        /// OS error.
        error: std::io::Error,
    },
    /// An output could not be written.
    #[error(transparent)]
    File(#[from] crate::fileio::FileError),
    /// An input has the wrong shape or size.
    #[error("depth input: {0}")]
    Input(String),
    /// The GPU failed.
    #[error(transparent)]
    Gpu(#[from] GpuError),
}

/// How the prediction is resized back to the frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Postprocess {
    /// transformers' `post_process_depth_estimation`: bicubic, align_corners=False.
    Bicubic,
    /// The original `infer_image`: bilinear, align_corners=True.
    Bilinear,
}

/// Where to find the configuration when a caller gives none.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ConfigSource<'a> {
    /// A Hugging Face `config.json`.
    HfJson(&'a Path),
    /// `config.json` beside the weights if present, else inferred from the
    /// tensor shapes with this version and head.
    Infer(Version, DepthKind),
}

/// The depth stage: weights uploaded once, any number of frames through it.
pub struct DepthEstimator {
    model: DepthModel,
    /// Input sizing.
    pub preprocess: Preprocess,
    /// Output resizing.
    pub postprocess: Postprocess,
}

impl DepthEstimator {
    /// Opens `weights`, resolves the configuration and uploads the model.
    /// Naming decides the defaults that differ between the two code bases
    /// (position-embedding interpolation, input rule, output resize).
    pub fn load(
        ctx: &GpuContext,
        weights: impl AsRef<Path>,
        config: ConfigSource<'_>,
    ) -> Result<Self, DepthError> {
        let weights = Weights::open(weights.as_ref())?;
        let config = match config {
            ConfigSource::HfJson(p) => DepthConfig::read_hf_json(p)?,
            ConfigSource::Infer(version, kind) => {
                let beside = weights.path().with_file_name("config.json");
                if beside.exists() {
                    log::info!("using {}", beside.display());
                    DepthConfig::read_hf_json(&beside)?
                } else {
                    DepthConfig::infer(&weights, version, kind)?
                }
            }
        };
        let model = DepthModel::load(ctx, &weights, config, None)?;
        let (preprocess, postprocess) = match model.naming() {
            Naming::HuggingFace => (Preprocess::default(), Postprocess::Bicubic),
            Naming::Original => (
                Preprocess {
                    rule: SizeRule::LowerBound,
                    target: 518,
                },
                Postprocess::Bilinear,
            ),
        };
        Ok(Self {
            model,
            preprocess,
            postprocess,
        })
    }

    /// Wraps an already loaded model with the Hugging Face defaults.
    pub fn from_model(model: DepthModel) -> Self {
        Self {
            model,
            preprocess: Preprocess::default(),
            postprocess: Postprocess::Bicubic,
        }
    }

    /// The network.
    pub fn model(&self) -> &DepthModel {
        &self.model
    }

    /// Depth for one frame, at the frame's resolution.
    pub fn predict(&self, ctx: &GpuContext, image: &RgbImage) -> Result<DepthMap, DepthError> {
        self.infer(ctx, &self.preprocess.prepare(image))
    }

    /// The GPU part of [`DepthEstimator::predict`], for frame loops that
    /// prepare the next frame on another thread ([`Preprocess::prepare`]).
    pub fn infer(&self, ctx: &GpuContext, frame: &Prepared) -> Result<DepthMap, DepthError> {
        let (h, w) = frame.input_size;
        let input = Tensor::from_slice(ctx, &frame.pixels, &[1, 3, h, w])?;
        let raw = self.model.forward(ctx, &input)?;
        let (fh, fw) = frame.frame_size;
        let resize = match self.postprocess {
            Postprocess::Bicubic => Resize::bicubic((fh, fw)),
            Postprocess::Bilinear => Resize::bilinear((fh, fw), true),
        };
        let depth = resize.forward(ctx, &raw.reshape(&[1, 1, h, w])?)?;
        // Like transformers, no clamp after the bicubic: it can overshoot slightly.
        Ok(DepthMap {
            width: fw,
            height: fh,
            data: depth.to_vec(ctx)?,
            unit: self.model.config().kind.unit(),
        })
    }
}
