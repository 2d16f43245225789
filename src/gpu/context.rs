//! The GPU context: device, queue, capabilities, pipeline cache, buffer pool and command batching.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use super::error::{GpuError, Result};
use super::pipeline::PipelineCache;
use super::pool::BufferPool;
use super::submit::{Batch, DISPATCHES_PER_SUBMIT, UNIFORM_SLOT_BYTES};
use super::tensor::Tensor;

/// Environment variable that picks an adapter by (case-insensitive) name substring.
pub const ADAPTER_ENV: &str = "SPLATTING_TAPIR_ADAPTER";
/// Environment variable that makes kernel choices as for another adapter
/// class (`gpu` or `cpu`): with `gpu` on lavapipe, the tests run the kernels
/// a real GPU gets (tiled matmul, flash attention, wide reductions, subgroup
/// gradient sums). Loop-budget guards keep following the real adapter.
pub const KERNELS_ENV: &str = "SPLATTING_TAPIR_KERNELS";

/// Broad class of an adapter; kernels pick tile shapes and variants from it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum AdapterClass {
    /// A discrete or integrated GPU: workgroup-memory tiling pays off.
    Gpu,
    /// A CPU implementation (lavapipe, SwiftShader, WARP): memory accesses
    /// are scalarised per lane and barriers are expensive, so register
    /// blocking without workgroup memory is faster.
    Cpu,
}

/// How to create a headless context.
#[derive(Clone, Debug)]
pub struct ContextOptions {
    /// Backends to enumerate. Defaults to `WGPU_BACKEND` from the environment, else all native backends.
    pub backends: wgpu::Backends,
    /// Only consider adapters whose name contains this (case-insensitive) substring.
    /// Defaults to `SPLATTING_TAPIR_ADAPTER` from the environment.
    pub adapter_name: Option<String>,
    /// Fill every buffer the pool hands out with NaN, so a kernel that reads
    /// memory it never wrote shows up in tests instead of passing on zeros.
    pub poison_pool: bool,
}

impl Default for ContextOptions {
    fn default() -> Self {
        Self {
            backends: wgpu::Backends::from_env().unwrap_or(wgpu::Backends::PRIMARY),
            adapter_name: std::env::var(ADAPTER_ENV).ok().filter(|s| !s.is_empty()),
            poison_pool: false,
        }
    }
}

/// Optional device features the engine can use when the adapter has them.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct OptionalFeatures {
    /// `f16` in shaders.
    pub shader_f16: bool,
    /// Subgroup operations.
    pub subgroups: bool,
    /// Atomic add on `f32` in storage buffers (used by the splat backward pass).
    pub f32_atomics: bool,
    /// GPU timestamp queries (for per-stage timing).
    pub timestamps: bool,
}

impl OptionalFeatures {
    /// Which of the engine's optional features `f` holds.
    pub fn from_features(f: wgpu::Features) -> Self {
        Self {
            shader_f16: f.contains(wgpu::Features::SHADER_F16),
            subgroups: f.contains(wgpu::Features::SUBGROUP),
            f32_atomics: f.contains(wgpu::Features::SHADER_FLOAT32_ATOMIC),
            timestamps: f.contains(wgpu::Features::TIMESTAMP_QUERY),
        }
    }

    /// The wgpu features to request. An application that creates the
    /// device itself passes `OptionalFeatures::from_features(adapter.features())
    /// .to_features()` as its `required_features` (with its own): without
    /// subgroups a CPU adapter's matmul falls back to a slower kernel (TAPIR
    /// on 6 frames of 192x320 on lavapipe took 225 s against 38 s with
    /// them), and without f32 atomics the splat backward to compare-and-swap.
    pub fn to_features(self) -> wgpu::Features {
        let mut f = wgpu::Features::empty();
        f.set(wgpu::Features::SHADER_F16, self.shader_f16);
        f.set(wgpu::Features::SUBGROUP, self.subgroups);
        f.set(wgpu::Features::SHADER_FLOAT32_ATOMIC, self.f32_atomics);
        f.set(wgpu::Features::TIMESTAMP_QUERY, self.timestamps);
        f
    }
}

