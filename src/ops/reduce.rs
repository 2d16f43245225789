//! Ops along one axis: softmax, mean, L2 normalisation, layer and instance norm.

use bytemuck::{Pod, Zeroable};

use super::elementwise::check_u32;
use super::{grid_1d, launch, HostTensor};
use crate::gpu::{AdapterClass, Entry, GpuContext, GpuError, Result, Shader, Tensor};

/// `shaders/ops/reduce.wgsl`.
pub static SHADER: Shader = crate::shader!("ops/reduce.wgsl");

/// `shaders/ops/reduce_softmax_subgroup.wgsl`.
pub static SHADER_SOFTMAX_SUBGROUP: Shader = crate::shader!("ops/reduce_softmax_subgroup.wgsl");

/// Lanes per line of the subgroup softmax (llvmpipe's subgroup size).
const SOFTMAX_SG_WG: u32 = 8;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct LineParams {
    outer: u32,
    axis: u32,
    inner: u32,
    affine: u32,
    eps: f32,
    has_beta: u32,
    channels: u32,
    y_axis: u32,
}

crate::kernel_entry!(static SOFTMAX: LineParams = SHADER, "softmax";);
crate::kernel_entry!(static MEAN: LineParams = SHADER, "mean";);
crate::kernel_entry!(static L2_NORMALIZE: LineParams = SHADER, "l2_normalize";);
crate::kernel_entry!(static NORMALIZE: LineParams = SHADER, "normalize";);
crate::kernel_entry!(static SOFTMAX_SG: LineParams = SHADER_SOFTMAX_SUBGROUP, "softmax_sg";);

/// `shape` seen as `[outer, shape[axis], inner]`.
fn split(op: &'static str, shape: &[usize], axis: usize) -> Result<(usize, usize, usize)> {
    if axis >= shape.len() {
        return Err(GpuError::shape(op, format!("axis {axis} of {shape:?}")));
    }
    Ok((
        shape[..axis].iter().product(),
        shape[axis],
        shape[axis + 1..].iter().product(),
    ))
}

fn line_params(op: &'static str, outer: usize, axis: usize, inner: usize) -> Result<LineParams> {
    check_u32(op, outer * axis * inner)?;
    Ok(LineParams {
        outer: outer as u32,
        axis: axis as u32,
        inner: inner as u32,
        affine: 2,
        eps: 0.0,
        has_beta: 0,
        channels: 1,
        y_axis: axis as u32,
    })
}

fn run_line(
    ctx: &GpuContext,
    entry: &'static Entry<LineParams>,
    p: &LineParams,
    x: &Tensor,
    y: &Tensor,
    gamma: Option<&Tensor>,
    beta: Option<&Tensor>,
) -> Result<()> {
    // Invocations per line: few on CPU adapters, where each barrier switches
    // coroutines, more on GPUs.
    let wg: u32 = match ctx.kernel_class() {
        AdapterClass::Cpu => 16,
        AdapterClass::Gpu => 128,
    };
    ctx.check_loop_budget(entry.info().entry, 3 * (p.axis.div_ceil(wg) as u64) + 3 * 8)?;
    let spec = entry.kernel().with("WG", wg);
    let lines = (p.outer * p.inner) as usize;
    let mut bound: Vec<&Tensor> = vec![x, y];
    if std::ptr::eq(entry, &NORMALIZE) {
        bound.push(gamma.unwrap_or(ctx.placeholder()));
        bound.push(beta.unwrap_or(ctx.placeholder()));
    }
    // One workgroup per line.
    launch(ctx, &spec, p, &bound, grid_1d(ctx, lines, 1))
}

/// Iterates the lines of `[outer, axis, inner]`: yields each line's base index.
fn lines(outer: usize, axis: usize, inner: usize) -> impl Iterator<Item = usize> {
    (0..outer).flat_map(move |o| (0..inner).map(move |j| o * axis * inner + j))
}

/// Softmax along an axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Softmax {
    /// The axis.
    pub axis: usize,
}

impl Softmax {
    /// Runs on the GPU.
    pub fn forward(&self, ctx: &GpuContext, x: &Tensor) -> Result<Tensor> {
        let (_, a, _) = split("softmax", x.shape(), self.axis)?;
        self.forward_padded(ctx, x, a)
    }

