//! The engine's fill kernel (`shaders/gpu/fill.wgsl`): tensors made with
//! [`Tensor::full`] and the poisoned pool need it, and the engine must not
//! reach up into the kernel library for it.

use bytemuck::{Pod, Zeroable};

use super::{GpuContext, GpuError, Result, Shader, Tensor};

/// `shaders/gpu/fill.wgsl`.
pub static SHADER: Shader = Shader {
    name: "gpu/fill.wgsl",
    source: include_str!("../../shaders/gpu/fill.wgsl"),
};

const WG: u32 = 256;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct FillParams {
    n: u32,
    value: f32,
}

crate::kernel_entry!(static FILL: FillParams = SHADER, "fill";);

/// Overwrites every element of `t` with `value`.
pub fn fill(ctx: &GpuContext, t: &Tensor, value: f32) -> Result<()> {
    let n = u32::try_from(t.numel()).map_err(|_| {
        GpuError::shape(
            "fill",
            format!("{} elements exceed u32 indexing", t.numel()),
        )
    })?;
    let kernel = FILL.kernel().with("WG", WG);
    ctx.check_binding("fill", t.bytes())?;
    ctx.dispatch(
        kernel.spec(),
        bytemuck::bytes_of(&FillParams { n, value }),
        &[t.binding()],
        super::kernel::grid_1d(ctx, t.numel(), WG),
    )
}
