//! Poses: SIM-Sync and the bundle adjustment after it.

mod refine;
mod simsync;
