//! Stable radix sort of u32 keys carrying u32 values
//! (`shaders/ops/sort.wgsl`, or `sort_strips.wgsl` for CPU adapters): the
//! splat renderer's depth order and tile order.

use bytemuck::{Pod, Zeroable};

use super::scan::{ExclusiveScan, BLOCK};
use super::{grid_1d, launch};
use crate::gpu::{AdapterClass, GpuContext, GpuError, Result, Shader, Tensor};

/// `shaders/ops/sort.wgsl`.
pub static SHADER: Shader = crate::shader!("ops/sort.wgsl");
/// `shaders/ops/sort_strips.wgsl` (8 invocations per block, each a run of keys).
pub static STRIPS: Shader = crate::shader!("ops/sort_strips.wgsl");

/// Keys per block of `sort_strips.wgsl` (8 runs of 256).
const STRIPS_BLOCK: usize = 2048;

/// Bits per pass (the shader's `DIGITS` is 2^4).
const DIGIT_BITS: u32 = 4;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct SortParams {
    n: u32,
    shift: u32,
    blocks: u32,
    _pad: u32,
}

crate::kernel_entry!(static SORT_COUNT: SortParams = SHADER, "sort_count";);
crate::kernel_entry!(static SORT_SCATTER: SortParams = SHADER, "sort_scatter";);
crate::kernel_entry!(static SORT_COUNT_STRIPS: SortParams = STRIPS, "sort_count";);
crate::kernel_entry!(static SORT_SCATTER_STRIPS: SortParams = STRIPS, "sort_scatter";);

/// Sorts by the low `bits` bits of the keys (rounded up to whole 4-bit
/// digits), keeping the input order of equal keys, so that sorting by depth
/// and then by tile leaves each tile's splats in depth order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RadixSort {
    /// Key bits that take part (1..=32); higher bits are ignored.
    pub bits: u32,
}

impl RadixSort {
    /// Sorts the first `n` keys and their values; returns the sorted
    /// (keys, values) as new tensors of `n` words.
    pub fn forward(
        &self,
        ctx: &GpuContext,
        keys: &Tensor,
        values: &Tensor,
        n: usize,
    ) -> Result<(Tensor, Tensor)> {
        if !(1..=32).contains(&self.bits) {
            return Err(GpuError::shape("sort", format!("{} key bits", self.bits)));
        }
        if n > keys.numel() || n > values.numel() {
            return Err(GpuError::shape(
                "sort",
                format!(
                    "{n} keys asked of {} keys and {} values",
                    keys.numel(),
                    values.numel()
                ),
            ));
        }
        let n32 = u32::try_from(n)
            .map_err(|_| GpuError::shape("sort", format!("{n} keys exceed u32 indexing")))?;
        let len = n.max(1);
        let mut k = (Tensor::uninit(ctx, &[len])?, Tensor::uninit(ctx, &[len])?);
        let mut v = (Tensor::uninit(ctx, &[len])?, Tensor::uninit(ctx, &[len])?);
        if n == 0 {
            return Ok((k.0, v.0));
        }
        // On a CPU adapter each invocation takes a run of keys in turn
        // (llvmpipe reads workgroup arrays lane by lane, and the GPU
        // kernel's scan reads them 32 times per key): eight times faster.
        let (block, count, scatter) = match ctx.kernel_class() {
            AdapterClass::Cpu => (STRIPS_BLOCK, &SORT_COUNT_STRIPS, &SORT_SCATTER_STRIPS),
            AdapterClass::Gpu => (BLOCK, &SORT_COUNT, &SORT_SCATTER),
        };
        let blocks = n.div_ceil(block);
        let counts = Tensor::uninit(ctx, &[16 * blocks])?;
        let groups = grid_1d(ctx, blocks, 1);
        let passes = self.bits.div_ceil(DIGIT_BITS);
        for pass in 0..passes {
            let p = SortParams {
                n: n32,
                shift: pass * DIGIT_BITS,
                blocks: blocks as u32,
                _pad: 0,
            };
            let (src_k, src_v) = if pass == 0 {
                (keys, values)
            } else {
                (&k.0, &v.0)
            };
            launch(ctx, &count.kernel(), &p, &[src_k, &counts], groups)?;
            ExclusiveScan.forward(ctx, &counts, 16 * blocks)?;
            launch(
                ctx,
                &scatter.kernel(),
                &p,
                &[src_k, &counts, src_v, &k.1, &v.1],
                groups,
            )?;
            std::mem::swap(&mut k.0, &mut k.1);
            std::mem::swap(&mut v.0, &mut v.1);
        }
        Ok((k.0, v.0))
    }

    /// CPU reference: a stable sort on the masked keys.
    pub fn reference(&self, keys: &[u32], values: &[u32]) -> (Vec<u32>, Vec<u32>) {
        let bits = (self.bits.div_ceil(DIGIT_BITS) * DIGIT_BITS).min(32);
        let mask = if bits == 32 {
            u32::MAX
        } else {
            (1 << bits) - 1
        };
        let mut order: Vec<usize> = (0..keys.len()).collect();
        order.sort_by_key(|&i| keys[i] & mask);
        (
            order.iter().map(|&i| keys[i]).collect(),
            order.iter().map(|&i| values[i]).collect(),
        )
    }
}
