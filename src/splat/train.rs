//! Training splats from posed images: INRIA's recipe on the GPU. Each step
//! renders one training view, takes the photometric loss and its gradient,
//! runs the backward pass and an Adam step per parameter buffer (each with
//! its own learning rate; the means' decays log-linearly and scales with the
//! scene extent), raises the SH degree every 1,000 steps, and densifies:
//! INRIA's clone/split/prune by the screen-space gradient with opacity
//! resets ([`Strategy::Default`]), or a budgeted relocation of dead splats
//! as gsplat's MCMCStrategy does ([`Strategy::Mcmc`]). Densification changes
//! the splat count, so it runs on the CPU every `refine_every` steps (the
//! parameters and Adam moments round-trip once per hundred steps). Views
//! with a depth map add INRIA's inverse-depth term ([`DepthWeight`]).

use bytemuck::{Pod, Zeroable};
use glam::{DMat3, DQuat, DVec3};

use super::adam::{Adam, AdamState, Rates};
use super::camera::SplatCamera;
use super::gpu::{chunk_len, param_widths, Splats};
use super::loss::{DepthLoss, PhotometricLoss, Target};
use super::rasterize::Rasterizer;
use super::splats::{logit, HostSplats};
use super::RenderOptions;
use crate::gpu::kernel::grid_1d;
use crate::gpu::{GpuContext, Result, Shader, Tensor};
use crate::seeded::{splitmix64, unit_f32};

/// `shaders/splat/densify.wgsl`.
pub static SHADER: Shader = Shader {
    name: "splat/densify.wgsl",
    source: include_str!("../../shaders/splat/densify.wgsl"),
};

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct DensifyParams {
    n: u32,
    _pad: u32,
    half_width: f32,
    half_height: f32,
}

crate::kernel_entry!(static ACCUMULATE: DensifyParams = SHADER, "accumulate";);

/// `shaders/splat/mcmc.wgsl`.
pub static MCMC_SHADER: Shader = Shader {
    name: "splat/mcmc.wgsl",
    source: include_str!("../../shaders/splat/mcmc.wgsl"),
};

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct McmcParams {
    n: u32,
    first: u32,
    seed: u32,
    step: u32,
    opacity_reg: f32,
    scale_reg: f32,
    noise_scale: f32,
    _pad: u32,
}

crate::kernel_entry!(static MCMC_REGULARISE: McmcParams = MCMC_SHADER, "regularise";);
crate::kernel_entry!(static MCMC_NOISE: McmcParams = MCMC_SHADER, "noise";);

/// Learning rates (INRIA's, per parameter).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LearningRates {
    /// Means at the first step, times the scene extent.
    pub means_init: f32,
    /// Means at the last step, times the scene extent (log-linear between).
    pub means_final: f32,
    /// SH DC.
    pub sh_dc: f32,
    /// SH degrees 1-3.
    pub sh_rest: f32,
    /// Opacity logits.
    pub opacity: f32,
    /// Log-scales.
    pub scales: f32,
    /// Quaternions.
    pub quats: f32,
}

impl Default for LearningRates {
    fn default() -> Self {
        Self {
            means_init: 1.6e-4,
            means_final: 1.6e-6,
            sh_dc: 2.5e-3,
            sh_rest: 2.5e-3 / 20.0,
            opacity: 0.025,
            scales: 5e-3,
            quats: 1e-3,
        }
    }
}

/// INRIA's densification (gsplat's DefaultStrategy).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DefaultStrategy {
    /// First step that densifies.
    pub refine_start: usize,
    /// Last step that densifies.
    pub refine_stop: usize,
    /// Steps between densifications.
    pub refine_every: usize,
    /// Mean NDC gradient above which a splat is cloned or split.
    pub grad_threshold: f32,
    /// Splats whose largest scale is above this share of the extent split,
    /// the others are cloned.
    pub dense_fraction: f32,
    /// Splats below this opacity are pruned.
    pub prune_opacity: f32,
    /// After the first opacity reset, splats larger than this share of the
    /// extent are pruned.
    pub prune_scale: f32,
    /// ... and those larger than this many pixels on screen.
    pub prune_screen: f32,
    /// Steps between opacity resets (to 0.01).
    pub reset_every: usize,
}

