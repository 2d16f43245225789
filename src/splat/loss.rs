//! The photometric loss `(1 - λ) L1 + λ (1 - SSIM)` and its gradient on the
//! GPU (`shaders/splat/loss.wgsl`, one pixel per invocation, and
//! `shaders/splat/loss_runs.wgsl`, runs of 8 for CPU adapters: see
//! [`SsimLayout`]), with the f64 CPU reference beside it.
//! SSIM is INRIA's: an 11×11 Gaussian window (σ = 1.5) with zero padding,
//! C1 = 0.01², C2 = 0.03², averaged over pixels and channels. When a depth
//! map is known, [`DepthLoss`] adds INRIA's depth regularisation
//! (`shaders/splat/depth_loss.wgsl`).

use bytemuck::{Pod, Zeroable};

use crate::gpu::kernel::{grid_1d, Kernel};
use crate::gpu::{GpuContext, GpuError, Result, Shader, Tensor};

/// `shaders/splat/loss.wgsl`.
pub static SHADER: Shader = crate::shader!("splat/loss.wgsl");

/// INRIA's SSIM weight.
pub const DEFAULT_LAMBDA: f32 = 0.2;
const RADIUS: usize = 5;
const WG: u32 = 256;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct LossParams {
    width: u32,
    height: u32,
    lambda: f32,
    inv_count: f32,
    taps: [[f32; 4]; 3],
}

crate::kernel_entry!(static SSIM_H: LossParams = SHADER, "ssim_h";);
crate::kernel_entry!(static SSIM_V: LossParams = SHADER, "ssim_v";);
crate::kernel_entry!(static SSIM_GRAD_H: LossParams = SHADER, "ssim_grad_h";);
crate::kernel_entry!(static SSIM_GRAD_V: LossParams = SHADER, "ssim_grad_v";);

/// `shaders/splat/loss_runs.wgsl`.
pub static RUNS_SHADER: Shader = crate::shader!("splat/loss_runs.wgsl");

crate::kernel_entry!(static RUNS_H: LossParams = RUNS_SHADER, "ssim_h";);
crate::kernel_entry!(static RUNS_V: LossParams = RUNS_SHADER, "ssim_v";);
crate::kernel_entry!(static RUNS_GRAD_H: LossParams = RUNS_SHADER, "ssim_grad_h";);
crate::kernel_entry!(static RUNS_GRAD_V: LossParams = RUNS_SHADER, "ssim_grad_v";);

/// Pixels a run of `loss_runs.wgsl` blurs (its `RUN`).
const RUN: usize = 8;
const RUNS_WG: u32 = 64;

/// How the SSIM passes split the image among invocations.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SsimLayout {
    /// One (pixel, channel) per invocation: each output loads its 11 taps
    /// (what a GPU's coalesced loads serve well).
    PerPixel,
    /// A run of 8 neighbours along the pass per invocation, the 18 inputs
    /// they share loaded once into registers: llvmpipe turns every storage
    /// load into a scalar loop over its lanes, so a quarter of the loads is
    /// most of the time.
    Runs,
}

impl SsimLayout {
    /// The layout for `ctx`'s kernel class (runs on CPU adapters).
    pub fn for_context(ctx: &GpuContext) -> Self {
        match ctx.kernel_class() {
            crate::gpu::AdapterClass::Cpu => SsimLayout::Runs,
            _ => SsimLayout::PerPixel,
        }
    }
}

/// `shaders/splat/depth_loss.wgsl`.
pub static DEPTH_SHADER: Shader = crate::shader!("splat/depth_loss.wgsl");

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct DepthLossParams {
    pixels: u32,
    _pad: u32,
    weight: f32,
    weight_over_count: f32,
}

crate::kernel_entry!(static DEPTH_L1: DepthLossParams = DEPTH_SHADER, "depth_l1";);

