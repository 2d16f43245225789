//! Recording and submitting: the pending batch every kernel launch records
//! into (one uniform slot per dispatch, submitted every
//! [`DISPATCHES_PER_SUBMIT`] dispatches), copies, flush and sync, device
//! errors, and per-kernel profiling. The context itself is
//! [`super::context`].

use std::collections::HashMap;

use super::context::GpuContext;
use super::error::{GpuError, Result};
use super::pipeline::KernelSpec;
use super::tensor::Binding;

/// Dispatches recorded before the pending batch is submitted without waiting.
///
/// Large enough to amortise submission cost, small enough that the GPU starts
/// working while the CPU is still recording the rest of a network.
pub(super) const DISPATCHES_PER_SUBMIT: usize = 128;

/// Bytes reserved per dispatch for uniform parameters.
pub(super) const UNIFORM_SLOT_BYTES: u64 = 256;

/// Commands recorded but not yet submitted, and their uniform parameters.
pub(super) struct Batch {
    pub(super) encoder: Option<wgpu::CommandEncoder>,
    /// Uniform bytes of every dispatch in this batch, one aligned slot each.
    pub(super) uniforms: Vec<u8>,
    pub(super) dispatches: usize,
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

impl GpuContext {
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
