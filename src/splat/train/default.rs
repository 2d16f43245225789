//! INRIA's densification (gsplat's DefaultStrategy): clone small splats
//! and split large ones whose mean screen-space gradient is high, prune
//! faint and oversized ones, and reset opacities on schedule.

use super::config::DefaultStrategy;
use super::{rebuild, sigmoid, Keep, Trainer};
use crate::gpu::{GpuContext, Result};
use crate::seeded::splitmix64;
use crate::splat::splats::logit;

impl Trainer {
    /// INRIA's clone / split / prune.
    pub(super) fn densify_default(&mut self, ctx: &GpuContext, d: &DefaultStrategy) -> Result<()> {
        let (host, moments) = self.download(ctx)?;
        let stats = self.stats.to_vec(ctx)?;
        let n = host.len();
        let extent = self.extent;
        let mut keep: Vec<(usize, Keep)> = Vec::with_capacity(n);
        for i in 0..n {
            let (sum, seen, radius) = (stats[3 * i], stats[3 * i + 1], stats[3 * i + 2]);
            let grad = if seen > 0.0 { sum / seen } else { 0.0 };
            let opacity = sigmoid(host.opacity_logits[i]);
            let size = host.log_scales[i]
                .iter()
                .fold(f32::MIN, |m, &v| m.max(v))
                .exp();
            let after_reset = self.step > d.reset_every;
            // NaN opacity fails `>=` and is pruned.
            let prune = opacity.partial_cmp(&d.prune_opacity) == Some(std::cmp::Ordering::Less)
                || opacity.is_nan()
                || (after_reset && (size > d.prune_scale * extent || radius > d.prune_screen))
                || !host.means[i].iter().all(|v| v.is_finite());
            if prune {
                continue;
            }
            if grad > d.grad_threshold {
                if size <= d.dense_fraction * extent {
                    keep.push((i, Keep::Same));
                    keep.push((i, Keep::Same));
                } else {
                    keep.push((i, Keep::Split(0)));
                    keep.push((i, Keep::Split(1)));
                }
            } else {
                keep.push((i, Keep::Same));
            }
        }
        let seed = splitmix64(self.config.seed ^ 0x5EED, self.step as u64);
        let next = rebuild(&host, &moments, &keep, seed);
        self.upload(ctx, &next.0, &next.1)
    }

    /// Opacities to at most 0.01 (INRIA's reset), their moments to zero.
    pub(super) fn reset_opacity(&mut self, ctx: &GpuContext) -> Result<()> {
        let (mut host, mut moments) = self.download(ctx)?;
        let cap = logit(0.01);
        for l in &mut host.opacity_logits {
            *l = l.min(cap);
        }
        let (m, v) = &mut moments[3];
        m.fill(0.0);
        v.fill(0.0);
        self.upload(ctx, &host, &moments)
    }
}