/// A wgpu device with everything the engine's kernels need.
///
/// Create one with [`GpuContext::new`] (headless, picks the best adapter) or
/// [`GpuContext::from_device`] (embed in an application that already has a
/// device). Ops record into a pending batch that is submitted every
/// `DISPATCHES_PER_SUBMIT` dispatches and on every readback or [`GpuContext::sync`].
pub struct GpuContext {
    pub(super) device: wgpu::Device,
    pub(super) queue: wgpu::Queue,
    pub(super) info: wgpu::AdapterInfo,
    pub(super) limits: wgpu::Limits,
    pub(super) features: OptionalFeatures,
    pub(super) class: AdapterClass,
    /// The class kernel choices are made for ([`KERNELS_ENV`]).
    pub(super) kernels: AdapterClass,
    pub(super) pipelines: PipelineCache,
    pub(super) pool: Arc<BufferPool>,
    pub(super) batch: Mutex<Batch>,
    /// One slot per dispatch of a batch; rewritten before each submit, which
    /// queue ordering makes safe (earlier submissions read the earlier contents).
    pub(super) uniform_arena: wgpu::Buffer,
    pub(super) uniform_slot: u64,
    pub(super) error: Arc<Mutex<Option<String>>>,
    pub(super) poison_pool: bool,
    /// A one-element tensor bound where a kernel's optional input is absent.
    pub(super) placeholder: OnceLock<Tensor>,
    /// Per-kernel (calls, seconds) while kernel profiling is on.
    pub(super) profile: Mutex<Option<HashMap<String, (u64, f64)>>>,
}

/// Loop iterations one invocation may run on a CPU adapter (llvmpipe's
/// limit is 65,535; the margin covers a kernel's fixed loops).
pub const CPU_LOOP_BUDGET: u64 = 60_000;

impl GpuContext {
    /// Creates a headless context on the best adapter: discrete GPU, then
    /// integrated, then virtual, then CPU (lavapipe), honouring `WGPU_BACKEND`
    /// and `SPLATTING_TAPIR_ADAPTER`. Requests the adapter's real limits and
    /// the optional features it has.
    pub fn new(options: &ContextOptions) -> Result<Self> {
        pollster::block_on(Self::new_async(options))
    }

    /// Async form of [`GpuContext::new`].
    pub async fn new_async(options: &ContextOptions) -> Result<Self> {
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
        desc.backends = options.backends;
        let instance = wgpu::Instance::new(desc);
        let adapters = instance.enumerate_adapters(options.backends).await;
        let seen: Vec<String> = adapters
            .iter()
            .map(|a| {
                let i = a.get_info();
                format!("{} ({:?}, {:?})", i.name, i.device_type, i.backend)
            })
            .collect();
        let wanted = options.adapter_name.as_ref().map(|s| s.to_lowercase());
        let adapter = adapters
            .into_iter()
            .filter(|a| {
                let compute = a
                    .get_downlevel_capabilities()
                    .flags
                    .contains(wgpu::DownlevelFlags::COMPUTE_SHADERS);
                let named = wanted
                    .as_ref()
                    .is_none_or(|w| a.get_info().name.to_lowercase().contains(w));
                compute && named
            })
            .min_by_key(|a| device_type_rank(a.get_info().device_type))
            .ok_or_else(|| GpuError::NoAdapter {
                filter: match &options.adapter_name {
                    Some(n) => format!(" matching {ADAPTER_ENV}='{n}'"),
                    None => String::new(),
                },
                seen: if seen.is_empty() {
                    "none".to_string()
                } else {
                    seen.join(", ")
                },
            })?;

        Self::from_adapter_async(&adapter, options.poison_pool).await
    }

    /// A context on `adapter` (one an application chose, e.g. because it can
    /// present to its window's surface): requests the adapter's real limits
    /// and the optional features it has, as [`GpuContext::new`] does.
    pub fn from_adapter(adapter: &wgpu::Adapter) -> Result<Self> {
        pollster::block_on(Self::from_adapter_async(adapter, false))
    }

