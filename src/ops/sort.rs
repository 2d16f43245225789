//! Stable radix sort of u32 keys carrying u32 values
//! (`shaders/ops/sort.wgsl`): the splat renderer's depth order and tile order.

use bytemuck::{Pod, Zeroable};

use super::scan::{ExclusiveScan, BLOCK};
use super::{grid_1d, launch};
use crate::gpu::{GpuContext, GpuError, Result, Shader, Tensor};

/// `shaders/ops/sort.wgsl`.
pub static SHADER: Shader = crate::shader!("ops/sort.wgsl");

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
        let blocks = n.div_ceil(BLOCK);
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
            launch(ctx, &SORT_COUNT.kernel(), &p, &[src_k, &counts], groups)?;
            ExclusiveScan.forward(ctx, &counts, 16 * blocks)?;
            launch(
                ctx,
                &SORT_SCATTER.kernel(),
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
