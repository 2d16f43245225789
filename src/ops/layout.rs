//! Strided copies: permute (transpose), narrow (slice) and concatenation.

use bytemuck::{Pod, Zeroable};

use super::elementwise::{check_u32, MAX_RANK};
use super::{grid_1d, launch, HostTensor};
use crate::gpu::{GpuContext, GpuError, Result, Shader, Tensor};

/// `shaders/ops/layout.wgsl`.
pub static SHADER: Shader = crate::shader!("ops/layout.wgsl");

const WG: u32 = 256;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct StridedParams {
    n: u32,
    rank: u32,
    offset: u32,
    _pad: u32,
    shape: [u32; MAX_RANK],
    stride: [u32; MAX_RANK],
}

crate::kernel_entry!(static GATHER: StridedParams = SHADER, "gather";);
crate::kernel_entry!(static SCATTER: StridedParams = SHADER, "scatter";);

fn contiguous_strides(shape: &[usize]) -> Vec<usize> {
    let mut s = vec![1; shape.len()];
    for d in (0..shape.len().saturating_sub(1)).rev() {
        s[d] = s[d + 1] * shape[d + 1];
    }
    s
}

fn params(
    op: &'static str,
    shape: &[usize],
    stride: &[usize],
    offset: usize,
) -> Result<StridedParams> {
    if shape.len() > MAX_RANK {
        return Err(GpuError::shape(
            op,
            format!("rank {} > {MAX_RANK}", shape.len()),
        ));
    }
    let mut p = StridedParams {
        n: check_u32(op, shape.iter().product())?,
        rank: shape.len() as u32,
        offset: check_u32(op, offset)?,
        _pad: 0,
        shape: [1; MAX_RANK],
        stride: [0; MAX_RANK],
    };
    for d in 0..shape.len() {
        p.shape[d] = shape[d] as u32;
        p.stride[d] = stride[d] as u32;
    }
    Ok(p)
}

/// Reorders dimensions: output dim `i` is input dim `perm[i]` (`torch.permute`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Permute {
    /// The permutation.
    pub perm: Vec<usize>,
}

impl Permute {
    fn plan(&self, shape: &[usize]) -> Result<(Vec<usize>, Vec<usize>)> {
        let mut seen = vec![false; shape.len()];
        if self.perm.len() != shape.len()
            || self
                .perm
                .iter()
                .any(|&p| p >= shape.len() || std::mem::replace(&mut seen[p], true))
        {
            return Err(GpuError::shape(
                "permute",
                format!(
                    "{:?} is not a permutation of the dims of {shape:?}",
                    self.perm
                ),
            ));
        }
        let strides = contiguous_strides(shape);
        let out: Vec<usize> = self.perm.iter().map(|&p| shape[p]).collect();
        let st: Vec<usize> = self.perm.iter().map(|&p| strides[p]).collect();
        Ok((out, st))
    }

    /// Runs on the GPU.
    pub fn forward(&self, ctx: &GpuContext, x: &Tensor) -> Result<Tensor> {
        let (out, st) = self.plan(x.shape())?;
        strided_copy(ctx, x, &out, &st, 0)
    }

    /// CPU reference.
    pub fn reference(&self, x: &HostTensor) -> HostTensor {
        let (out, st) = self.plan(&x.shape).expect("valid permutation");
        HostTensor::new(&out, strided_read(&x.data, &out, &st, 0))
    }
}

fn strided_read(data: &[f32], shape: &[usize], stride: &[usize], offset: usize) -> Vec<f32> {
    let n: usize = shape.iter().product();
    (0..n)
        .map(|i| {
            let (mut rem, mut idx) = (i, offset);
            for d in (0..shape.len()).rev() {
                idx += (rem % shape[d]) * stride[d];
                rem /= shape[d];
            }
            data[idx]
        })
        .collect()
}

