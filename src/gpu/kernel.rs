//! Typed kernel entry points and the one registry of them.
//!
//! A kernel entry is declared once, with [`kernel_entry!`](crate::kernel_entry):
//! its shader, its WGSL entry name and the Rust type of its uniform block.
//! The declaration registers itself (through `inventory`), and the only way
//! to launch a pipeline is a [`Kernel`] made from such a declaration, so an
//! entry that is dispatched but not registered cannot exist. The registry is
//! what the shader tests walk to check every uniform block Rust writes
//! against the size naga reflects from the WGSL; the engine checks it again
//! when it creates the pipeline.

use std::marker::PhantomData;

use bytemuck::Pod;

use super::pipeline::{KernelSpec, Shader};
use super::{Binding, GpuContext, Result};

#[doc(hidden)]
pub use inventory;

/// What a declaration records about one entry point.
#[derive(Debug)]
pub struct EntryInfo {
    /// The shader file.
    pub shader: &'static Shader,
    /// The WGSL entry point.
    pub entry: &'static str,
    /// The Rust type written as the uniform block (its name, for messages).
    pub params: &'static str,
    /// Its size in bytes; 0 for entries without a uniform block.
    pub params_size: usize,
}

/// A registered entry, as `inventory` collects them.
#[doc(hidden)]
pub struct Registered(pub &'static EntryInfo);

inventory::collect!(Registered);

/// Every entry point declared anywhere in the crate (ops, track, splat, the
/// engine's own kernels), in no particular order.
pub fn registered_entries() -> impl Iterator<Item = &'static EntryInfo> {
    inventory::iter::<Registered>.into_iter().map(|r| r.0)
}

/// A declared entry point whose uniform block is a `P`.
pub struct Entry<P> {
    info: EntryInfo,
    _params: PhantomData<fn(P)>,
}

impl<P: Pod> Entry<P> {
    /// Used by [`kernel_entry!`](crate::kernel_entry), which also registers
    /// the entry; declare entries through the macro.
    #[doc(hidden)]
    pub const fn declare(
        shader: &'static Shader,
        entry: &'static str,
        params: &'static str,
    ) -> Self {
        Self {
            info: EntryInfo {
                shader,
                entry,
                params,
                params_size: size_of::<P>(),
            },
            _params: PhantomData,
        }
    }

    /// The declaration.
    pub const fn info(&'static self) -> &'static EntryInfo {
        &self.info
    }

    /// A launchable kernel of this entry, without override constants.
    pub fn kernel(&'static self) -> Kernel<P> {
        Kernel {
            spec: KernelSpec::of(&self.info),
            _params: PhantomData,
        }
    }
}

/// A pipeline to launch: a registered entry with its override constants,
/// whose uniform block is a `P`.
pub struct Kernel<P> {
    spec: KernelSpec,
    _params: PhantomData<fn(P)>,
}

impl<P> Kernel<P> {
    /// Adds a pipeline-override constant (`override NAME` in the WGSL).
    pub fn with(mut self, name: &'static str, value: impl Into<f64>) -> Self {
        self.spec = self.spec.with(name, value);
        self
    }

    /// The untyped pipeline description.
    pub fn spec(&self) -> &KernelSpec {
        &self.spec
    }
}

impl<P: Pod> Kernel<P> {
    /// Launches the kernel over `workgroups`: `params` as its uniform block
    /// (the type its declaration names, so the bytes cannot be another
    /// kernel's) and `buffers` in binding order, each checked first against
    /// the device's storage-binding limit, so an oversized buffer is an
    /// error naming the kernel instead of a validation failure. The one
    /// door to [`GpuContext`]'s dispatch outside the engine.
    pub fn launch(
        &self,
        ctx: &GpuContext,
        params: &P,
        buffers: &[Binding<'_>],
        workgroups: [u32; 3],
    ) -> Result<()> {
        self.launch_with_textures(ctx, params, buffers, &[], workgroups)
    }

    /// [`Kernel::launch`] for kernels that also read sampled textures
    /// (bound in order to the shader's texture bindings).
    pub fn launch_with_textures(
        &self,
        ctx: &GpuContext,
        params: &P,
        buffers: &[Binding<'_>],
        textures: &[&wgpu::TextureView],
        workgroups: [u32; 3],
    ) -> Result<()> {
        for (i, b) in buffers.iter().enumerate() {
            ctx.check_binding(&format!("{} binding {i}", self.spec.entry()), b.size)?;
        }
        ctx.dispatch_with_textures(
            &self.spec,
            bytemuck::bytes_of(params),
            buffers,
            textures,
            workgroups,
        )
    }
}

/// Declares a kernel entry point and registers it:
/// `kernel_entry!(pub(crate) static NAME: Params = SHADER, "wgsl_entry");`
/// (`()` as `Params` for entries without a uniform block).
#[macro_export]
macro_rules! kernel_entry {
    ($vis:vis static $name:ident : $params:ty = $shader:path, $entry:literal;) => {
        $vis static $name: $crate::gpu::kernel::Entry<$params> =
            $crate::gpu::kernel::Entry::declare(&$shader, $entry, stringify!($params));
        $crate::gpu::kernel::inventory::submit! {
            $crate::gpu::kernel::Registered($name.info())
        }
    };
}

/// Workgroup counts covering `invocations` threads of `wg` per group; more
/// than 65,535 groups fold into y (kernels use `linear_id` from
/// `common/grid.wgsl`).
pub fn grid_1d(ctx: &GpuContext, invocations: usize, wg: u32) -> [u32; 3] {
    let groups = invocations.div_ceil(wg as usize) as u64;
    let max = ctx.limits().max_compute_workgroups_per_dimension as u64;
    if groups <= max {
        [groups as u32, 1, 1]
    } else {
        let y = groups.div_ceil(max);
        [groups.div_ceil(y) as u32, y as u32, 1]
    }
}