impl Default for DefaultStrategy {
    fn default() -> Self {
        Self {
            refine_start: 500,
            refine_stop: 15_000,
            refine_every: 100,
            grad_threshold: 2e-4,
            dense_fraction: 0.01,
            prune_opacity: 0.005,
            prune_scale: 0.1,
            prune_screen: 20.0,
            reset_every: 3000,
        }
    }
}

/// gsplat's MCMCStrategy: dead splats relocated onto live ones, a budget of
/// splats grown by 5% per refinement, noise on the means of faint splats.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct McmcStrategy {
    /// Most splats.
    pub cap: usize,
    /// First step that refines.
    pub refine_start: usize,
    /// Last step that refines.
    pub refine_stop: usize,
    /// Steps between refinements.
    pub refine_every: usize,
    /// Splats below this opacity are dead.
    pub min_opacity: f32,
    /// Growth per refinement.
    pub grow: f32,
    /// Scale of the noise added to the means (times the means' learning rate).
    pub noise_lr: f32,
    /// Weight of the mean-opacity regulariser.
    pub opacity_reg: f32,
    /// Weight of the mean-scale regulariser.
    pub scale_reg: f32,
}

impl Default for McmcStrategy {
    fn default() -> Self {
        Self {
            cap: 1_000_000,
            refine_start: 500,
            refine_stop: 25_000,
            refine_every: 100,
            min_opacity: 0.005,
            grow: 0.05,
            noise_lr: 5e5,
            opacity_reg: 0.01,
            scale_reg: 0.01,
        }
    }
}

/// How the splat set changes during training.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Strategy {
    /// INRIA's clone / split / prune with opacity resets.
    Default(DefaultStrategy),
    /// gsplat's MCMC relocation with a splat budget.
    Mcmc(McmcStrategy),
}

/// Weight of the depth term on views with a depth map: INRIA's depth
/// regularisation, log-linear from `init` at the first step to `last` at
/// the last (so depth shapes the early geometry and colour refines it
/// later); `init = 0` turns the term off.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthWeight {
    /// Weight at the first step (INRIA: 1).
    pub init: f32,
    /// Weight at the last step (INRIA: 0.01).
    pub last: f32,
}

impl Default for DepthWeight {
    fn default() -> Self {
        Self::starting_at(1.0)
    }
}

impl DepthWeight {
    /// No depth term.
    pub const OFF: Self = Self {
        init: 0.0,
        last: 0.0,
    };

    /// INRIA's schedule from `init`: down to a hundredth of it by the last step.
    pub fn starting_at(init: f32) -> Self {
        Self {
            init,
            last: init / 100.0,
        }
    }

    /// The weight at `t` of `iterations` steps (0-based).
    pub fn at(&self, t: usize, iterations: usize) -> f32 {
        if self.init <= 0.0 {
            return 0.0;
        }
        log_linear(self.init, self.last.max(1e-12), t, iterations)
    }
}

/// `a` at step 0 to `b` at step `iterations`, log-linearly.
fn log_linear(a: f32, b: f32, t: usize, iterations: usize) -> f32 {
    let f = (t as f64 / iterations.max(1) as f64).clamp(0.0, 1.0);
    ((a as f64).ln() * (1.0 - f) + (b as f64).ln() * f).exp() as f32
}

/// What a training run does.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrainConfig {
    /// Steps (INRIA: 30,000).
    pub iterations: usize,
    /// Highest SH degree, reached one degree per `sh_every` steps.
    pub sh_degree: usize,
    /// Steps per SH degree.
    pub sh_every: usize,
    /// Learning rates.
    pub lr: LearningRates,
    /// Densification.
    pub strategy: Strategy,
    /// The loss's SSIM weight.
    pub lambda: f32,
    /// The depth term's weight on views with a depth map.
    pub depth_weight: DepthWeight,
    /// The renderer's constants (background, antialiasing, ...).
    pub render: RenderOptions,
    /// Seed of the view order and of the densification's sampling.
    pub seed: u64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            iterations: 30_000,
            sh_degree: 3,
            sh_every: 1000,
            lr: LearningRates::default(),
            strategy: Strategy::Default(DefaultStrategy::default()),
            lambda: 0.2,
            depth_weight: DepthWeight::default(),
            render: RenderOptions::default(),
            seed: 0,
        }
    }
}

