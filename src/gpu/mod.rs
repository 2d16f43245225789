//! The GPU compute engine: context, tensors, buffer pool, pipeline cache and weights.

pub mod context;
pub mod error;
pub mod fill;
pub mod kernel;
pub mod pipeline;
pub mod pool;
mod submit;
pub mod synthetic;
pub mod tensor;
pub mod weights;

pub use context::{AdapterClass, ContextOptions, GpuContext, OptionalFeatures};
pub use error::{GpuError, Result};
pub use kernel::{Entry, EntryInfo, Kernel};
pub use pipeline::{KernelSpec, Shader};
pub use submit::KernelTime;
pub use tensor::{Binding, Tensor};
pub use weights::{Scope, WeightError, Weights};
