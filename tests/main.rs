//! One integration-test binary (link time dominates on small machines),
//! nested as `src/` is: each module covers the part of the library it names.

mod architecture;
mod cli;
mod common;
mod datasets;
mod depth;
mod errors;
mod eval;
mod eval_tracks;
mod export;
mod frames;
mod fuzz;
mod geometry;
mod gpu;
mod ops;
mod pipeline;
mod pose;
mod sfm;
mod splat;
mod synth;
mod track;
mod view;
