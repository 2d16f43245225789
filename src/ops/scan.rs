//! Exclusive prefix sum of u32 words (`shaders/ops/scan.wgsl`): tile offsets
//! and the radix sort's digit offsets.

use bytemuck::{Pod, Zeroable};

use super::{grid_1d, launch};
use crate::gpu::{GpuContext, GpuError, Result, Shader, Tensor};

/// `shaders/ops/scan.wgsl`.
pub static SHADER: Shader = crate::shader!("ops/scan.wgsl");

/// Words per workgroup (the shader's `BLOCK`).
pub const BLOCK: usize = 1024;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct ScanParams {
    n: u32,
    _pad: [u32; 3],
}

crate::kernel_entry!(static SCAN_BLOCKS: ScanParams = SHADER, "scan_blocks";);
crate::kernel_entry!(static ADD_OFFSETS: ScanParams = SHADER, "add_offsets";);

/// Exclusive prefix sum in place: `data[i] = Σ_{j<i} data[j]` (wrapping).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ExclusiveScan;

impl ExclusiveScan {
    /// Scans the first `n` words of `data` on the GPU.
    pub fn forward(&self, ctx: &GpuContext, data: &Tensor, n: usize) -> Result<()> {
        if n > data.numel() {
            return Err(GpuError::shape(
                "scan",
                format!("{n} words asked of a tensor of {}", data.numel()),
            ));
        }
        let n32 = u32::try_from(n)
            .map_err(|_| GpuError::shape("scan", format!("{n} words exceed u32 indexing")))?;
        if n == 0 {
            return Ok(());
        }
        let blocks = n.div_ceil(BLOCK);
        let totals = Tensor::uninit(ctx, &[blocks])?;
        let p = ScanParams {
            n: n32,
            _pad: [0; 3],
        };
        let groups = grid_1d(ctx, blocks, 1);
        launch(ctx, &SCAN_BLOCKS.kernel(), &p, &[data, &totals], groups)?;
        if blocks > 1 {
            self.forward(ctx, &totals, blocks)?;
            launch(ctx, &ADD_OFFSETS.kernel(), &p, &[data, &totals], groups)?;
        }
        Ok(())
    }

    /// CPU reference.
    pub fn reference(&self, data: &[u32]) -> Vec<u32> {
        let mut sum = 0u32;
        data.iter()
            .map(|&v| {
                let out = sum;
                sum = sum.wrapping_add(v);
                out
            })
            .collect()
    }
}
