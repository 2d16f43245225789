//! The geometry vocabulary.

mod camera;
