//! Point tracking with TAPIR / BootsTAPIR (Google DeepMind's tapnet).
//!
//! So far: the checkpoint side (which variant a file is, every tensor it
//! must hold, the errors for files that do not fit) and the per-frame
//! feature extractor. Query features, the cost volume and the PIPs
//! refinement are the rest of issue 6.

#![deny(missing_docs)]

pub mod backbone;
pub mod config;
pub mod cost_volume;
pub mod refine;
pub mod tracker;

pub use backbone::{Backbone, FeatureGrids};
pub use config::{TapirConfig, TapirVariant, TrackError};
pub use refine::PatchSampling;
pub use tracker::{default_resolutions, Clip, Tapir, TrackOptions, Tracker, Tracks};

pub(crate) fn uniform_layouts() -> Vec<(&'static crate::gpu::Shader, &'static str, usize)> {
    let mut v = cost_volume::uniform_layouts();
    v.extend(refine::uniform_layouts());
    v
}