/// What one step reports.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepStats {
    /// The step just taken (1-based).
    pub step: usize,
    /// The loss of this step's view (the depth term included), when it was
    /// read back.
    pub loss: Option<f64>,
    /// Splats after the step.
    pub splats: usize,
    /// (tile, splat) intersections rendered.
    pub intersections: usize,
}

/// A training run in progress: the splats, their Adam moments, and the
/// densification statistics. Drive it with [`Trainer::step`].
pub struct Trainer {
    /// The configuration.
    pub config: TrainConfig,
    /// Scene extent (INRIA's camera radius × 1.1): scales the means' rate
    /// and the densification's size thresholds.
    pub extent: f32,
    splats: Splats,
    states: Vec<AdamState>,
    stats: Tensor,
    step: usize,
    adam: Adam,
    loss: PhotometricLoss,
}

impl Trainer {
    /// Starts from `init` (promoted to the configured SH degree).
    pub fn new(
        ctx: &GpuContext,
        init: &HostSplats,
        extent: f32,
        config: TrainConfig,
    ) -> Result<Self> {
        let init = with_degree(init, config.sh_degree);
        let splats = Splats::upload(ctx, &init)?;
        let states = zero_states(ctx, &splats)?;
        let stats = Tensor::zeros(ctx, &[splats.len.max(1), 3])?;
        Ok(Self {
            config,
            extent: extent.max(1e-6),
            splats,
            states,
            stats,
            step: 0,
            adam: Adam::default(),
            loss: PhotometricLoss {
                lambda: config.lambda,
            },
        })
    }

    /// The splats now.
    pub fn splats(&self) -> &Splats {
        &self.splats
    }

    /// Steps taken.
    pub fn steps(&self) -> usize {
        self.step
    }

    /// The SH degree in use now.
    pub fn active_sh_degree(&self) -> usize {
        (self.step / self.config.sh_every.max(1)).min(self.config.sh_degree)
    }

    /// The rasterizer of the current step (active SH degree).
    pub fn rasterizer(&self, ctx: &GpuContext) -> Rasterizer {
        Rasterizer::new(
            ctx,
            RenderOptions {
                sh_degree: Some(self.active_sh_degree()),
                ..self.config.render
            },
        )
    }

    /// The means' learning rate at step `t` (0-based), times the extent.
    pub fn means_lr(&self, t: usize) -> f32 {
        let lr = &self.config.lr;
        log_linear(lr.means_init, lr.means_final, t, self.config.iterations) * self.extent
    }

    /// One step on `camera`'s view of `target` (with the depth term when
    /// the target has a depth map); reads the loss back when `read_loss`
    /// (a readback costs a sync).
    pub fn step(
        &mut self,
        ctx: &GpuContext,
        camera: &SplatCamera,
        target: &Target,
        read_loss: bool,
    ) -> Result<StepStats> {
        let rast = self.rasterizer(ctx);
        let render = rast.render(ctx, &self.splats, camera)?;
        let out = self.loss.forward(ctx, &render.rgb, target)?;
        let weight = self
            .config
            .depth_weight
            .at(self.step, self.config.iterations);
        let depth_map = match &target.depth {
            Some(d) if weight > 0.0 => {
                Some(DepthLoss { weight }.forward(ctx, &render.depth, d, &out.v_image)?)
            }
            _ => None,
        };
        let (grads, v_projected) =
            rast.backward(ctx, &self.splats, camera, &render, &out.v_image)?;
        // Densification statistics.
        let n = self.splats.len;
        if n > 0 {
            let p = DensifyParams {
                n: n as u32,
                _pad: 0,
                half_width: camera.size.width as f32 * 0.5,
                half_height: camera.size.height as f32 * 0.5,
            };
            let kernel = ACCUMULATE.kernel().with("WG", 256);
            let bindings = [
                render.projection.projected.binding(),
                v_projected.binding(),
                self.stats.binding(),
            ];
            ctx.dispatch(
                kernel.spec(),
                bytemuck::bytes_of(&p),
                &bindings,
                grid_1d(ctx, n, 256),
            )?;
        }
        if let Strategy::Mcmc(m) = self.config.strategy {
            self.mcmc(ctx, &MCMC_REGULARISE, &m, Some(&grads))?;
        }
        self.adam_step(ctx, &grads)?;
        if let Strategy::Mcmc(m) = self.config.strategy {
            self.mcmc(ctx, &MCMC_NOISE, &m, None)?;
        }
        self.step += 1;
        let loss = if read_loss {
            let mean = |t: &Tensor| -> Result<f64> {
                let v = t.to_vec(ctx)?;
                Ok(v.iter().map(|&x| x as f64).sum::<f64>() / v.len().max(1) as f64)
            };
            let depth = match &depth_map {
                Some(m) => mean(m)?,
                None => 0.0,
            };
            Some(mean(&out.loss_map)? + depth)
        } else {
            None
        };
        let intersections = render.intersections;
        self.refine(ctx)?;
        Ok(StepStats {
            step: self.step,
            loss,
            splats: self.splats.len,
            intersections,
        })
    }

