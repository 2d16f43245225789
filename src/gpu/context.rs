//! The GPU context: device, queue, capabilities, pipeline cache, buffer pool and command batching.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use super::error::{GpuError, Result};
use super::pipeline::{KernelSpec, PipelineCache};
use super::pool::BufferPool;
use super::tensor::Binding;
use super::tensor::Tensor;

/// Environment variable that picks an adapter by (case-insensitive) name substring.
pub const ADAPTER_ENV: &str = "SPLATTING_TAPIR_ADAPTER";
/// Environment variable that makes kernel choices as for another adapter
/// class (`gpu` or `cpu`): with `gpu` on lavapipe, the tests run the kernels
/// a real GPU gets (tiled matmul, flash attention, wide reductions, subgroup
/// gradient sums). Loop-budget guards keep following the real adapter.
pub const KERNELS_ENV: &str = "SPLATTING_TAPIR_KERNELS";

/// Dispatches recorded before the pending batch is submitted without waiting.
///
/// Large enough to amortise submission cost, small enough that the GPU starts
/// working while the CPU is still recording the rest of a network.
const DISPATCHES_PER_SUBMIT: usize = 128;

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
    fn from_features(f: wgpu::Features) -> Self {
        Self {
            shader_f16: f.contains(wgpu::Features::SHADER_F16),
            subgroups: f.contains(wgpu::Features::SUBGROUP),
            f32_atomics: f.contains(wgpu::Features::SHADER_FLOAT32_ATOMIC),
            timestamps: f.contains(wgpu::Features::TIMESTAMP_QUERY),
        }
    }

    fn to_features(self) -> wgpu::Features {
        let mut f = wgpu::Features::empty();
        f.set(wgpu::Features::SHADER_F16, self.shader_f16);
        f.set(wgpu::Features::SUBGROUP, self.subgroups);
        f.set(wgpu::Features::SHADER_FLOAT32_ATOMIC, self.f32_atomics);
        f.set(wgpu::Features::TIMESTAMP_QUERY, self.timestamps);
        f
    }
}

/// Commands recorded but not yet submitted, and their uniform parameters.
struct Batch {
    encoder: Option<wgpu::CommandEncoder>,
    /// Uniform bytes of every dispatch in this batch, one aligned slot each.
    uniforms: Vec<u8>,
    dispatches: usize,
}

/// A wgpu device with everything the engine's kernels need.
///
/// Create one with [`GpuContext::new`] (headless, picks the best adapter) or
/// [`GpuContext::from_device`] (embed in an application that already has a
/// device). Ops record into a pending batch that is submitted every
/// [`DISPATCHES_PER_SUBMIT`] dispatches and on every readback or [`GpuContext::sync`].
pub struct GpuContext {
    device: wgpu::Device,
    queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    limits: wgpu::Limits,
    features: OptionalFeatures,
    class: AdapterClass,
    /// The class kernel choices are made for ([`KERNELS_ENV`]).
    kernels: AdapterClass,
    pipelines: PipelineCache,
    pool: Arc<BufferPool>,
    batch: Mutex<Batch>,
    /// One slot per dispatch of a batch; rewritten before each submit, which
    /// queue ordering makes safe (earlier submissions read the earlier contents).
    uniform_arena: wgpu::Buffer,
    uniform_slot: u64,
    error: Arc<Mutex<Option<String>>>,
    poison_pool: bool,
    /// A one-element tensor bound where a kernel's optional input is absent.
    placeholder: OnceLock<Tensor>,
    /// Per-kernel (calls, seconds) while kernel profiling is on.
    profile: Mutex<Option<HashMap<String, (u64, f64)>>>,
}

/// Time spent in one kernel while profiling ([`GpuContext::set_kernel_profiling`]).
#[derive(Clone, Debug, PartialEq)]
pub struct KernelTime {
    /// `shader file::entry point`.
    pub kernel: String,
    /// Dispatches timed.
    pub calls: u64,
    /// Wall-clock seconds from submit to completion, summed over the calls.
    pub secs: f64,
}

impl KernelTime {
    /// A Markdown table of `times` (kernel, calls, seconds, share of the total).
    pub fn table(times: &[KernelTime]) -> String {
        let total: f64 = times.iter().map(|t| t.secs).sum();
        let mut out = String::from("| kernel | calls | s | share |\n|---|---:|---:|---:|\n");
        for t in times {
            out.push_str(&format!(
                "| {} | {} | {:.3} | {:.1} % |\n",
                t.kernel,
                t.calls,
                t.secs,
                100.0 * t.secs / total.max(f64::MIN_POSITIVE)
            ));
        }
        out.push_str(&format!("| total | | {total:.3} | |\n"));
        out
    }
}