/// The normalised 11-tap Gaussian window of σ = 1.5.
pub fn gaussian_taps() -> [f64; 2 * RADIUS + 1] {
    let mut t = [0.0; 2 * RADIUS + 1];
    for (i, v) in t.iter_mut().enumerate() {
        let x = i as f64 - RADIUS as f64;
        *v = (-x * x / (2.0 * 1.5 * 1.5)).exp();
    }
    let sum: f64 = t.iter().sum();
    t.map(|v| v / sum)
}

/// A target image on the GPU: RGBA8 words, row-major, and the view's
/// depth map when one is known.
pub struct Target {
    /// Width.
    pub width: usize,
    /// Height.
    pub height: usize,
    /// `[H * W]` packed RGBA8.
    pub words: Tensor,
    /// `[H * W]` depth along the optical axis (0 where unknown).
    pub depth: Option<Tensor>,
}

impl Target {
    /// Uploads an RGB image.
    pub fn upload(ctx: &GpuContext, image: &image::RgbImage) -> Result<Self> {
        let words: Vec<u32> = image
            .pixels()
            .map(|p| u32::from_le_bytes([p[0], p[1], p[2], 255]))
            .collect();
        Ok(Self {
            width: image.width() as usize,
            height: image.height() as usize,
            words: Tensor::from_u32(ctx, &words, &[words.len().max(1)])?,
            depth: None,
        })
    }

    /// Uploads an RGB image and, when given, its depth map (`[H * W]`, in
    /// the scene's units, 0 where unknown).
    pub fn upload_with_depth(
        ctx: &GpuContext,
        image: &image::RgbImage,
        depth: Option<&[f32]>,
    ) -> Result<Self> {
        let mut t = Self::upload(ctx, image)?;
        if let Some(d) = depth {
            if d.len() != t.width * t.height {
                return Err(GpuError::shape(
                    "depth target",
                    format!("{} depths for a {}x{} image", d.len(), t.width, t.height),
                ));
            }
            t.depth = Some(Tensor::from_slice(ctx, d, &[d.len().max(1)])?);
        }
        Ok(t)
    }
}

/// INRIA's depth regularisation: `weight · mean |1/D - 1/D*|` over all
/// pixels, where D is the rendered (alpha-normalised) expected depth and
/// D* the known depth; pixels without a target or without a render add 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthLoss {
    /// The term's weight at this step.
    pub weight: f32,
}

impl DepthLoss {
    /// Adds the term's gradient into the depth slot of `v_image`
    /// (`[H, W, 5]`) and returns its per-pixel values (`[H, W]`; their mean
    /// is the term).
    pub fn forward(
        &self,
        ctx: &GpuContext,
        depth: &Tensor,
        target: &Tensor,
        v_image: &Tensor,
    ) -> Result<Tensor> {
        let n = depth.numel();
        if target.numel() != n || v_image.numel() != 5 * n {
            return Err(GpuError::shape(
                "depth loss",
                format!(
                    "render depth {:?}, target {:?}, v_image {:?}",
                    depth.shape(),
                    target.shape(),
                    v_image.shape()
                ),
            ));
        }
        let loss_map = Tensor::uninit(ctx, &[n.max(1)])?;
        let p = DepthLossParams {
            pixels: n as u32,
            _pad: 0,
            weight: self.weight,
            weight_over_count: self.weight / n.max(1) as f32,
        };
        DEPTH_L1.kernel().with("WG", WG).launch(
            ctx,
            &p,
            &[
                depth.binding(),
                target.binding(),
                v_image.binding(),
                loss_map.binding(),
            ],
            grid_1d(ctx, n, WG),
        )?;
        Ok(loss_map)
    }

    /// CPU reference in f64: the term for rendered depths `d` against
    /// targets `t` (same length) and its gradient with respect to `d`.
    pub fn reference(&self, d: &[f64], t: &[f64]) -> (f64, Vec<f64>) {
        assert_eq!(d.len(), t.len());
        let n = d.len().max(1) as f64;
        let w = self.weight as f64;
        let mut loss = 0.0;
        let mut grad = vec![0.0; d.len()];
        for (i, (&d, &t)) in d.iter().zip(t).enumerate() {
            let known = |v: f64| v > 0.0 && v.is_finite();
            if !(known(d) && known(t)) {
                continue;
            }
            let r = 1.0 / d - 1.0 / t;
            loss += w * r.abs();
            grad[i] = w * r.signum() * (r != 0.0) as u8 as f64 * (-1.0 / (d * d)) / n;
        }
        (loss / n, grad)
    }
}

