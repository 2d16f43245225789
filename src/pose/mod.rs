//! Camera pose estimation.

pub mod simsync;