    /// Softmax whose output axis has `padded` ≥ `x.shape()[axis]` entries,
    /// the extra ones zero (for a following matmul that wants vec4 sizes).
    pub fn forward_padded(&self, ctx: &GpuContext, x: &Tensor, padded: usize) -> Result<Tensor> {
        let (o, a, i) = split("softmax", x.shape(), self.axis)?;
        if padded < a {
            return Err(GpuError::shape(
                "softmax",
                format!("padded axis {padded} < {a}"),
            ));
        }
        let mut shape = x.shape().to_vec();
        shape[self.axis] = padded;
        let y = Tensor::uninit(ctx, &shape)?;
        let p = LineParams {
            y_axis: padded as u32,
            ..line_params("softmax", o, a, i)?
        };
        // On CPU adapters a subgroup per line (no barriers, exp once) is
        // faster; it needs subgroups at least WG wide and a line short
        // enough for one invocation's loop budget.
        let info = ctx.adapter_info();
        let sg_iterations = 3 * (p.y_axis.div_ceil(SOFTMAX_SG_WG) as u64) + 8;
        if ctx.kernel_class() == AdapterClass::Cpu
            && ctx.features().subgroups
            && info.subgroup_min_size >= SOFTMAX_SG_WG
            && ctx.check_loop_budget("softmax_sg", sg_iterations).is_ok()
        {
            let spec = SOFTMAX_SG.kernel().with("WG", SOFTMAX_SG_WG);
            let lines = o * i;
            launch(ctx, &spec, &p, &[x, &y], grid_1d(ctx, lines, 1))?;
        } else {
            run_line(ctx, &SOFTMAX, &p, x, &y, None, None)?;
        }
        Ok(y)
    }

    /// CPU reference (f64).
    pub fn reference(&self, x: &HostTensor) -> HostTensor {
        let (o, a, i) = split("softmax", &x.shape, self.axis).expect("valid axis");
        let mut y = x.data.clone();
        for base in lines(o, a, i) {
            let idx = |k: usize| base + k * i;
            let m = (0..a)
                .map(|k| x.data[idx(k)] as f64)
                .fold(f64::MIN, f64::max);
            let s: f64 = (0..a).map(|k| (x.data[idx(k)] as f64 - m).exp()).sum();
            for k in 0..a {
                y[idx(k)] = ((x.data[idx(k)] as f64 - m).exp() / s) as f32;
            }
        }
        HostTensor::new(&x.shape, y)
    }
}

/// Mean over an axis (the axis is removed).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Mean {
    /// The axis.
    pub axis: usize,
}

impl Mean {
    fn out_shape(&self, shape: &[usize]) -> Vec<usize> {
        let mut s = shape.to_vec();
        s.remove(self.axis);
        s
    }

    /// Runs on the GPU.
    pub fn forward(&self, ctx: &GpuContext, x: &Tensor) -> Result<Tensor> {
        let (o, a, i) = split("mean", x.shape(), self.axis)?;
        let y = Tensor::uninit(ctx, &self.out_shape(x.shape()))?;
        run_line(
            ctx,
            &MEAN,
            &line_params("mean", o, a, i)?,
            x,
            &y,
            None,
            None,
        )?;
        Ok(y)
    }

    /// CPU reference (f64).
    pub fn reference(&self, x: &HostTensor) -> HostTensor {
        let (o, a, i) = split("mean", &x.shape, self.axis).expect("valid axis");
        let data = lines(o, a, i)
            .map(|base| {
                ((0..a).map(|k| x.data[base + k * i] as f64).sum::<f64>() / a as f64) as f32
            })
            .collect();
        HostTensor::new(&self.out_shape(&x.shape), data)
    }
}

/// x / max(||x||₂, eps) along an axis (`F.normalize`, default eps 1e-12).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct L2Normalize {
    /// The axis.
    pub axis: usize,
    /// Lower bound on the norm.
    pub eps: f32,
}

impl L2Normalize {
    /// Runs on the GPU.
    pub fn forward(&self, ctx: &GpuContext, x: &Tensor) -> Result<Tensor> {
        let (o, a, i) = split("l2_normalize", x.shape(), self.axis)?;
        let y = Tensor::uninit(ctx, x.shape())?;
        let p = LineParams {
            eps: self.eps,
            ..line_params("l2_normalize", o, a, i)?
        };
        run_line(ctx, &L2_NORMALIZE, &p, x, &y, None, None)?;
        Ok(y)
    }

    /// CPU reference (f64).
    pub fn reference(&self, x: &HostTensor) -> HostTensor {
        let (o, a, i) = split("l2_normalize", &x.shape, self.axis).expect("valid axis");
        let mut y = x.data.clone();
        for base in lines(o, a, i) {
            let n = (0..a)
                .map(|k| (x.data[base + k * i] as f64).powi(2))
                .sum::<f64>()
                .sqrt();
            let inv = 1.0 / n.max(self.eps as f64);
            for k in 0..a {
                y[base + k * i] = (x.data[base + k * i] as f64 * inv) as f32;
            }
        }
        HostTensor::new(&x.shape, y)
    }
}

