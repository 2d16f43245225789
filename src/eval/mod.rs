//! Trajectory evaluation: Umeyama alignment, the absolute and relative pose
//! errors as `evo` computes them (checked against `evo` fixtures in the
//! tests), and the evaluation figure. Trajectories themselves are
//! [`crate::geometry`].

pub mod metrics;
pub mod plot;
pub mod tracks;

pub use metrics::{
    absolute_error, align, relative_error, umeyama, Alignment, ErrorStats, EvalError, PoseErrors,
};
