//! Adam on the GPU (`shaders/splat/adam.wgsl`), one state per parameter
//! buffer, updated a chunk of splats at a time; the CPU twin is
//! [`Adam::reference`].

use bytemuck::{Pod, Zeroable};

use crate::gpu::kernel::grid_1d;
use crate::gpu::{GpuContext, GpuError, Result, Shader, Tensor};

/// `shaders/splat/adam.wgsl`.
pub static SHADER: Shader = Shader {
    name: "splat/adam.wgsl",
    source: include_str!("../../shaders/splat/adam.wgsl"),
};

const WG: u32 = 256;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct AdamParams {
    n: u32,
    _pad: u32,
    lr: f32,
    beta1: f32,
    beta2: f32,
    eps: f32,
    correction1: f32,
    correction2_sqrt: f32,
}

crate::kernel_entry!(static ADAM_STEP: AdamParams = SHADER, "adam_step";);

/// Adam's constants (PyTorch's defaults but INRIA's eps).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Adam {
    /// First-moment decay.
    pub beta1: f32,
    /// Second-moment decay.
    pub beta2: f32,
    /// Added to the root of the second moment (INRIA: 1e-15).
    pub eps: f32,
}

impl Default for Adam {
    fn default() -> Self {
        Self {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-15,
        }
    }
}

/// The moments of one parameter buffer.
pub struct AdamState {
    /// First moments.
    pub m: Tensor,
    /// Second moments.
    pub v: Tensor,
}

impl AdamState {
    /// Zero moments for a parameter of `shape`.
    pub fn zeros(ctx: &GpuContext, shape: &[usize]) -> Result<Self> {
        Ok(Self {
            m: Tensor::zeros(ctx, shape)?,
            v: Tensor::zeros(ctx, shape)?,
        })
    }
}

impl Adam {
    /// Step `t` (1-based) of `param -= lr · m̂ / (√v̂ + eps)` on the first `n`
    /// values, `chunk` at a time (a multiple of the offset alignment, in values).
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &self,
        ctx: &GpuContext,
        param: &Tensor,
        grad: &Tensor,
        state: &AdamState,
        lr: f32,
        t: u32,
        n: usize,
        chunk: usize,
    ) -> Result<()> {
        if t == 0 || chunk == 0 {
            return Err(GpuError::shape("adam", format!("step {t}, chunk {chunk}")));
        }
        let c1 = 1.0 - (self.beta1 as f64).powi(t as i32);
        let c2 = (1.0 - (self.beta2 as f64).powi(t as i32)).sqrt();
        let kernel = ADAM_STEP.kernel().with("WG", WG);
        for first in (0..n).step_by(chunk) {
            let len = chunk.min(n - first);
            let p = AdamParams {
                n: len as u32,
                _pad: 0,
                lr,
                beta1: self.beta1,
                beta2: self.beta2,
                eps: self.eps,
                correction1: c1 as f32,
                correction2_sqrt: c2 as f32,
            };
            let bindings = [
                param.range(first, len)?,
                grad.range(first, len)?,
                state.m.range(first, len)?,
                state.v.range(first, len)?,
            ];
            ctx.dispatch(
                kernel.spec(),
                bytemuck::bytes_of(&p),
                &bindings,
                grid_1d(ctx, len, WG),
            )?;
        }
        Ok(())
    }

    /// CPU reference of one step, in f64.
    pub fn reference(
        &self,
        param: &mut [f64],
        grad: &[f64],
        m: &mut [f64],
        v: &mut [f64],
        lr: f64,
        t: u32,
    ) {
        let (b1, b2) = (self.beta1 as f64, self.beta2 as f64);
        let c1 = 1.0 - b1.powi(t as i32);
        let c2 = (1.0 - b2.powi(t as i32)).sqrt();
        for i in 0..param.len() {
            m[i] = b1 * m[i] + (1.0 - b1) * grad[i];
            v[i] = b2 * v[i] + (1.0 - b2) * grad[i] * grad[i];
            param[i] -= lr / c1 * m[i] / (v[i].sqrt() / c2 + self.eps as f64);
        }
    }
}
