//! One integration-test binary (link time dominates on small machines); each
//! module covers one part of the engine.

mod attention;
mod camera;
mod common;
mod context;
mod conv;
mod datasets;
mod depth;
mod elementwise;
mod eval;
mod export;
mod frames;
mod layout;
mod matmul;
mod reduce;
mod resample;
mod shaders;
mod simsync;
mod synth;
mod track;
mod weights;
