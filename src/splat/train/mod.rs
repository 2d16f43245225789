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

mod config;
mod default;
mod init;
mod mcmc;

use config::log_linear;
pub use config::{
    DefaultStrategy, DepthWeight, LearningRates, McmcStrategy, Strategy, TrainConfig,
};
pub use init::{random_in_frusta, with_degree};
pub use mcmc::relocated;
use mcmc::{MCMC_NOISE, MCMC_REGULARISE};

use bytemuck::{Pod, Zeroable};
use glam::{DMat3, DQuat, DVec3};

use crate::gpu::kernel::grid_1d;
use crate::gpu::{GpuContext, Result, Shader, Tensor};
use crate::seeded::{splitmix64, unit_f32};
use crate::splat::adam::{Adam, AdamState, Rates};
use crate::splat::camera::SplatCamera;
use crate::splat::gpu::{chunk_len, param_widths, Splats};
use crate::splat::loss::{DepthLoss, PhotometricLoss, Target};
use crate::splat::rasterize::Rasterizer;
use crate::splat::splats::{logit, HostSplats};
use crate::splat::RenderOptions;

/// `shaders/splat/densify.wgsl`.
pub static SHADER: Shader = crate::shader!("splat/densify.wgsl");

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct DensifyParams {
    n: u32,
    _pad: u32,
    half_width: f32,
    half_height: f32,
}

crate::kernel_entry!(static ACCUMULATE: DensifyParams = SHADER, "accumulate";);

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
            kernel.launch(ctx, &p, &bindings, grid_1d(ctx, n, 256))?;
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
        Ok(StepStats {
            step: self.step,
            loss,
            splats: self.splats.len,
            intersections,
        })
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

    /// Densifies when the strategy says so at this step (call it after each
    /// [`Trainer::step`]: the loop, not the step, changes the splat set, as
    /// brush and gsplat keep them apart); returns the splats after it.
    pub fn refine(&mut self, ctx: &GpuContext) -> Result<usize> {
        let step = self.step;
        let iterations = self.config.iterations;
        match self.config.strategy {
            Strategy::Default(d) => {
                let stop = scaled_stop(d.refine_stop, iterations);
                let refining =
                    step >= d.refine_start && step <= stop && step % d.refine_every.max(1) == 0;
                let reset = d.reset_every > 0 && step % d.reset_every == 0 && step <= stop;
                if refining {
                    self.densify_default(ctx, &d)?;
                }
                if reset {
                    self.reset_opacity(ctx)?;
                }
            }
            Strategy::Mcmc(m) => {
                let refining = step >= m.refine_start
                    && step <= scaled_stop(m.refine_stop, iterations)
                    && step % m.refine_every.max(1) == 0;
                if refining {
                    self.relocate_mcmc(ctx, &m)?;
                }
            }
        }
        Ok(self.splats.len)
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

/// The last densifying step of a run of `iterations` steps: the
/// strategies' stops are INRIA's and gsplat's for 30,000 steps (densify
/// until 15,000, relocate until 25,000), so a shorter run stops at the same
/// share of its length, as gsplat's `steps_scaler` scales them. Without it
/// a 3,000-step run ended on its opacity reset (every splat at 0.01: a
/// black render, measured 5 dB held out on a phone video) and a 7,000-step
/// run reset at 6,000 and densified to its last step.
pub fn scaled_stop(stop: usize, iterations: usize) -> usize {
    const INRIA_STEPS: usize = 30_000;
    stop.min(stop * iterations / INRIA_STEPS)
}
