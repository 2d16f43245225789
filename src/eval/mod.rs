//! Trajectories and their evaluation: TUM-format I/O, Umeyama alignment and
//! the absolute and relative pose errors as `evo` computes them (checked
//! against `evo` fixtures in the tests).

pub mod metrics;
pub mod plot;
pub mod trajectory;

pub use metrics::{
    absolute_error, align, relative_error, umeyama, Alignment, ErrorStats, EvalError, PoseErrors,
};
pub use trajectory::{Pose, Trajectory, TrajectoryError};
