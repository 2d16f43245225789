//! Point tracking with TAPIR / BootsTAPIR (Google DeepMind's tapnet).
//!
//! The checkpoint side ([`config`]: which variant a file is, every tensor it
//! must hold, the errors for files that do not fit), the per-frame feature
//! extractor ([`backbone`]), the cost-volume estimate ([`cost_volume`]), the
//! PIPs refinement ([`refine`]), the whole tracker over query chunks and
//! frame slabs ([`tracker`]), the causal model fed frame by frame
//! ([`online`]), query points and the cleaning of the output
//! ([`points`]), and drawing ([`overlay`]).

#![deny(missing_docs)]

pub mod backbone;
pub mod clip;
pub mod config;
pub mod cost_volume;
pub mod files;
pub mod klt;
pub mod online;
pub mod overlay;
pub mod points;
pub mod refine;
pub mod sift;
pub mod tracker;

pub use backbone::{Backbone, FeatureGrids, FrameResize};
pub use clip::{Clip, PointTracker, Query, Tracks};
pub use config::{TapirConfig, TapirVariant, Temporal, TrackError};
pub use online::OnlineTracker;
pub use points::{
    check_queries, encode_queries, read_queries, Observation, QuerySpec, TrackId, VisibleTracks,
};
pub use refine::PatchSampling;
pub use tracker::{default_resolutions, Tapir, TrackOptions, TrackTimes, Tracker};