/// The loss of one rendered image against its target.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PhotometricLoss {
    /// Weight of the SSIM term.
    pub lambda: f32,
}

impl Default for PhotometricLoss {
    fn default() -> Self {
        Self {
            lambda: DEFAULT_LAMBDA,
        }
    }
}

/// The GPU loss: the gradient image and, per pixel and channel, the loss
/// terms (their mean is the loss).
pub struct LossOutput {
    /// `[H, W, 5]`: d loss / d rgb in the first three, zeros in the depth
    /// and alpha slots (other losses add there).
    pub v_image: Tensor,
    /// `[H, W, 3]` loss terms.
    pub loss_map: Tensor,
}

impl PhotometricLoss {
    /// The loss of `rendered` (`[H, W, 3]`) against `target`, and its
    /// gradient, in the layout that suits `ctx`.
    pub fn forward(
        &self,
        ctx: &GpuContext,
        rendered: &Tensor,
        target: &Target,
    ) -> Result<LossOutput> {
        self.forward_in(ctx, rendered, target, SsimLayout::for_context(ctx))
    }

    /// [`PhotometricLoss::forward`] in the given layout.
    pub fn forward_in(
        &self,
        ctx: &GpuContext,
        rendered: &Tensor,
        target: &Target,
        layout: SsimLayout,
    ) -> Result<LossOutput> {
        let (w, h) = (target.width, target.height);
        if rendered.numel() != w * h * 3 {
            return Err(GpuError::shape(
                "photometric loss",
                format!("render {:?} for a {w}x{h} target", rendered.shape()),
            ));
        }
        let n = w * h * 3;
        let taps = gaussian_taps();
        let mut packed = [[0f32; 4]; 3];
        for (i, t) in taps.iter().enumerate() {
            packed[i / 4][i % 4] = *t as f32;
        }
        let p = LossParams {
            width: w as u32,
            height: h as u32,
            lambda: self.lambda,
            inv_count: 1.0 / n as f32,
            taps: packed,
        };
        let moments = Tensor::uninit(ctx, &[n, 5])?;
        let partials = Tensor::uninit(ctx, &[n, 3])?;
        let partials_h = Tensor::uninit(ctx, &[n, 3])?;
        let loss_map = Tensor::uninit(ctx, &[h, w, 3])?;
        let v_image = Tensor::zeros(ctx, &[h, w, 5])?;
        // Invocations of a pass: per pixel and channel, or per run of 8
        // along the rows (`true`) or the columns and channel.
        let invocations = |along_rows: bool| match layout {
            SsimLayout::PerPixel => n,
            SsimLayout::Runs if along_rows => w.div_ceil(RUN) * h * 3,
            SsimLayout::Runs => h.div_ceil(RUN) * w * 3,
        };
        let run = |k: Kernel<LossParams>, along_rows: bool, bufs: &[&Tensor]| {
            let b: Vec<_> = bufs.iter().map(|t| t.binding()).collect();
            let wg = match layout {
                SsimLayout::PerPixel => WG,
                SsimLayout::Runs => RUNS_WG,
            };
            let grid = grid_1d(ctx, invocations(along_rows), wg);
            k.with("WG", wg).launch(ctx, &p, &b, grid)
        };
        let [h_pass, v_pass, grad_h, grad_v] = match layout {
            SsimLayout::PerPixel => [&SSIM_H, &SSIM_V, &SSIM_GRAD_H, &SSIM_GRAD_V],
            SsimLayout::Runs => [&RUNS_H, &RUNS_V, &RUNS_GRAD_H, &RUNS_GRAD_V],
        };
        run(h_pass.kernel(), true, &[rendered, &target.words, &moments])?;
        run(
            v_pass.kernel(),
            false,
            &[rendered, &target.words, &moments, &partials, &loss_map],
        )?;
        run(grad_h.kernel(), true, &[&partials, &partials_h])?;
        run(
            grad_v.kernel(),
            false,
            &[rendered, &target.words, &partials_h, &v_image],
        )?;
        Ok(LossOutput { v_image, loss_map })
    }

