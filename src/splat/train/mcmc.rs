//! gsplat's MCMC strategy: a regulariser and noise kernel every step, and
//! dead splats relocated onto live ones (Kheradmand et al. 2024) within a
//! growing budget.

use bytemuck::{Pod, Zeroable};

use super::config::McmcStrategy;
use super::{rebuild, sigmoid, Keep, Trainer};
use crate::gpu::kernel::grid_1d;
use crate::gpu::{GpuContext, Result, Shader};
use crate::seeded::{splitmix64, unit_f32};
use crate::splat::gpu::chunk_len;

/// `shaders/splat/mcmc.wgsl`.
pub static MCMC_SHADER: Shader = crate::shader!("splat/mcmc.wgsl");

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
pub(super) struct McmcParams {
    n: u32,
    first: u32,
    seed: u32,
    step: u32,
    opacity_reg: f32,
    scale_reg: f32,
    noise_scale: f32,
    _pad: u32,
}

crate::kernel_entry!(pub(super) static MCMC_REGULARISE: McmcParams = MCMC_SHADER, "regularise";);

crate::kernel_entry!(pub(super) static MCMC_NOISE: McmcParams = MCMC_SHADER, "noise";);

impl Trainer {
    /// One of the MCMC strategy's per-step kernels over every chunk of splats:
    /// the regularisers' gradients (with `grads`) or the noise on the means.
    pub(super) fn mcmc(
        &self,
        ctx: &GpuContext,
        entry: &'static crate::gpu::Entry<McmcParams>,
        m: &McmcStrategy,
        grads: Option<&crate::splat::project::SplatGrads>,
    ) -> Result<()> {
        let n = self.splats.len;
        if n == 0 {
            return Ok(());
        }
        let chunk = chunk_len(ctx, &[4])?;
        let kernel = entry.kernel().with("WG", 256);
        for first in (0..n).step_by(chunk) {
            let len = chunk.min(n - first);
            let p = McmcParams {
                n: len as u32,
                first: first as u32,
                seed: self.config.seed as u32,
                step: self.step as u32,
                opacity_reg: m.opacity_reg / n as f32,
                scale_reg: m.scale_reg / (3 * n) as f32,
                noise_scale: m.noise_lr * self.means_lr(self.step),
                _pad: 0,
            };
            let s = &self.splats;
            let mut bindings = vec![
                s.opacity_logits.range(first, len)?,
                s.log_scales.range(3 * first, 3 * len)?,
            ];
            match grads {
                Some(g) => {
                    bindings.push(g.opacity_logits.range(first, len)?);
                    bindings.push(g.log_scales.range(3 * first, 3 * len)?);
                }
                None => {
                    bindings.push(s.quats.range(4 * first, 4 * len)?);
                    bindings.push(s.means.range(3 * first, 3 * len)?);
                }
            }
            kernel.launch(ctx, &p, &bindings, grid_1d(ctx, len, 256))?;
        }
        Ok(())
    }

    /// gsplat's MCMC refinement: dead splats move onto live ones sampled by
    /// opacity, with the opacity and scale correction of Kheradmand et al.
    /// (2024), then the set grows by `grow` up to the cap.
    pub(super) fn relocate_mcmc(&mut self, ctx: &GpuContext, m: &McmcStrategy) -> Result<()> {
        let (host, moments) = self.download(ctx)?;
        let n = host.len();
        let alive: Vec<usize> = (0..n)
            .filter(|&i| sigmoid(host.opacity_logits[i]) > m.min_opacity)
            .collect();
        if alive.is_empty() {
            return Ok(());
        }
        let dead = n - alive.len();
        let grow = ((n as f32 * m.grow) as usize).min(m.cap.saturating_sub(n));
        let weights: Vec<f64> = alive
            .iter()
            .map(|&i| sigmoid(host.opacity_logits[i]) as f64)
            .collect();
        let total: f64 = weights.iter().sum();
        let seed = splitmix64(self.config.seed ^ 0x3C3C, self.step as u64);
        // Sample (dead + grow) sources by opacity, by inverse CDF.
        let mut cdf = Vec::with_capacity(weights.len());
        let mut acc = 0.0;
        for w in &weights {
            acc += w / total;
            cdf.push(acc);
        }
        let mut copies = vec![0usize; n];
        for k in 0..(dead + grow) as u64 {
            let u = unit_f32(seed, k) as f64;
            let j = cdf.partition_point(|&c| c < u).min(alive.len() - 1);
            copies[alive[j]] += 1;
        }
        let mut keep: Vec<(usize, Keep)> = Vec::with_capacity(n + grow);
        for &i in &alive {
            let c = copies[i];
            if c == 0 {
                keep.push((i, Keep::Same));
            } else {
                for _ in 0..=c {
                    keep.push((i, Keep::Share(c + 1)));
                }
            }
        }
        let next = rebuild(&host, &moments, &keep, seed);
        self.upload(ctx, &next.0, &next.1)
    }
}

/// Opacity and scale factor of each of `k` copies of a splat of opacity
/// `o` that together render as the original did (Kheradmand et al. 2024,
/// Eq. 9, as gsplat's `compute_relocation`): `o' = 1 - (1 - o)^(1/k)` and
/// the scale times `o / Σ_{i=1..k} Σ_{j<i} C(i-1, j) (-1)^j o'^(j+1) / √(j+1)`.
pub fn relocated(o: f64, k: usize) -> (f64, f64) {
    let o_new = 1.0 - (1.0 - o).powf(1.0 / k as f64);
    let mut denom = 0.0;
    for i in 1..=k {
        let mut binom = 1.0f64; // C(i-1, j), built up over j
        for j in 0..i {
            if j > 0 {
                binom = binom * (i - j) as f64 / j as f64;
            }
            let sign = if j % 2 == 0 { 1.0 } else { -1.0 };
            denom += binom * sign * o_new.powi(j as i32 + 1) / ((j + 1) as f64).sqrt();
        }
    }
    let factor = if denom > 0.0 { o / denom } else { 1.0 };
    (o_new, factor)
}
