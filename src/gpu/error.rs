//! Typed errors of the GPU engine.

use thiserror::Error;

/// Everything that can go wrong in the GPU engine, with enough context to act on it.
#[derive(Debug, Error)]
pub enum GpuError {
    /// No usable adapter was found (or none matched the requested override).
    #[error(
        "no GPU adapter found{filter}. Adapters seen: {seen}. \
         Install a Vulkan driver: for a CPU-only machine, lavapipe \
         (Debian/Ubuntu: `apt-get install -y mesa-vulkan-drivers`); \
         set WGPU_BACKEND=vulkan and SPLATTING_TAPIR_ADAPTER=<name substring> to choose one"
    )]
    NoAdapter {
        /// Description of the active filter (empty if none).
        filter: String,
        /// Names of the adapters that were enumerated.
        seen: String,
    },
    /// The adapter refused to create a device.
    #[error("the adapter '{adapter}' could not create a device: {source}")]
    RequestDevice {
        /// Adapter name.
        adapter: String,
        /// wgpu's error.
        source: wgpu::RequestDeviceError,
    },
    /// A tensor does not fit the device's storage-binding limit and the op cannot split it.
    #[error(
        "{what} needs a {bytes}-byte storage binding but this device's max_storage_buffer_binding_size \
         is {limit} bytes; process it in smaller pieces (e.g. fewer frames or points per chunk)"
    )]
    BindingTooLarge {
        /// Which tensor or op.
        what: String,
        /// Size requested.
        bytes: u64,
        /// The device limit.
        limit: u64,
    },
    /// A buffer larger than the device allows.
    #[error(
        "{what} needs a {bytes}-byte buffer but this device's max_buffer_size is {limit} bytes"
    )]
    BufferTooLarge {
        /// Which tensor.
        what: String,
        /// Size requested.
        bytes: u64,
        /// The device limit.
        limit: u64,
    },
    /// An invocation would loop longer than the CPU adapter runs it.
    #[error(
        "{what} needs {iterations} loop iterations per GPU invocation; llvmpipe stops at {limit} \
         without an error, so this is refused: use a GPU adapter or smaller inputs"
    )]
    LoopBudget {
        /// Which op.
        what: String,
        /// Iterations needed.
        iterations: u64,
        /// The budget.
        limit: u64,
    },
    /// Shapes that an op cannot accept.
    #[error("{op}: {msg}")]
    Shape {
        /// The op.
        op: &'static str,
        /// What is wrong.
        msg: String,
    },
    /// A shader failed to parse or validate (a bug in the engine, reported with naga's message).
    #[error("shader '{name}' is invalid: {msg}")]
    Shader {
        /// Shader file name.
        name: &'static str,
        /// naga's diagnostic.
        msg: String,
    },
    /// Mapping a buffer for readback failed.
    #[error("GPU readback failed: {0}")]
    Readback(String),
    /// The device reported a validation or out-of-memory error.
    #[error("GPU error in {context}: {msg}")]
    Device {
        /// What was being done.
        context: String,
        /// wgpu's message.
        msg: String,
    },
}

impl GpuError {
    /// Shorthand for a [`GpuError::Shape`] error.
    pub fn shape(op: &'static str, msg: impl Into<String>) -> Self {
        GpuError::Shape {
            op,
            msg: msg.into(),
        }
    }
}

/// Result type of the GPU engine.
pub type Result<T, E = GpuError> = std::result::Result<T, E>;