    /// CPU reference in f64: the loss of `x` against `y` (both `[H, W, 3]`
    /// in 0..1) and its gradient with respect to `x`.
    pub fn reference(&self, x: &[f64], y: &[f64], width: usize, height: usize) -> (f64, Vec<f64>) {
        let n = width * height * 3;
        assert_eq!(x.len(), n);
        assert_eq!(y.len(), n);
        let taps = gaussian_taps();
        let lambda = self.lambda as f64;
        let (c1, c2) = (1e-4, 9e-4);
        // Direct 2D window sums (no separability), so the GPU's passes are
        // checked against an independent formulation.
        let idx = |px: usize, py: usize, c: usize| (py * width + px) * 3 + c;
        let window = |px: usize, py: usize, f: &dyn Fn(usize) -> f64| -> f64 {
            let mut s = 0.0;
            for dy in 0..=2 * RADIUS {
                let qy = py as isize + dy as isize - RADIUS as isize;
                if qy < 0 || qy >= height as isize {
                    continue;
                }
                for dx in 0..=2 * RADIUS {
                    let qx = px as isize + dx as isize - RADIUS as isize;
                    if qx < 0 || qx >= width as isize {
                        continue;
                    }
                    s += taps[dx] * taps[dy] * f(qy as usize * width + qx as usize);
                }
            }
            s
        };
        let mut loss = 0.0;
        let mut a_map = vec![0.0; n];
        let mut b_map = vec![0.0; n];
        let mut c_map = vec![0.0; n];
        for py in 0..height {
            for px in 0..width {
                for c in 0..3 {
                    let mx = window(px, py, &|q| x[3 * q + c]);
                    let my = window(px, py, &|q| y[3 * q + c]);
                    let sxx = window(px, py, &|q| x[3 * q + c].powi(2)) - mx * mx;
                    let syy = window(px, py, &|q| y[3 * q + c].powi(2)) - my * my;
                    let sxy = window(px, py, &|q| x[3 * q + c] * y[3 * q + c]) - mx * my;
                    let (n1, n2) = (2.0 * mx * my + c1, 2.0 * sxy + c2);
                    let (d1, d2) = (mx * mx + my * my + c1, sxx + syy + c2);
                    let s = n1 * n2 / (d1 * d2);
                    let i = idx(px, py, c);
                    loss += (1.0 - lambda) * (x[i] - y[i]).abs() + lambda * (1.0 - s);
                    let ds_dmx = 2.0 * my * n2 / (d1 * d2) - s * 2.0 * mx / d1;
                    let ds_dsxx = -s / d2;
                    let ds_dsxy = 2.0 * n1 / (d1 * d2);
                    a_map[i] = ds_dmx - 2.0 * mx * ds_dsxx - my * ds_dsxy;
                    b_map[i] = ds_dsxx;
                    c_map[i] = ds_dsxy;
                }
            }
        }
        let mut grad = vec![0.0; n];
        for py in 0..height {
            for px in 0..width {
                for c in 0..3 {
                    let i = idx(px, py, c);
                    let ba = window(px, py, &|q| a_map[3 * q + c]);
                    let bb = window(px, py, &|q| b_map[3 * q + c]);
                    let bc = window(px, py, &|q| c_map[3 * q + c]);
                    let d_ssim = ba + 2.0 * x[i] * bb + y[i] * bc;
                    let d_l1 = (x[i] - y[i]).signum() * ((x[i] - y[i]) != 0.0) as u8 as f64;
                    grad[i] = ((1.0 - lambda) * d_l1 - lambda * d_ssim) / n as f64;
                }
            }
        }
        (loss / n as f64, grad)
    }
}
