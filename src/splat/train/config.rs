//! What a training run does: learning rates, the densification
//! strategies' settings, the depth term's schedule, and the whole
//! configuration.

use crate::splat::RenderOptions;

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
pub(super) fn log_linear(a: f32, b: f32, t: usize, iterations: usize) -> f32 {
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
