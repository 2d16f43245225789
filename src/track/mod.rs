//! Point tracking with TAPIR / BootsTAPIR (Google DeepMind's tapnet).
//!
//! So far: the checkpoint side — which variant a file is, every tensor it
//! must hold, and the errors for files that do not fit. The WGSL inference
//! is the rest of issue 6.

#![deny(missing_docs)]

pub mod config;

pub use config::{TapirConfig, TapirVariant, TrackError};