    async fn from_adapter_async(adapter: &wgpu::Adapter, poison_pool: bool) -> Result<Self> {
        let info = adapter.get_info();
        let features = OptionalFeatures::from_features(adapter.features());
        // The adapter's own limits, not wgpu's conservative defaults: lavapipe
        // allows 128 MiB storage bindings where the default is 128 MiB too but
        // discrete GPUs allow gigabytes.
        let limits = adapter.limits();
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("splatting-tapir"),
                required_features: features.to_features(),
                required_limits: limits.clone(),
                experimental_features: wgpu::ExperimentalFeatures::disabled(),
                memory_hints: wgpu::MemoryHints::Performance,
                trace: wgpu::Trace::Off,
            })
            .await
            .map_err(|source| GpuError::RequestDevice {
                adapter: info.name.clone(),
                source,
            })?;
        Ok(Self::build(device, queue, info, poison_pool))
    }

    /// Wraps a device and queue created by the embedding application.
    ///
    /// The engine uses whatever limits and features the device was created
    /// with; ops that need more fail with a clear error instead of a panic.
    /// Request [`OptionalFeatures::to_features`] of the adapter's for the
    /// fast kernels.
    ///
    /// ```no_run
    /// # fn demo(device: wgpu::Device, queue: wgpu::Queue) -> Result<(), splatting_tapir::GpuError> {
    /// use splatting_tapir::{ops::Matmul, GpuContext, Tensor};
    ///
    /// let ctx = GpuContext::from_device(device, queue);
    /// let a = Tensor::from_slice(&ctx, &[1.0, 2.0, 3.0, 4.0], &[2, 2])?;
    /// let c = Matmul::default().forward(&ctx, &a, &a, None)?;
    /// assert_eq!(c.to_vec(&ctx)?, vec![7.0, 10.0, 15.0, 22.0]);
    /// # Ok(()) }
    /// ```
    pub fn from_device(device: wgpu::Device, queue: wgpu::Queue) -> Self {
        let info = device.adapter_info();
        Self::build(device, queue, info, false)
    }

    fn build(
        device: wgpu::Device,
        queue: wgpu::Queue,
        info: wgpu::AdapterInfo,
        poison_pool: bool,
    ) -> Self {
        let error = Arc::new(Mutex::new(None::<String>));
        let sink = error.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            let mut slot = sink.lock().unwrap_or_else(|p| p.into_inner());
            if slot.is_none() {
                // The description holds the cause (which pass, which
                // binding); the error's Display is only "Validation Error".
                let mut msg = match &e {
                    wgpu::Error::Validation { description, .. }
                    | wgpu::Error::Internal { description, .. } => description.trim().to_string(),
                    wgpu::Error::OutOfMemory { .. } => e.to_string(),
                };
                let mut source = std::error::Error::source(&e);
                while let Some(s) = source {
                    let text = s.to_string();
                    if !msg.contains(&text) {
                        msg.push_str(": ");
                        msg.push_str(&text);
                    }
                    source = s.source();
                }
                *slot = Some(msg);
            }
        }));
        let limits = device.limits();
        let features = OptionalFeatures::from_features(device.features());
        let class = match info.device_type {
            wgpu::DeviceType::Cpu => AdapterClass::Cpu,
            _ => AdapterClass::Gpu,
        };
        let kernels = match std::env::var(KERNELS_ENV).as_deref().map(str::trim) {
            Ok("gpu") | Ok("GPU") => AdapterClass::Gpu,
            Ok("cpu") | Ok("CPU") => AdapterClass::Cpu,
            Ok("") | Err(_) => class,
            Ok(other) => {
                log::warn!("{KERNELS_ENV}='{other}' is neither 'gpu' nor 'cpu'; ignored");
                class
            }
        };
        let uniform_slot =
            UNIFORM_SLOT_BYTES.max(limits.min_uniform_buffer_offset_alignment as u64);
        let uniform_arena = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("uniform arena"),
            size: uniform_slot * DISPATCHES_PER_SUBMIT as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Self {
            pipelines: PipelineCache::default(),
            pool: Arc::new(BufferPool::default()),
            batch: Mutex::new(Batch {
                encoder: None,
                uniforms: Vec::new(),
                dispatches: 0,
            }),
            uniform_arena,
            uniform_slot,
            error,
            poison_pool,
            placeholder: OnceLock::new(),
            profile: Mutex::new(None),
            device,
            queue,
            info,
            limits,
            features,
            class,
            kernels,
        }
    }

    /// The wgpu device.
    pub fn device(&self) -> &wgpu::Device {
        &self.device
    }

    /// The wgpu queue.
    pub fn queue(&self) -> &wgpu::Queue {
        &self.queue
    }

    /// Adapter name, backend, driver.
    pub fn adapter_info(&self) -> &wgpu::AdapterInfo {
        &self.info
    }

    /// The limits the device was created with.
    pub fn limits(&self) -> &wgpu::Limits {
        &self.limits
    }

    /// Optional features that are enabled on the device.
    pub fn features(&self) -> OptionalFeatures {
        self.features
    }

    /// Whether the adapter is a GPU or a CPU implementation: decides the
    /// loop-budget guards (llvmpipe's limit on iterations per invocation).
    pub fn adapter_class(&self) -> AdapterClass {
        self.class
    }

    /// The class kernel variants and tile shapes are chosen for: the
    /// adapter's own, unless [`KERNELS_ENV`] asks for the other.
    pub fn kernel_class(&self) -> AdapterClass {
        self.kernels
    }

    /// Largest storage binding in bytes.
    pub fn max_binding_bytes(&self) -> u64 {
        self.limits.max_storage_buffer_binding_size
    }

    /// The buffer pool (allocation statistics are useful in tests and benchmarks).
    pub fn pool(&self) -> &Arc<BufferPool> {
        &self.pool
    }

    /// The pipeline cache.
    pub fn pipelines(&self) -> &PipelineCache {
        &self.pipelines
    }

    /// Whether buffers from the pool are poisoned with NaN.
    pub fn poisons_pool(&self) -> bool {
        self.poison_pool
    }

    /// A one-paragraph description of the adapter, its limits and features.
    pub fn describe(&self) -> String {
        let i = &self.info;
        let l = &self.limits;
        format!(
            "adapter: {} ({:?}, {:?}, driver {} {})\n\
             limits: max_storage_buffer_binding_size {} MiB, max_buffer_size {} MiB, \
             workgroup storage {} KiB, invocations/workgroup {}, workgroups/dim {}\n\
             features: f16 {}, subgroups {}, f32 atomics {}, timestamps {}; kernels chosen for {:?}{}",
            i.name,
            i.device_type,
            i.backend,
            i.driver,
            i.driver_info,
            l.max_storage_buffer_binding_size >> 20,
            l.max_buffer_size >> 20,
            l.max_compute_workgroup_storage_size >> 10,
            l.max_compute_invocations_per_workgroup,
            l.max_compute_workgroups_per_dimension,
            self.features.shader_f16,
            self.features.subgroups,
            self.features.f32_atomics,
            self.features.timestamps,
            self.kernels,
            if self.kernels == self.class {
                String::new()
            } else {
                format!(" ({KERNELS_ENV}; the adapter is {:?})", self.class)
            },
        )
    }

    /// A one-element tensor to bind in place of an absent optional input
    /// (bindings may not alias a buffer the same dispatch writes).
    pub fn placeholder(&self) -> &Tensor {
        self.placeholder.get_or_init(|| {
            Tensor::from_slice_unpooled(self, &[0.0], &[1], "placeholder")
                .expect("a 4-byte buffer always fits")
        })
    }

    /// Checks that `bytes` fits one storage binding of this device.
    pub fn check_binding(&self, what: &str, bytes: u64) -> Result<()> {
        let limit = self.max_binding_bytes();
        if bytes > limit {
            return Err(GpuError::BindingTooLarge {
                what: what.to_string(),
                bytes,
                limit,
            });
        }
        Ok(())
    }

    /// Refuses work whose invocations would loop more than llvmpipe allows.
    ///
    /// llvmpipe (lavapipe) stops an invocation after 65,535 loop iterations
    /// in total and leaves its outputs unwritten, without any error. Kernels
    /// bound their loops; where a bound depends on the input (a matmul's K,
    /// a convolution's window), the op checks it here so the limit is an
    /// error on CPU adapters instead of a wrong answer.
    pub fn check_loop_budget(&self, what: &str, iterations: u64) -> Result<()> {
        if self.class == AdapterClass::Cpu && iterations > CPU_LOOP_BUDGET {
            return Err(GpuError::LoopBudget {
                what: what.to_string(),
                iterations,
                limit: CPU_LOOP_BUDGET,
            });
        }
        Ok(())
    }
}

impl Drop for GpuContext {
    fn drop(&mut self) {
        // Pending work must finish before the pool's buffers go away with us.
        self.flush();
        let _ = self.wait();
    }
}

/// Preference among adapters, lower first: discrete GPU, integrated,
/// virtual, CPU (lavapipe), other.
pub fn device_type_rank(t: wgpu::DeviceType) -> u8 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Cpu => 3,
        wgpu::DeviceType::Other => 4,
    }
}
