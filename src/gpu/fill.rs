//! The engine's fill kernel (`shaders/gpu/fill.wgsl`): tensors made with
//! [`Tensor::full`] and the poisoned pool need it, and the engine must not
//! reach up into the kernel library for it.

use bytemuck::{Pod, Zeroable};

use super::{GpuContext, GpuError, Result, Shader, Tensor};

/// `shaders/gpu/fill.wgsl`.
pub static SHADER: Shader = crate::shader!("gpu/fill.wgsl");

const WG: u32 = 256;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct FillParams {
    n: u32,
    value: f32,
}

crate::kernel_entry!(static FILL: FillParams = SHADER, "fill";);

/// Overwrites every element of `t` with `value`, one binding-sized piece at
/// a time: a tensor may be larger than one binding may be (a million splats'
/// SH moments are 192 MB against lavapipe's 128 MiB).
pub fn fill(ctx: &GpuContext, t: &Tensor, value: f32) -> Result<()> {
    let numel = t.numel();
    u32::try_from(numel)
        .map_err(|_| GpuError::shape("fill", format!("{numel} elements exceed u32 indexing")))?;
    let align = (ctx.limits().min_storage_buffer_offset_alignment as usize / 4).max(1);
    let chunk = (ctx.max_binding_bytes() as usize / 4) / align * align;
    if chunk == 0 {
        return Err(GpuError::shape(
            "fill",
            "the binding limit is below one offset alignment".to_string(),
        ));
    }
    let kernel = FILL.kernel().with("WG", WG);
    for first in (0..numel).step_by(chunk) {
        let len = chunk.min(numel - first);
        ctx.dispatch(
            kernel.spec(),
            bytemuck::bytes_of(&FillParams {
                n: len as u32,
                value,
            }),
            &[t.range(first, len)?],
            super::kernel::grid_1d(ctx, len, WG),
        )?;
    }
    Ok(())
}
