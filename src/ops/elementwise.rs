//! Fill, unary (scale, shift, activation) and broadcasting binary ops.

use bytemuck::{Pod, Zeroable};

use super::{grid_1d, launch, Activation, HostTensor};
use crate::gpu::{GpuContext, GpuError, Result, Shader, Tensor};

/// `shaders/ops/elementwise.wgsl`.
pub static SHADER: Shader = crate::shader!("ops/elementwise.wgsl");

const WG: u32 = 256;
/// Highest rank the strided kernels address.
pub const MAX_RANK: usize = 8;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct UnaryParams {
    n: u32,
    act: u32,
    scale: f32,
    shift: f32,
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct BinaryParams {
    n: u32,
    op: u32,
    rank: u32,
    act: u32,
    shape: [u32; MAX_RANK],
    stride_a: [u32; MAX_RANK],
    stride_b: [u32; MAX_RANK],
}

crate::kernel_entry!(static UNARY: UnaryParams = SHADER, "unary";);
crate::kernel_entry!(static UNARY4: UnaryParams = SHADER, "unary4";);
crate::kernel_entry!(static BINARY: BinaryParams = SHADER, "binary";);
crate::kernel_entry!(static BINARY4: BinaryParams = SHADER, "binary4";);

pub(crate) fn check_u32(op: &'static str, n: usize) -> Result<u32> {
    u32::try_from(n).map_err(|_| GpuError::shape(op, format!("{n} elements exceed u32 indexing")))
}

/// y = act(x * scale + shift): scaling, ReLU, GELU, sigmoid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Unary {
    /// Applied after the affine part.
    pub act: Activation,
    /// Multiplier.
    pub scale: f32,
    /// Offset.
    pub shift: f32,
}

impl Unary {
    /// Just an activation.
    pub fn act(act: Activation) -> Self {
        Self {
            act,
            scale: 1.0,
            shift: 0.0,
        }
    }

    /// Just a scale.
    pub fn scale(scale: f32) -> Self {
        Self {
            act: Activation::None,
            scale,
            shift: 0.0,
        }
    }

    /// Runs on the GPU.
    pub fn forward(&self, ctx: &GpuContext, x: &Tensor) -> Result<Tensor> {
        check_u32("unary", x.numel())?;
        let y = Tensor::uninit(ctx, x.shape())?;
        let (entry, n) = if x.numel() % 4 == 0 {
            (&UNARY4, x.numel() / 4)
        } else {
            (&UNARY, x.numel())
        };
        let params = UnaryParams {
            n: n as u32,
            act: self.act as u32,
            scale: self.scale,
            shift: self.shift,
        };
        launch(
            ctx,
            &entry.kernel().with("WG", WG),
            &params,
            &[x, &y],
            grid_1d(ctx, n, WG),
        )?;
        Ok(y)
    }

    /// CPU reference.
    pub fn reference(&self, x: &HostTensor) -> HostTensor {
        let data = x
            .data
            .iter()
            .map(|&v| self.act.apply(v * self.scale + self.shift))
            .collect();
        HostTensor::new(&x.shape, data)
    }
}

/// Arithmetic of [`Binary`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum BinaryOp {
    /// a + b
    Add = 0,
    /// a - b
    Sub = 1,
    /// a * b
    Mul = 2,
    /// a / b
    Div = 3,
}

/// act(a op b) with NumPy broadcasting.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Binary {
    /// The arithmetic.
    pub op: BinaryOp,
    /// Applied to the result.
    pub act: Activation,
}

/// The broadcast shape of two shapes and each operand's strides into it
/// (0 along broadcast dimensions), NumPy rules.
pub fn broadcast(a: &[usize], b: &[usize]) -> Option<(Vec<usize>, Vec<usize>, Vec<usize>)> {
    let rank = a.len().max(b.len());
    let pad = |s: &[usize]| -> Vec<usize> {
        let mut v = vec![1; rank - s.len()];
        v.extend_from_slice(s);
        v
    };
    let (a, b) = (pad(a), pad(b));
    let mut out = Vec::with_capacity(rank);
    for (&x, &y) in a.iter().zip(&b) {
        out.push(match (x, y) {
            (x, y) if x == y => x,
            (1, y) => y,
            (x, 1) => x,
            _ => return None,
        });
    }
    let strides = |s: &[usize]| -> Vec<usize> {
        let mut st = vec![0; rank];
        let mut acc = 1;
        for d in (0..rank).rev() {
            st[d] = if s[d] == 1 && out[d] != 1 { 0 } else { acc };
            acc *= s[d];
        }
        st
    };
    let (sa, sb) = (strides(&a), strides(&b));
    Some((out, sa, sb))
}

impl Binary {
    /// a op b.
    pub fn new(op: BinaryOp) -> Self {
        Self {
            op,
            act: Activation::None,
        }
    }

    /// Runs on the GPU.
    pub fn forward(&self, ctx: &GpuContext, a: &Tensor, b: &Tensor) -> Result<Tensor> {
        let (shape, sa, sb) = broadcast(a.shape(), b.shape()).ok_or_else(|| {
            GpuError::shape(
                "binary",
                format!(
                    "shapes {:?} and {:?} do not broadcast",
                    a.shape(),
                    b.shape()
                ),
            )
        })?;
        if shape.len() > MAX_RANK {
            return Err(GpuError::shape(
                "binary",
                format!("rank {} > {MAX_RANK}", shape.len()),
            ));
        }
        let y = Tensor::uninit(ctx, &shape)?;
        let mut params = BinaryParams {
            n: check_u32("binary", y.numel())?,
            op: self.op as u32,
            rank: shape.len() as u32,
            act: self.act as u32,
            shape: [1; MAX_RANK],
            stride_a: [0; MAX_RANK],
            stride_b: [0; MAX_RANK],
        };
        for d in 0..shape.len() {
            params.shape[d] = shape[d] as u32;
            params.stride_a[d] = sa[d] as u32;
            params.stride_b[d] = sb[d] as u32;
        }
        let (entry, n) = if a.shape() == b.shape() && y.numel() % 4 == 0 {
            params.n /= 4;
            (&BINARY4, y.numel() / 4)
        } else {
            (&BINARY, y.numel())
        };
        launch(
            ctx,
            &entry.kernel().with("WG", WG),
            &params,
            &[a, b, &y],
            grid_1d(ctx, n, WG),
        )?;
        Ok(y)
    }

    /// CPU reference.
    pub fn reference(&self, a: &HostTensor, b: &HostTensor) -> HostTensor {
        let (shape, sa, sb) = broadcast(&a.shape, &b.shape).expect("broadcastable shapes");
        let n: usize = shape.iter().product();
        let mut data = Vec::with_capacity(n);
        for i in 0..n {
            let (mut rem, mut ia, mut ib) = (i, 0, 0);
            for d in (0..shape.len()).rev() {
                let c = rem % shape[d];
                rem /= shape[d];
                ia += c * sa[d];
                ib += c * sb[d];
            }
            let (x, y) = (a.data[ia], b.data[ib]);
            let r = match self.op {
                BinaryOp::Add => x + y,
                BinaryOp::Sub => x - y,
                BinaryOp::Mul => x * y,
                BinaryOp::Div => x / y,
            };
            data.push(self.act.apply(r));
        }
        HostTensor::new(&shape, data)
    }
}
