//! One integration-test binary (link time dominates on small machines); each
//! module covers one part of the engine.

mod common;
mod context;
mod elementwise;
mod matmul;
mod shaders;