/// Loop iterations one invocation may run on a CPU adapter (llvmpipe's
/// limit is 65,535; the margin covers a kernel's fixed loops).
pub const CPU_LOOP_BUDGET: u64 = 60_000;

/// Bytes reserved per dispatch for uniform parameters.
const UNIFORM_SLOT_BYTES: u64 = 256;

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

    /// Turns per-kernel profiling on (clearing earlier counts) or off. While
    /// it is on, every dispatch runs alone, submitted and waited for, and its
    /// wall time is added to its kernel's total: slower, but it says where the
    /// time of a whole network goes on any adapter (copies are not counted).
    pub fn set_kernel_profiling(&self, on: bool) {
        *self.profile.lock().unwrap_or_else(|p| p.into_inner()) = on.then(HashMap::new);
    }

    /// The kernel times gathered since profiling was turned on, the most
    /// expensive first (empty when it is off).
    pub fn kernel_profile(&self) -> Vec<KernelTime> {
        let profile = self.profile.lock().unwrap_or_else(|p| p.into_inner());
        let mut out: Vec<KernelTime> = profile
            .iter()
            .flatten()
            .map(|(k, &(calls, secs))| KernelTime {
                kernel: k.clone(),
                calls,
                secs,
            })
            .collect();
        out.sort_by(|a, b| b.secs.total_cmp(&a.secs));
        out
    }

    /// Records one compute dispatch into the pending batch.
    ///
    /// `params` are the bytes of the kernel's uniform block (binding 0, when
    /// the shader declares one); `buffers` bind in order to the shader's
    /// storage bindings.
    pub(super) fn dispatch(
        &self,
        spec: &KernelSpec,
        params: &[u8],
        buffers: &[Binding<'_>],
        workgroups: [u32; 3],
    ) -> Result<()> {
        self.dispatch_with_textures(spec, params, buffers, &[], workgroups)
    }

    /// [`GpuContext::dispatch`] for kernels that also read sampled textures
    /// (bound in order to the shader's texture bindings).
    pub(super) fn dispatch_with_textures(
        &self,
        spec: &KernelSpec,
        params: &[u8],
        buffers: &[Binding<'_>],
        textures: &[&wgpu::TextureView],
        workgroups: [u32; 3],
    ) -> Result<()> {
        let pipeline = self.pipelines.get(&self.device, spec)?;
        if textures.len() != pipeline.texture_bindings.len() {
            return Err(GpuError::shape(
                "dispatch",
                format!(
                    "{}::{} takes {} textures, got {}",
                    spec.shader().name,
                    spec.entry(),
                    pipeline.texture_bindings.len(),
                    textures.len()
                ),
            ));
        }
        if buffers.len() != pipeline.storage_bindings.len() {
            return Err(GpuError::shape(
                "dispatch",
                format!(
                    "{}::{} takes {} storage buffers, got {}",
                    spec.shader().name,
                    spec.entry(),
                    pipeline.storage_bindings.len(),
                    buffers.len()
                ),
            ));
        }
        let max_groups = self.limits.max_compute_workgroups_per_dimension;
        if workgroups.iter().any(|&g| g > max_groups) {
            return Err(GpuError::shape(
                "dispatch",
                format!(
                    "{}::{} needs {:?} workgroups, over the device's {} per dimension",
                    spec.shader().name,
                    spec.entry(),
                    workgroups,
                    max_groups
                ),
            ));
        }
        let align = self.limits.min_storage_buffer_offset_alignment as u64;
        for b in buffers {
            self.check_binding(spec.shader().name, b.size)?;
            if b.offset % align != 0 {
                return Err(GpuError::shape(
                    "dispatch",
                    format!(
                        "{}: binding offset {} is not a multiple of {align}",
                        spec.label(),
                        b.offset
                    ),
                ));
            }
        }
        if workgroups.contains(&0) {
            return Ok(());
        }
        let profiling = self
            .profile
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .is_some();
        let started = if profiling {
            self.flush();
            self.wait()?;
            Some(std::time::Instant::now())
        } else {
            None
        };
        let mut batch = self.batch.lock().unwrap_or_else(|p| p.into_inner());
        if batch.dispatches == DISPATCHES_PER_SUBMIT {
            self.submit_locked(&mut batch);
        }
        let mut entries: Vec<wgpu::BindGroupEntry> = Vec::with_capacity(buffers.len() + 1);
        if let Some(binding) = pipeline.uniform_binding {
            assert!(
                params.len() as u64 <= UNIFORM_SLOT_BYTES,
                "uniform block too large"
            );
            let offset = batch.dispatches as u64 * self.uniform_slot;
            batch.uniforms.resize(offset as usize, 0);
            batch.uniforms.extend_from_slice(params);
            let size = (params.len() as u64).max(16).next_multiple_of(16);
            batch.uniforms.resize((offset + size) as usize, 0);
            entries.push(wgpu::BindGroupEntry {
                binding,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: &self.uniform_arena,
                    offset,
                    size: wgpu::BufferSize::new(size),
                }),
            });
        }
        for (&binding, b) in pipeline.storage_bindings.iter().zip(buffers) {
            entries.push(wgpu::BindGroupEntry {
                binding,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: b.buffer,
                    offset: b.offset,
                    size: wgpu::BufferSize::new(b.size.max(4).next_multiple_of(4)),
                }),
            });
        }
        for (&binding, &view) in pipeline.texture_bindings.iter().zip(textures) {
            entries.push(wgpu::BindGroupEntry {
                binding,
                resource: wgpu::BindingResource::TextureView(view),
            });
        }
        let bind_group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(spec.entry()),
            layout: &pipeline.layout,
            entries: &entries,
        });
        let encoder = batch.encoder.get_or_insert_with(|| {
            self.device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("batch"),
                })
        });
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(spec.entry()),
                timestamp_writes: None,
            });
            pass.set_pipeline(&pipeline.pipeline);
            pass.set_bind_group(0, &bind_group, &[]);
            pass.dispatch_workgroups(workgroups[0], workgroups[1], workgroups[2]);
        }
        batch.dispatches += 1;
        if let Some(t0) = started {
            self.submit_locked(&mut batch);
            drop(batch);
            self.wait()?;
            let secs = t0.elapsed().as_secs_f64();
            let mut profile = self.profile.lock().unwrap_or_else(|p| p.into_inner());
            if let Some(map) = profile.as_mut() {
                let e = map.entry(spec.label()).or_default();
                e.0 += 1;
                e.1 += secs;
            }
        }
        Ok(())
    }

    /// Records a copy of `bytes` from `src` at byte `offset` to the start of `dst`.
    pub(crate) fn copy_buffer_range(
        &self,
        src: &wgpu::Buffer,
        offset: u64,
        dst: &wgpu::Buffer,
        bytes: u64,
    ) {
        let mut batch = self.batch.lock().unwrap_or_else(|p| p.into_inner());
        let encoder = batch.encoder.get_or_insert_with(|| {
            self.device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("batch"),
                })
        });
        encoder.copy_buffer_to_buffer(src, offset, dst, 0, bytes);
    }

    /// Records a copy of a buffer into a texture (rows of `bytes_per_row`,
    /// a multiple of 256) into the pending batch.
    pub(crate) fn copy_buffer_to_texture(
        &self,
        src: &wgpu::Buffer,
        dst: &wgpu::Texture,
        bytes_per_row: u32,
        rows_per_image: u32,
    ) {
        let mut batch = self.batch.lock().unwrap_or_else(|p| p.into_inner());
        let encoder = batch.encoder.get_or_insert_with(|| {
            self.device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("batch"),
                })
        });
        encoder.copy_buffer_to_texture(
            wgpu::TexelCopyBufferInfo {
                buffer: src,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(bytes_per_row),
                    rows_per_image: Some(rows_per_image),
                },
            },
            dst.as_image_copy(),
            dst.size(),
        );
    }

    /// Submits the pending batch without waiting for it.
    pub fn flush(&self) {
        let mut batch = self.batch.lock().unwrap_or_else(|p| p.into_inner());
        self.submit_locked(&mut batch);
    }

    /// Whether commands are recorded but not submitted.
    pub(crate) fn has_pending(&self) -> bool {
        let batch = self.batch.lock().unwrap_or_else(|p| p.into_inner());
        batch.encoder.is_some()
    }

    fn submit_locked(&self, batch: &mut Batch) {
        if let Some(encoder) = batch.encoder.take() {
            if !batch.uniforms.is_empty() {
                self.queue
                    .write_buffer(&self.uniform_arena, 0, &batch.uniforms);
            }
            self.queue.submit([encoder.finish()]);
        }
        batch.uniforms.clear();
        batch.dispatches = 0;
    }

    /// Submits pending work, waits for the GPU to finish it, and reports any
    /// device error raised since the last check.
    pub fn sync(&self) -> Result<()> {
        self.flush();
        self.wait()?;
        self.take_error("sync")
    }

    pub(crate) fn wait(&self) -> Result<()> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map(|_| ())
            .map_err(|e| GpuError::Device {
                context: "poll".to_string(),
                msg: e.to_string(),
            })
    }

    /// Returns (and clears) the first uncaptured device error, if any.
    pub(crate) fn take_error(&self, context: &str) -> Result<()> {
        let mut slot = self.error.lock().unwrap_or_else(|p| p.into_inner());
        match slot.take() {
            Some(msg) => Err(GpuError::Device {
                context: context.to_string(),
                msg,
            }),
            None => Ok(()),
        }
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