    /// One of the MCMC strategy's per-step kernels over every chunk of splats:
    /// the regularisers' gradients (with `grads`) or the noise on the means.
    fn mcmc(
        &self,
        ctx: &GpuContext,
        entry: &'static crate::gpu::Entry<McmcParams>,
        m: &McmcStrategy,
        grads: Option<&super::project::SplatGrads>,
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
            ctx.dispatch(
                kernel.spec(),
                bytemuck::bytes_of(&p),
                &bindings,
                grid_1d(ctx, len, 256),
            )?;
        }
        Ok(())
    }

    fn adam_step(&self, ctx: &GpuContext, grads: &super::project::SplatGrads) -> Result<()> {
        let n = self.splats.len;
        if n == 0 {
            return Ok(());
        }
        let t = self.step;
        let lr = &self.config.lr;
        let widths = param_widths(self.splats.sh_degree);
        let chunk_splats = chunk_len(ctx, &widths)?;
        let rates = [
            Rates::uniform(self.means_lr(t)),
            Rates::uniform(lr.scales),
            Rates::uniform(lr.quats),
            Rates::uniform(lr.opacity),
            // The DC and the higher degrees share each splat's row.
            Rates {
                lr: lr.sh_rest,
                row: widths[4],
                head: 3,
                head_lr: lr.sh_dc,
            },
        ];
        let params = self.splats.params();
        let gparams = grads.params();
        for k in 0..5 {
            let rates = Rates {
                row: if k == 4 { widths[4] } else { 1 },
                ..rates[k]
            };
            self.adam.step(
                ctx,
                params[k],
                gparams[k],
                &self.states[k],
                rates,
                t as u32 + 1,
                n * widths[k],
                chunk_splats * widths[k],
            )?;
        }
        Ok(())
    }

    /// Densifies when the strategy says so.
    fn refine(&mut self, ctx: &GpuContext) -> Result<()> {
        let step = self.step;
        match self.config.strategy {
            Strategy::Default(d) => {
                let refining = step >= d.refine_start
                    && step <= d.refine_stop
                    && step % d.refine_every.max(1) == 0;
                let reset = d.reset_every > 0 && step % d.reset_every == 0 && step <= d.refine_stop;
                if refining {
                    self.densify_default(ctx, &d)?;
                }
                if reset {
                    self.reset_opacity(ctx)?;
                }
            }
            Strategy::Mcmc(m) => {
                let refining = step >= m.refine_start
                    && step <= m.refine_stop
                    && step % m.refine_every.max(1) == 0;
                if refining {
                    self.relocate_mcmc(ctx, &m)?;
                }
            }
        }
        Ok(())
    }

    /// INRIA's clone / split / prune.
    fn densify_default(&mut self, ctx: &GpuContext, d: &DefaultStrategy) -> Result<()> {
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
    fn reset_opacity(&mut self, ctx: &GpuContext) -> Result<()> {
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

    /// gsplat's MCMC refinement: dead splats move onto live ones sampled by
    /// opacity, with the opacity and scale correction of Kheradmand et al.
    /// (2024), then the set grows by `grow` up to the cap.
    fn relocate_mcmc(&mut self, ctx: &GpuContext, m: &McmcStrategy) -> Result<()> {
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

    /// The splats and their moments on the CPU.
    fn download(&self, ctx: &GpuContext) -> Result<(HostSplats, Moments)> {
        let host = self.splats.download(ctx)?;
        let widths = param_widths(self.splats.sh_degree);
        let mut moments = Vec::with_capacity(5);
        for (s, w) in self.states.iter().zip(widths) {
            let take = |t: &Tensor| -> Result<Vec<f32>> {
                let mut v = t.to_vec(ctx)?;
                v.truncate(host.len() * w);
                Ok(v)
            };
            moments.push((take(&s.m)?, take(&s.v)?));
        }
        Ok((host, moments))
    }

    fn upload(
        &mut self,
        ctx: &GpuContext,
        host: &HostSplats,
        moments: &[(Vec<f32>, Vec<f32>)],
    ) -> Result<()> {
        self.splats = Splats::upload(ctx, host)?;
        let n = host.len().max(1);
        let widths = param_widths(host.sh_degree);
        let mut states = Vec::with_capacity(5);
        for ((m, v), w) in moments.iter().zip(widths) {
            let pad = |x: &[f32]| {
                let mut x = x.to_vec();
                x.resize(n * w, 0.0);
                x
            };
            states.push(AdamState {
                m: Tensor::from_slice(ctx, &pad(m), &[n * w])?,
                v: Tensor::from_slice(ctx, &pad(v), &[n * w])?,
            });
        }
        self.states = states;
        self.stats = Tensor::zeros(ctx, &[n, 3])?;
        Ok(())
    }
}

/// Adam's (m, v) per parameter buffer on the CPU.
type Moments = Vec<(Vec<f32>, Vec<f32>)>;

/// What becomes of a source splat in the next set.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Keep {
    /// Unchanged (a kept splat, or one of a clone's two copies).
    Same,
    /// Half `k` of a split: a new mean sampled from the splat's Gaussian,
    /// scales divided by 1.6, fresh moments.
    Split(u8),
    /// One of `k` copies sharing the source's opacity and volume (MCMC).
    Share(usize),
}

/// The next splat set and its moments (new splats start with zero moments).
fn rebuild(
    host: &HostSplats,
    moments: &[(Vec<f32>, Vec<f32>)],
    keep: &[(usize, Keep)],
    seed: u64,
) -> (HostSplats, Moments) {
    let widths = param_widths(host.sh_degree);
    let k3 = widths[4];
    let mut out = HostSplats {
        sh_degree: host.sh_degree,
        ..Default::default()
    };
    let mut mom: Vec<(Vec<f32>, Vec<f32>)> = widths
        .iter()
        .map(|w| {
            (
                Vec::with_capacity(keep.len() * w),
                Vec::with_capacity(keep.len() * w),
            )
        })
        .collect();
    let gauss = |k: u64| {
        // Box-Muller from two uniforms.
        let (a, b) = (
            unit_f32(seed, 2 * k).max(1e-7) as f64,
            unit_f32(seed, 2 * k + 1) as f64,
        );
        (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
    };
    let mut draws = 0u64;
    let mut seen_first = vec![false; host.len()];
    for &(i, what) in keep {
        let mut mean = host.means[i];
        let mut log_scale = host.log_scales[i];
        let mut logit_o = host.opacity_logits[i];
        let fresh = match what {
            Keep::Same => {
                // The first copy keeps the source's moments, a clone's second starts fresh.
                let first = !seen_first[i];
                seen_first[i] = true;
                !first
            }
            Keep::Split(_) => {
                let q = host.quats[i];
                let r = DMat3::from_quat(
                    DQuat::from_xyzw(q[1] as f64, q[2] as f64, q[3] as f64, q[0] as f64)
                        .normalize(),
                );
                let s = DVec3::new(
                    (log_scale[0] as f64).exp(),
                    (log_scale[1] as f64).exp(),
                    (log_scale[2] as f64).exp(),
                );
                let z = DVec3::new(gauss(draws), gauss(draws + 1), gauss(draws + 2));
                draws += 3;
                let offset = r * (s * z);
                for c in 0..3 {
                    mean[c] += offset[c] as f32;
                    log_scale[c] -= 1.6f32.ln();
                }
                true
            }
            Keep::Share(k) => {
                let (o, scale) = relocated(sigmoid(logit_o) as f64, k);
                logit_o = logit(o.clamp(1e-6, 1.0 - 1e-6) as f32);
                for v in &mut log_scale {
                    *v += scale.ln() as f32;
                }
                // Every copy, the source included, restarts its moments (gsplat).
                true
            }
        };
        out.means.push(mean);
        out.log_scales.push(log_scale);
        out.quats.push(host.quats[i]);
        out.opacity_logits.push(logit_o);
        out.sh.extend_from_slice(&host.sh[i * k3..(i + 1) * k3]);
        for (p, w) in widths.iter().enumerate() {
            let (m, v) = &moments[p];
            if fresh {
                mom[p].0.extend(std::iter::repeat_n(0.0, *w));
                mom[p].1.extend(std::iter::repeat_n(0.0, *w));
            } else {
                mom[p].0.extend_from_slice(&m[i * w..(i + 1) * w]);
                mom[p].1.extend_from_slice(&v[i * w..(i + 1) * w]);
            }
        }
    }
    (out, mom)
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

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

fn zero_states(ctx: &GpuContext, splats: &Splats) -> Result<Vec<AdamState>> {
    let n = splats.len.max(1);
    param_widths(splats.sh_degree)
        .iter()
        .map(|w| AdamState::zeros(ctx, &[n * w]))
        .collect()
}

/// `splats` with SH coefficients up to `degree` (new ones 0, extra dropped).
pub fn with_degree(splats: &HostSplats, degree: usize) -> HostSplats {
    let (k0, k1) = (super::sh_coeffs(splats.sh_degree), super::sh_coeffs(degree));
    let mut sh = Vec::with_capacity(splats.len() * k1 * 3);
    for i in 0..splats.len() {
        let row = &splats.sh[i * k0 * 3..(i + 1) * k0 * 3];
        for k in 0..k1 {
            if k < k0 {
                sh.extend_from_slice(&row[3 * k..3 * k + 3]);
            } else {
                sh.extend_from_slice(&[0.0; 3]);
            }
        }
    }
    HostSplats {
        sh_degree: degree,
        sh,
        ..splats.clone()
    }
}

/// The training view of step `step` (0-based) among `n`: each epoch visits
/// every view once in an order shuffled from `seed` and the epoch, so a
/// resumed run sees the same sequence.
pub fn view_for_step(seed: u64, step: usize, n: usize) -> usize {
    let (epoch, at) = (step / n.max(1), step % n.max(1));
    let s = splitmix64(seed ^ 0x71E7, epoch as u64);
    let mut order: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        let j = (splitmix64(s, i as u64) % (i as u64 + 1)) as usize;
        order.swap(i, j);
    }
    order.get(at).copied().unwrap_or(0)
}

/// `count` splats at random points inside the cameras' frusta (depth
/// uniform up to twice the extent), grey, when no point cloud is given.
pub fn random_in_frusta(
    cameras: &[SplatCamera],
    count: usize,
    extent: f32,
    seed: u64,
) -> HostSplats {
    let mut points = Vec::with_capacity(count);
    for k in 0..count as u64 {
        let c = &cameras[(splitmix64(seed, 4 * k) % cameras.len().max(1) as u64) as usize];
        let u = unit_f32(seed, 4 * k + 1) as f64 * c.size.width as f64;
        let v = unit_f32(seed, 4 * k + 2) as f64 * c.size.height as f64;
        let z = (0.05 + unit_f32(seed, 4 * k + 3) as f64 * 2.0) * extent as f64;
        let p = DVec3::new((u - c.cx) / c.fx * z, (v - c.cy) / c.fy * z, z);
        let world = c.rotation.transpose() * (p - c.translation);
        points.push((world, [0.5f32; 3]));
    }
    HostSplats::from_points(&points, 0)
}

/// The trainer's state as named tensors (parameters, Adam moments) for a
/// checkpoint, and back.
impl Trainer {
    /// Parameters and moments on the CPU, named, with the step.
    pub fn state(&self, ctx: &GpuContext) -> Result<TrainState> {
        let (splats, moments) = self.download(ctx)?;
        Ok(TrainState {
            step: self.step,
            splats,
            moments,
        })
    }

    /// Continues from a saved state (same configuration and scene).
    pub fn resume(
        ctx: &GpuContext,
        state: &TrainState,
        extent: f32,
        config: TrainConfig,
    ) -> Result<Self> {
        let mut t = Self::new(ctx, &state.splats, extent, config)?;
        t.upload(ctx, &state.splats, &state.moments)?;
        t.step = state.step;
        Ok(t)
    }
}

/// A checkpoint's content.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainState {
    /// Steps taken.
    pub step: usize,
    /// The splats.
    pub splats: HostSplats,
    /// Adam's (m, v) per parameter buffer, in [`Splats::params`] order.
    pub moments: Vec<(Vec<f32>, Vec<f32>)>,
}
