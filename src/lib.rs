//! splatting-tapir: video to camera poses, point cloud and a 3D Gaussian
//! Splatting scene, on the GPU through wgpu.
//!
//! The [`gpu`] module is the compute engine every network and the splat
//! rasterizer are written on; [`ops`] holds its kernels, each with a CPU
//! reference beside it; [`pose`] holds SIM-Sync, the certifiable Sim(3)
//! synchronisation that turns lifted tracks into camera poses (CPU);
//! [`depth`] is Depth-Anything on the engine.

pub mod datasets;
pub mod depth;
pub mod eval;
pub mod export;
pub mod fileio;
pub mod frames;
pub mod geometry;
pub mod gpu;
pub mod lift;
pub mod npy;
pub mod ops;
pub mod pipeline;
pub mod pose;
pub mod seeded;
pub mod selftest;
pub mod sfm;
pub mod splat;
pub mod synth;
pub mod track;
pub mod view;

pub use gpu::{ContextOptions, GpuContext, GpuError, Tensor};
