//! Camera pose estimation.

#![deny(missing_docs)]

pub mod simsync;
