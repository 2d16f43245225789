//! Splats on the GPU, and the chunking that keeps every binding under the
//! device's limit at any splat count.

use crate::gpu::{Binding, GpuContext, GpuError, Result, Tensor};

use super::splats::{sh_coeffs, HostSplats};

/// Splat parameters in GPU buffers (pre-activation, the layout of
/// [`HostSplats`]). Each parameter is its own buffer, so the optimiser
/// treats each with its own learning rate, and kernels bind them a chunk of
/// splats at a time.
pub struct Splats {
    /// Number of splats.
    pub len: usize,
    /// SH degree stored.
    pub sh_degree: usize,
    /// `[N, 3]` centres.
    pub means: Tensor,
    /// `[N, 3]` log-scales.
    pub log_scales: Tensor,
    /// `[N, 4]` quaternions (w, x, y, z).
    pub quats: Tensor,
    /// `[N]` opacity logits.
    pub opacity_logits: Tensor,
    /// `[N, K, 3]` SH coefficients.
    pub sh: Tensor,
}

/// Floats per splat of each parameter buffer, in the order of
/// [`Splats::params`]: means, log-scales, quaternions, opacity, SH.
pub fn param_widths(sh_degree: usize) -> [usize; 5] {
    [3, 3, 4, 1, sh_coeffs(sh_degree) * 3]
}

impl Splats {
    /// Uploads `host`.
    pub fn upload(ctx: &GpuContext, host: &HostSplats) -> Result<Self> {
        host.check()
            .map_err(|e| GpuError::shape("Splats::upload", e))?;
        let n = host.len();
        let k = host.coeffs();
        // Buffers hold at least one splat (an empty scene is valid).
        let upload = |data: Vec<f32>, width: usize| {
            let mut data = data;
            data.resize(n.max(1) * width, 0.0);
            Tensor::from_slice(ctx, &data, &[n.max(1), width])
        };
        Ok(Self {
            len: n,
            sh_degree: host.sh_degree,
            means: upload(host.means.iter().flatten().copied().collect(), 3)?,
            log_scales: upload(host.log_scales.iter().flatten().copied().collect(), 3)?,
            quats: upload(host.quats.iter().flatten().copied().collect(), 4)?,
            opacity_logits: upload(host.opacity_logits.clone(), 1)?,
            sh: upload(host.sh.clone(), k * 3)?.reshape(&[n.max(1), k, 3])?,
        })
    }

    /// Downloads the parameters.
    pub fn download(&self, ctx: &GpuContext) -> Result<HostSplats> {
        let n = self.len;
        let take = |t: &Tensor, w: usize| -> Result<Vec<f32>> {
            let mut v = t.to_vec(ctx)?;
            v.truncate(n * w);
            Ok(v)
        };
        let means = take(&self.means, 3)?;
        let log_scales = take(&self.log_scales, 3)?;
        let quats = take(&self.quats, 4)?;
        Ok(HostSplats {
            means: means.chunks(3).map(|c| [c[0], c[1], c[2]]).collect(),
            log_scales: log_scales.chunks(3).map(|c| [c[0], c[1], c[2]]).collect(),
            quats: quats.chunks(4).map(|c| [c[0], c[1], c[2], c[3]]).collect(),
            opacity_logits: take(&self.opacity_logits, 1)?,
            sh_degree: self.sh_degree,
            sh: take(&self.sh, sh_coeffs(self.sh_degree) * 3)?,
        })
    }

    /// The parameter buffers, in [`param_widths`] order.
    pub fn params(&self) -> [&Tensor; 5] {
        [
            &self.means,
            &self.log_scales,
            &self.quats,
            &self.opacity_logits,
            &self.sh,
        ]
    }

    /// Splats per chunk so that no per-splat buffer of `widths` floats binds
    /// more than the device allows, in whole units of the offset alignment.
    pub fn chunk(ctx: &GpuContext, widths: &[usize]) -> Result<usize> {
        chunk_len(ctx, widths)
    }
}

/// See [`Splats::chunk`].
pub fn chunk_len(ctx: &GpuContext, widths: &[usize]) -> Result<usize> {
    let limit = ctx.max_binding_bytes() as usize;
    let align = (ctx.limits().min_storage_buffer_offset_alignment as usize / 4).max(1);
    let widest = widths.iter().copied().max().unwrap_or(1).max(1);
    let chunk = (limit / (4 * widest)) / align * align;
    if chunk == 0 {
        return Err(GpuError::BindingTooLarge {
            what: format!("one alignment unit of splats ({align} x {widest} floats)"),
            bytes: (align * widest * 4) as u64,
            limit: limit as u64,
        });
    }
    Ok(chunk)
}

/// The binding of splats `first .. first + len` of a per-splat buffer of
/// `width` floats.
pub fn splat_range(t: &Tensor, width: usize, first: usize, len: usize) -> Result<Binding<'_>> {
    t.range(first * width, len.max(1) * width)
}
