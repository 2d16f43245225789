//! Adam on the GPU (`shaders/splat/adam_runs.wgsl`, four values to an
//! invocation, and `shaders/splat/adam.wgsl` for the last `len % 4` of a
//! chunk), one state per parameter buffer, updated a chunk of splats at a
//! time; the CPU twin is [`Adam::reference`].

use bytemuck::{Pod, Zeroable};

use crate::gpu::kernel::grid_1d;
use crate::gpu::{GpuContext, GpuError, Result, Shader, Tensor};

/// `shaders/splat/adam.wgsl`.
pub static SHADER: Shader = crate::shader!("splat/adam.wgsl");

/// `shaders/splat/adam_runs.wgsl`.
pub static RUNS_SHADER: Shader = crate::shader!("splat/adam_runs.wgsl");

const WG: u32 = 256;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct AdamParams {
    n: u32,
    row: u32,
    head: u32,
    head_lr: f32,
    lr: f32,
    beta1: f32,
    beta2: f32,
    eps: f32,
    correction1: f32,
    correction2_sqrt: f32,
    start: u32,
    _pad: u32,
}

crate::kernel_entry!(static ADAM_STEP: AdamParams = SHADER, "adam_step";);
crate::kernel_entry!(static ADAM_STEP4: AdamParams = RUNS_SHADER, "adam_step4";);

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

/// The learning rates of one parameter buffer: `lr` for every value but the
/// first `head` of each row of `row` values, which take `head_lr` (the SH
/// DC and the higher degrees share a buffer but not a rate).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rates {
    /// Rate of most values.
    pub lr: f32,
    /// Values per row (one splat's values).
    pub row: usize,
    /// Leading values of each row with `head_lr`.
    pub head: usize,
    /// Their rate.
    pub head_lr: f32,
}

impl Rates {
    /// One rate for every value.
    pub fn uniform(lr: f32) -> Self {
        Self {
            lr,
            row: 1,
            head: 0,
            head_lr: lr,
        }
    }

    fn at(&self, i: usize) -> f32 {
        if i % self.row.max(1) < self.head {
            self.head_lr
        } else {
            self.lr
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
    /// values, `chunk` at a time (a multiple of the offset alignment and of
    /// the rates' row, in values).
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &self,
        ctx: &GpuContext,
        param: &Tensor,
        grad: &Tensor,
        state: &AdamState,
        rates: Rates,
        t: u32,
        n: usize,
        chunk: usize,
    ) -> Result<()> {
        if t == 0 || chunk == 0 || chunk % rates.row.max(1) != 0 {
            return Err(GpuError::shape(
                "adam",
                format!("step {t}, chunk {chunk}, row {}", rates.row),
            ));
        }
        let c1 = 1.0 - (self.beta1 as f64).powi(t as i32);
        let c2 = (1.0 - (self.beta2 as f64).powi(t as i32)).sqrt();
        let kernel = ADAM_STEP.kernel().with("WG", WG);
        let kernel4 = ADAM_STEP4.kernel().with("WG", WG);
        for first in (0..n).step_by(chunk) {
            let len = chunk.min(n - first);
            // Whole fours in vec4 (a binding of them is whole 16-byte
            // elements), the rest after them one value to an invocation.
            let len4 = len / 4 * 4;
            let mut p = AdamParams {
                n: len as u32,
                row: rates.row.max(1) as u32,
                head: rates.head as u32,
                head_lr: rates.head_lr,
                lr: rates.lr,
                beta1: self.beta1,
                beta2: self.beta2,
                eps: self.eps,
                correction1: c1 as f32,
                correction2_sqrt: c2 as f32,
                start: 0,
                _pad: 0,
            };
            let bindings = |len: usize| -> Result<[_; 4]> {
                Ok([
                    param.range(first, len)?,
                    grad.range(first, len)?,
                    state.m.range(first, len)?,
                    state.v.range(first, len)?,
                ])
            };
            if len4 > 0 {
                p.n = len4 as u32;
                kernel4.launch(ctx, &p, &bindings(len4)?, grid_1d(ctx, len4 / 4, WG))?;
            }
            if len4 < len {
                p.n = len as u32;
                p.start = len4 as u32;
                kernel.launch(ctx, &p, &bindings(len)?, grid_1d(ctx, len - len4, WG))?;
            }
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
        rates: Rates,
        t: u32,
    ) {
        let (b1, b2) = (self.beta1 as f64, self.beta2 as f64);
        let c1 = 1.0 - b1.powi(t as i32);
        let c2 = (1.0 - b2.powi(t as i32)).sqrt();
        for i in 0..param.len() {
            m[i] = b1 * m[i] + (1.0 - b1) * grad[i];
            v[i] = b2 * v[i] + (1.0 - b2) * grad[i] * grad[i];
            let lr = rates.at(i) as f64;
            param[i] -= lr / c1 * m[i] / (v[i].sqrt() / c2 + self.eps as f64);
        }
    }
}