/// (x - mean) / sqrt(var + eps) over `lines`, then `gamma[c] * . + beta[c]`
/// with `c = channel(line, k)`: the reference for both norms.
fn normalize_reference(
    x: &HostTensor,
    (o, a, i): (usize, usize, usize),
    eps: f32,
    affine: impl Fn(usize, usize) -> (f32, f32),
) -> HostTensor {
    let mut y = x.data.clone();
    for (line, base) in lines(o, a, i).enumerate() {
        let v: Vec<f64> = (0..a).map(|k| x.data[base + k * i] as f64).collect();
        let mu = v.iter().sum::<f64>() / a as f64;
        let var = v.iter().map(|t| (t - mu).powi(2)).sum::<f64>() / a as f64;
        let rstd = 1.0 / (var + eps as f64).sqrt();
        for k in 0..a {
            let (g, b) = affine(line, k);
            y[base + k * i] = ((v[k] - mu) * rstd * g as f64 + b as f64) as f32;
        }
    }
    HostTensor::new(&x.shape, y)
}

/// Layer norm over the last axis with weight `[C]` and optional bias `[C]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LayerNorm {
    /// Added to the variance.
    pub eps: f32,
}

impl LayerNorm {
    /// Runs on the GPU.
    pub fn forward(
        &self,
        ctx: &GpuContext,
        x: &Tensor,
        gamma: &Tensor,
        beta: Option<&Tensor>,
    ) -> Result<Tensor> {
        let c = *x
            .shape()
            .last()
            .ok_or_else(|| GpuError::shape("layer_norm", "rank 0 input"))?;
        if gamma.shape() != [c] || beta.is_some_and(|b| b.shape() != [c]) {
            return Err(GpuError::shape(
                "layer_norm",
                format!("weight/bias must be [{c}] for input {:?}", x.shape()),
            ));
        }
        let y = Tensor::uninit(ctx, x.shape())?;
        let p = LineParams {
            affine: 0,
            eps: self.eps,
            has_beta: beta.is_some() as u32,
            ..line_params("layer_norm", x.numel() / c.max(1), c, 1)?
        };
        run_line(ctx, &NORMALIZE, &p, x, &y, Some(gamma), beta)?;
        Ok(y)
    }

    /// CPU reference (f64).
    pub fn reference(
        &self,
        x: &HostTensor,
        gamma: &HostTensor,
        beta: Option<&HostTensor>,
    ) -> HostTensor {
        let c = *x.shape.last().expect("rank >= 1");
        normalize_reference(x, (x.data.len() / c, c, 1), self.eps, |_, k| {
            (gamma.data[k], beta.map_or(0.0, |b| b.data[k]))
        })
    }
}

/// Instance norm of `[N, C, ...]` over the trailing (spatial) dims, with
/// optional per-channel affine weight and bias (`nn.InstanceNorm2d(affine=True)`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InstanceNorm {
    /// Added to the variance.
    pub eps: f32,
}

impl InstanceNorm {
    fn dims(shape: &[usize]) -> Result<(usize, usize, usize)> {
        if shape.len() < 3 {
            return Err(GpuError::shape(
                "instance_norm",
                format!("need [N, C, ...], got {shape:?}"),
            ));
        }
        Ok((shape[0], shape[1], shape[2..].iter().product()))
    }

    /// Runs on the GPU.
    pub fn forward(
        &self,
        ctx: &GpuContext,
        x: &Tensor,
        affine: Option<(&Tensor, &Tensor)>,
    ) -> Result<Tensor> {
        let (n, c, hw) = Self::dims(x.shape())?;
        if affine.is_some_and(|(g, b)| g.shape() != [c] || b.shape() != [c]) {
            return Err(GpuError::shape(
                "instance_norm",
                format!("weight/bias must be [{c}]"),
            ));
        }
        let y = Tensor::uninit(ctx, x.shape())?;
        let p = LineParams {
            affine: if affine.is_some() { 1 } else { 2 },
            eps: self.eps,
            has_beta: affine.is_some() as u32,
            channels: c as u32,
            ..line_params("instance_norm", n * c, hw, 1)?
        };
        run_line(
            ctx,
            &NORMALIZE,
            &p,
            x,
            &y,
            affine.map(|a| a.0),
            affine.map(|a| a.1),
        )?;
        Ok(y)
    }

    /// CPU reference (f64).
    pub fn reference(
        &self,
        x: &HostTensor,
        affine: Option<(&HostTensor, &HostTensor)>,
    ) -> HostTensor {
        let (n, c, hw) = Self::dims(&x.shape).expect("[N, C, ...]");
        normalize_reference(x, (n * c, hw, 1), self.eps, |line, _| match affine {
            Some((g, b)) => (g.data[line % c], b.data[line % c]),
            None => (1.0, 0.0),
        })
    }
}