/// `x.narrow(axis, start, len)` as a contiguous copy.
pub fn narrow(
    ctx: &GpuContext,
    x: &Tensor,
    axis: usize,
    start: usize,
    len: usize,
) -> Result<Tensor> {
    let shape = x.shape();
    if axis >= shape.len() || start + len > shape[axis] {
        return Err(GpuError::shape(
            "narrow",
            format!("{start}..{} of axis {axis} of {shape:?}", start + len),
        ));
    }
    let strides = contiguous_strides(shape);
    let mut out = shape.to_vec();
    out[axis] = len;
    strided_copy(ctx, x, &out, &strides, start * strides[axis])
}

/// A contiguous copy of the strided view `offset + Σ coord·stride` of `src`.
pub(crate) fn strided_copy(
    ctx: &GpuContext,
    src: &Tensor,
    shape: &[usize],
    stride: &[usize],
    offset: usize,
) -> Result<Tensor> {
    let y = Tensor::uninit(ctx, shape)?;
    let p = params("strided_copy", shape, stride, offset)?;
    let spec = GATHER.kernel().with("WG", WG);
    launch(ctx, &spec, &p, &[src, &y], grid_1d(ctx, y.numel(), WG))?;
    Ok(y)
}

/// Writes `src` (iterated with `shape`) into `dst` at `offset + Σ coord·stride`.
pub(crate) fn scatter(
    ctx: &GpuContext,
    src: &Tensor,
    dst: &Tensor,
    shape: &[usize],
    stride: &[usize],
    offset: usize,
) -> Result<()> {
    let p = params("scatter", shape, stride, offset)?;
    let spec = SCATTER.kernel().with("WG", WG);
    launch(ctx, &spec, &p, &[src, dst], grid_1d(ctx, src.numel(), WG))
}

/// Concatenation along an axis (`torch.cat`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Concat {
    /// The axis.
    pub axis: usize,
}

impl Concat {
    fn out_shape(&self, shapes: &[&[usize]]) -> Result<Vec<usize>> {
        let first = shapes
            .first()
            .ok_or_else(|| GpuError::shape("concat", "no inputs"))?;
        if self.axis >= first.len() {
            return Err(GpuError::shape(
                "concat",
                format!("axis {} of {first:?}", self.axis),
            ));
        }
        let mut out = first.to_vec();
        out[self.axis] = 0;
        for s in shapes {
            let same = s.len() == first.len()
                && s.iter()
                    .zip(first.iter())
                    .enumerate()
                    .all(|(d, (a, b))| d == self.axis || a == b);
            if !same {
                return Err(GpuError::shape(
                    "concat",
                    format!("{s:?} does not match {first:?}"),
                ));
            }
            out[self.axis] += s[self.axis];
        }
        Ok(out)
    }

    /// Runs on the GPU: one strided write per input.
    pub fn forward(&self, ctx: &GpuContext, xs: &[&Tensor]) -> Result<Tensor> {
        let shapes: Vec<&[usize]> = xs.iter().map(|t| t.shape()).collect();
        let out = self.out_shape(&shapes)?;
        let y = Tensor::uninit(ctx, &out)?;
        let strides = contiguous_strides(&out);
        let mut start = 0;
        for x in xs {
            scatter(ctx, x, &y, x.shape(), &strides, start * strides[self.axis])?;
            start += x.shape()[self.axis];
        }
        Ok(y)
    }

    /// CPU reference.
    pub fn reference(&self, xs: &[&HostTensor]) -> HostTensor {
        let shapes: Vec<&[usize]> = xs.iter().map(|t| t.shape.as_slice()).collect();
        let out = self.out_shape(&shapes).expect("concatenable shapes");
        let outer: usize = out[..self.axis].iter().product();
        let inner: usize = out[self.axis + 1..].iter().product();
        let mut data = Vec::with_capacity(out.iter().product());
        for o in 0..outer {
            for x in xs {
                let chunk = x.shape[self.axis] * inner;
                data.extend_from_slice(&x.data[o * chunk..(o + 1) * chunk]);
            }
        }
        HostTensor::new(&out, data)
    }
}
