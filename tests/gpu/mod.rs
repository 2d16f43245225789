//! The engine: context, shaders and the kernel registry, weights.

mod context;
mod shaders;
mod weights;
